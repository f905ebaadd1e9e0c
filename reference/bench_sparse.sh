#!/usr/bin/env bash
# Side-by-side Top-K benchmarks in one run: bhu-sparse (release, pinned to one core: best of repeat,
# the peer's statistic, then criterion medians) and the NumPy peer on the same images.
# Usage: bash reference/bench_sparse.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-sparse}
mkdir -p "$out"
cargo build --release -q -p bhu-sparse --examples
pin=""
if command -v taskset >/dev/null 2>&1; then pin="taskset -c 0"; fi
for size in "480 224" "1600 900"; do
  set -- $size
  cargo run --release -q -p bhu-sparse --example bench_image -- "$1" "$2" "$out/img_${1}x${2}.npy"
  echo "== numpy: ${1}x${2}, kappa 0.25 (stage times, best of repeat)"
  peer=$($pin python3 reference/sparse_bench.py --image "$out/img_${1}x${2}.npy" --kappa 0.25 --repeat "$([ "$1" = 480 ] && echo 20 || echo 5)" --json \
    | python3 -c 'import json,sys; d=json.load(sys.stdin); b=d["best_s"]; s=sum(b[k] for k in ("score","select","encode","decode","reconstruct")); print(json.dumps({"size": [d["width"], d["height"]], "stages_ms": {k: round(v*1e3, 3) for k, v in b.items()}, "path_ms(score..reconstruct)": round(s*1e3, 3), "frames_per_s": round(1/s, 1), "packet_bytes": d["packet_bytes"], "psnr_db": d["psnr_db"]}))')
  echo "$peer"
  # The same statistic on the bhu side (best of repeat; the whole path with reused buffers).
  echo "== bhu-sparse: ${1}x${2}, best of repeat (one core)"
  ours=$($pin cargo run --release -q -p bhu-sparse --example bench_path -- "$1" "$2" "$([ "$1" = 480 ] && echo 400 || echo 40)")
  echo "$ours"
  python3 -c 'import json,sys; p=json.loads(sys.argv[1]); o=json.loads(sys.argv[2]); print("ratio (best of repeat): %.1fx" % (p["path_ms(score..reconstruct)"] / o["whole_path_ms"]["best"]))' "$peer" "$ours"
done
echo "== bhu-sparse (criterion medians, one core)"
$pin cargo bench -q -p bhu-sparse --bench sparse 2>&1 | grep -E '^sparse_|time:' | grep -v change
