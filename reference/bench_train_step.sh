#!/usr/bin/env bash
# One training step of the PyTorch reference of bhu's perception model (nano presets, batch 1,
# 4 UAVs × 3 frames, 224×480, BEV 200×200 at 0.5 m), median over repeats after one warm-up.
# Prints a Markdown table and one JSON line (the last line of stdout).
#
#   bash reference/bench_train_step.sh [threads] [repeats] [extra perception_torch.py args]
#   e.g. bash reference/bench_train_step.sh 2 5
#        bash reference/bench_train_step.sh 2 3 --backbone tiny
#
# Needs python3 with torch and numpy (pip install torch numpy). CPU only.
set -euo pipefail
threads=${1:-2}
repeats=${2:-5}
shift $(( $# > 2 ? 2 : $# ))
here=$(cd "$(dirname "$0")" && pwd)
python3 -c 'import torch, numpy' 2>/dev/null || { echo "needs torch and numpy: pip install torch numpy" >&2; exit 1; }
# Pin the intra-op pool to the requested threads (torch.set_num_threads is also called).
export OMP_NUM_THREADS=$threads MKL_NUM_THREADS=$threads
python3 "$here/perception_torch.py" --check --threads "$threads" >&2
exec python3 "$here/perception_torch.py" --bench --threads "$threads" --repeats "$repeats" "$@"
