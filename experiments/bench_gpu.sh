#!/usr/bin/env bash
# Prepared GPU benchmark (< 3 minutes on one GPU): the Cornell box at 128x128 and a ~1.3M-triangle
# mesh, path samples/s and rays/s, via experiments/bench_render.py. Needs jax with CUDA:
#   pip install -e . "jax[cuda12]"      (or carry the wheels to a machine without network)
# Usage: bash experiments/bench_gpu.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python -c "import jax; print(jax.__version__, jax.devices())"
export XLA_PYTHON_CLIENT_PREALLOCATE=false
timeout 170 python experiments/bench_render.py --spp 256 --lanes 262144 --large-subdiv 8 --large-spp 16
