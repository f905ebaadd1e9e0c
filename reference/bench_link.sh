#!/usr/bin/env bash
# Side-by-side link-layer benchmarks in one run: bhu (criterion, release) and the NumPy peers on the
# same inputs. Usage: bash reference/bench_link.sh [OUT_DIR]   (needs python3 with numpy)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-link}
mkdir -p "$out"
cargo build --release -q -p bhu-link --examples
echo "== inputs"
cargo run --release -q -p bhu-link --example export_search_channel -- "$out/search_channel.npy"
cargo run --release -q -p bhu-link --example export_rays -- "$out/rays"
echo "== numpy: joint search, 4 UAVs x 32 codewords x 72 subcarriers (batched Cholesky / np.linalg.inv)"
python3 reference/link_bench.py --channel "$out/search_channel.npy" --noise-var 0.1 --inverse chol --repeat 2 --json
if [ "${BENCH_NUMPY_INV:-0}" = 1 ]; then
  python3 reference/link_bench.py --channel "$out/search_channel.npy" --noise-var 0.1 --inverse inv --repeat 1 --json
fi
echo "== numpy: joint search, 3 UAVs"
python3 reference/link_bench.py --channel "$out/search_channel.npy" --noise-var 0.1 --uavs 0,1,2 --inverse chol --repeat 3 --json
echo "== numpy: MMSE SINR evaluations (8x4, batched)"
python3 reference/link_bench.py --sinr-evals 1000000 --repeat 3 --json
echo "== numpy: channel synthesis from the same rays (einsum, matmul)"
python3 reference/link_bench.py --synth "$out/rays" --check "$out/rays/H.npy" --json
python3 reference/link_bench.py --synth "$out/rays" --check "$out/rays/H.npy" --synth-method matmul --json
echo "== bhu (criterion medians)"
cargo bench -q -p bhu-link --bench link 2>&1 | grep -E '^[a-z_]+/|time:|thrpt:'
