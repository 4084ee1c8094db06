#!/usr/bin/env bash
# Prepared GPU benchmark (< 3 minutes on one GPU): the Cornell box at 128x128 and a ~1.3M-triangle
# mesh (path samples/s and rays/s, experiments/bench_render.py), then closest-hit / any-hit rays/s
# on the 328k-triangle sphere and the teapot-in-a-stadium scene with renderer-sized and large ray
# batches (experiments/bench_accel.py --large). Needs jax with CUDA:
#   pip install -e . "jax[cuda12]"      (or carry the wheels to a machine without network)
# Usage: bash experiments/bench_gpu.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python -c "import jax; print(jax.__version__, jax.devices())"
export XLA_PYTHON_CLIENT_PREALLOCATE=false
timeout 110 python experiments/bench_render.py --spp 256 --lanes 262144 --large-subdiv 8 --large-spp 16 || true
timeout 60 python experiments/bench_accel.py --large bumpy,stadium --rays 65536,1048576 --repeat 2 || true
