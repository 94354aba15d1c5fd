#!/usr/bin/env bash
# GPU check for a lent machine (device tool): install with the CUDA extra, show the device,
# benchmark crl/ucgr/mega and 1/4/16 vmapped seeds, then a short training. About 5 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv-gpu && .venv-gpu/bin/pip install -q -e ".[cuda]"
.venv-gpu/bin/python -c "import jax; print(jax.devices())"
out="${OUT:-/tmp}"
timeout 150 .venv-gpu/bin/ucgr bench --env pointmaze-u --methods crl,ucgr,mega --seeds 1,4,16 --rounds 16 --reps 3 \
  --out "$out/gpu_bench.json"
timeout 120 .venv-gpu/bin/ucgr train --env pointmaze-u --method ucgr --steps 2000000 --num-evals 5 --quiet \
  --run-dir "$out/gpu_run"
