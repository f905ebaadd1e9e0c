#!/usr/bin/env bash
# Side-by-side, same-files benchmark of loading the inputs of 7-frame x 4-camera sequences (what a
# training step needs): bhu's SequenceLoader (examples/load_sequences.rs) vs the Python peer of
# PowerBEV's get_input_data (reference/loader_bench.py: Pillow + NumPy + pyquaternion, JSON tables).
#
#   bash reference/bench_loader.sh [DATASET_DIR] [SEQUENCES] [REPEATS]
#
# Defaults: target/bench-loader-ds (generated if missing: 1 scene x 20 samples, 4 cameras,
# 1600x900 JPEG), 14 sequences (every 7-sample window of the scene), 3 repeats per configuration.
# First runs the tensor check (first sequence: intrinsics / extrinsics to 1e-6, image diffs
# reported), then each configuration REPEATS times, printing each run's JSON and the median
# sequences/s. Configurations: one core (taskset -c 0) and two threads; bhu with its image cache
# off (--cache 0, as PowerBEV: every sequence decodes its 28 images) and on (64 images: the 6 of 7
# samples that consecutive sequences share are not decoded again). The Python peer is one process,
# one thread, like one PyTorch DataLoader worker. The load average is printed with each result: on
# a shared machine, re-run when it is high.
set -euo pipefail
cd "$(dirname "$0")/.."
ds=${1:-target/bench-loader-ds}
n=${2:-14}
reps=${3:-3}
out=target/bench-loader
mkdir -p "$out"

cargo build --release -q -p bhu-scene --example load_sequences
if [ ! -f "$ds/v1.0-trainval/scene.json" ]; then
  cargo run --release -q -p bhu -- scene generate --scenes 1 --samples-per-scene 20 --out "$ds"
fi
bin=./target/release/examples/load_sequences
pin=""
if command -v taskset >/dev/null 2>&1; then pin="taskset -c 0"; fi

echo "== check (first sequence, bhu dump vs Python peer)"
"$bin" "$ds" --sequences 1 --dump "$out/seq0" >/dev/null
python3 reference/loader_bench.py "$ds" --check "$out/seq0" || echo "CHECK FAILED"

# run LABEL COMMAND...: REPEATS runs, each JSON line kept, then the median sequences/s.
run() {
  local label=$1
  shift
  local f="$out/$label.jsonl"
  : >"$f"
  for _ in $(seq "$reps"); do "$@" >>"$f"; done
  python3 - "$f" "$label" "$(cut -d' ' -f1-3 /proc/loadavg)" <<'EOF'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
r = [x["sequences_per_s"] for x in rows]
print(json.dumps({"config": sys.argv[2], "runs": len(r), "sequences_per_s_median": round(statistics.median(r), 3),
                  "min": round(min(r), 3), "max": round(max(r), 3),
                  "ms_per_sequence_median": round(1e3 / statistics.median(r), 1),
                  "images_decoded": rows[0]["images_decoded"], "open_s": round(rows[0]["open_s"], 4),
                  "loadavg_after": sys.argv[3]}))
EOF
}

echo "== one core ($pin)"
run py_1core $pin python3 reference/loader_bench.py "$ds" --sequences "$n"
run bhu_1core_cache0 $pin env RAYON_NUM_THREADS=1 "$bin" "$ds" --sequences "$n" --cache 0
run bhu_1core_cache64 $pin env RAYON_NUM_THREADS=1 "$bin" "$ds" --sequences "$n" --cache 64
echo "== two threads (unpinned)"
run py_unpinned python3 reference/loader_bench.py "$ds" --sequences "$n"
run bhu_2thr_cache0 env RAYON_NUM_THREADS=2 "$bin" "$ds" --sequences "$n" --cache 0
run bhu_2thr_cache64 env RAYON_NUM_THREADS=2 "$bin" "$ds" --sequences "$n" --cache 64
run bhu_1thr_cache0_unpinned env RAYON_NUM_THREADS=1 "$bin" "$ds" --sequences "$n" --cache 0
echo "== per-image stages (ms, medians over the first sequence's images, one thread)"
$pin python3 reference/loader_bench.py "$ds" --sequences 1 --stages \
  | python3 -c 'import json,sys; d=json.load(sys.stdin); print("python", json.dumps(d["stages_ms"]))'
$pin "$bin" "$ds" --sequences 1 --threads 1 --stages \
  | python3 -c 'import json,sys; d=json.load(sys.stdin); print("bhu   ", json.dumps(d["stages_ms"]))'
echo "== devkit tables (import + open reported apart, not in the rate)"
python3 reference/loader_bench.py "$ds" --sequences 2 --tables devkit \
  | python3 -c 'import json,sys; d=json.load(sys.stdin); print(json.dumps({k: d[k] for k in ("tables","import_s","open_s","sequences_per_s")}))'
