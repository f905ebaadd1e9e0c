#!/usr/bin/env bash
# Checks that the paper's equation labels cited in the code and the table "Equation labels" of
# docs/ARCHITECTURE.md agree, and that README.md and docs/ point at nothing outside the repository.
#
# A citation is a backquoted label after "eq.", "eqs.", "equation(s)", "constraint(s)" or
# "problem", in any line of crates/**/*.rs; further labels may follow, joined by ",", "/", "–",
# "…", "+", "-", "and", "or" or "to" (e.g. eqs. `mu`, `sigma`; eq. `B1`–`B6`). Consecutive comment
# lines are joined first, so a label may wrap onto the next comment line.
# The table's rows are "| `label` | what it is | where |"; every backquoted `crates/….rs::item` in
# the "where" column must name an existing file that contains the item's last path segment.
#
# Needs bash, grep, sort, comm and a POSIX awk (mawk or gawk). Exits 0 when everything agrees.
set -euo pipefail
cd "$(dirname "$0")/.."
export LC_ALL=C

doc=docs/ARCHITECTURE.md
status=0
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# --- 1. Labels cited in code: "label<TAB>file:line", one per citation.
find crates -name '*.rs' -type f | sort > "$tmp/files"
if [ ! -s "$tmp/files" ]; then
  echo "equation_labels: no .rs files under crates/" >&2
  exit 1
fi
# shellcheck disable=SC2016  # the awk program is single-quoted on purpose
xargs awk '
  function flush() {
    if (para != "") scan(para, pfile, pline)
    para = ""
  }
  function scan(text, file, line,    low, rest, off, s, lab, e, cont) {
    low = tolower(text)
    off = 0
    while (match(substr(low, off + 1), /(^|[^a-z0-9_])(eqs?\.|equations?|constraints?|problem)[ ]+`/)) {
      s = off + RSTART + RLENGTH       # first character of the label
      for (;;) {
        rest = substr(text, s)
        e = index(rest, "`")
        if (e == 0) { off = length(text); break }
        lab = substr(rest, 1, e - 1)
        gsub(/[ \t]+/, " ", lab); sub(/^ /, "", lab); sub(/ $/, "", lab)
        if (lab != "") printf "%s\t%s:%d\n", lab, file, line
        s = s + e                      # just after the closing backquote
        rest = substr(text, s)
        if (match(rest, /^[ ]*(,|\/|–|…|\+|-|and|or|to)[ ]*`/)) {
          s = s + RLENGTH
          continue
        }
        off = s - 1
        break
      }
    }
  }
  FNR == 1 { flush() }
  {
    line = $0
    if (line ~ /^[ \t]*\/\//) {
      sub(/^[ \t]*\/\/[\/!]?[ ]?/, "", line)
      if (para == "") { para = line; pfile = FILENAME; pline = FNR }
      else para = para " " line
    } else {
      flush()
      scan(line, FILENAME, FNR)
    }
  }
  END { flush() }
' < "$tmp/files" > "$tmp/cited"
cut -f1 "$tmp/cited" | sort -u > "$tmp/code"

# --- 2. Labels of the table in docs/ARCHITECTURE.md.
if [ ! -f "$doc" ]; then
  echo "equation_labels: $doc is missing" >&2
  exit 1
fi
awk '
  /^#+[ ]+Equation labels[ ]*$/ { inside = 1; next }
  inside && /^#+[ ]/ { inside = 0 }
  inside && /^\|/ {
    n = split($0, cell, "|")
    first = cell[2]
    gsub(/^[ ]+|[ ]+$/, "", first)
    if (first ~ /^`[^`]+`$/) {
      lab = substr(first, 2, length(first) - 2)
      printf "%s\t%d\t%s\n", lab, NR, (n >= 4 ? cell[4] : "")
    }
  }
' "$doc" > "$tmp/rows"
if [ ! -s "$tmp/rows" ]; then
  echo "equation_labels: no table rows found under an \"Equation labels\" heading in $doc" >&2
  exit 1
fi
cut -f1 "$tmp/rows" | sort > "$tmp/table_all"
sort -u "$tmp/table_all" > "$tmp/table"

dups=$(uniq -d "$tmp/table_all")
if [ -n "$dups" ]; then
  status=1
  echo "Labels listed more than once in the table of $doc:"
  printf '%s\n' "$dups" | sed 's/^/  `/; s/$/`/'
fi

missing=$(comm -23 "$tmp/code" "$tmp/table")
if [ -n "$missing" ]; then
  status=1
  echo "Labels cited in code but missing from the table of $doc:"
  while IFS= read -r lab; do
    where=$(awk -F'\t' -v l="$lab" '$1 == l { print $2 }' "$tmp/cited" | paste -sd' ' -)
    echo "  \`$lab\`  ($where)"
  done <<< "$missing"
fi

extra=$(comm -13 "$tmp/code" "$tmp/table")
if [ -n "$extra" ]; then
  status=1
  echo "Labels in the table of $doc that no code cites:"
  while IFS= read -r lab; do
    row=$(awk -F'\t' -v l="$lab" '$1 == l { print $2 }' "$tmp/rows" | head -n1)
    echo "  \`$lab\`  ($doc:$row)"
  done <<< "$extra"
fi

# --- 3. Every `crates/….rs::item` of the "where" column exists.
while IFS=$'\t' read -r lab row where; do
  refs=$(printf '%s\n' "$where" | grep -o '`crates/[^`]*`' | tr -d '`' || true)
  [ -z "$refs" ] && { status=1; echo "$doc:$row: \`$lab\` names no crates/… path"; continue; }
  while IFS= read -r ref; do
    file=${ref%%::*}
    if [ ! -f "$file" ]; then
      status=1
      echo "$doc:$row: \`$lab\`: $file does not exist"
      continue
    fi
    if [ "$file" != "$ref" ]; then
      item=${ref##*::}
      if ! grep -qw -- "$item" "$file"; then
        status=1
        echo "$doc:$row: \`$lab\`: $item not found in $file"
      fi
    fi
  done <<< "$refs"
done < "$tmp/rows"

# --- 4. README.md and docs/ point at nothing outside the repository.
bad=$(grep -rnF -e '../shared' -e 'shared/paper' -e 'DESIGN.md' -e 'FRAMEWORK.md' README.md docs 2>/dev/null || true)
if [ -n "$bad" ]; then
  status=1
  echo "README.md or docs/ refer to files outside the repository (../shared, shared/paper, DESIGN.md, FRAMEWORK.md):"
  printf '%s\n' "$bad" | sed 's/^/  /'
fi

if [ "$status" -eq 0 ]; then
  echo "equation labels: $(wc -l < "$tmp/code" | tr -d ' ') cited in code ($(wc -l < "$tmp/cited" | tr -d ' ') citations), $(wc -l < "$tmp/table" | tr -d ' ') in $doc: they agree"
  echo "README.md and docs/: no references outside the repository"
fi
exit "$status"
