#!/usr/bin/env bash
# The accelerator checks left open by issues 2 and 3, in one run, for a session that is
# lent a GPU (each start of such a machine costs minutes of a small budget):
#   - benchmarks/world_steps.py: world steps per second at batch 1, 64 and 1024
#     (issue 2's target: batch 1024 >= 50x the per-episode throughput of batch 1);
#   - benchmarks/despot_search.py --vmap: DESPOT scenario-steps per second at batch 1
#     and 64, lax.map and vmap (issue 3's target: batch 64 >= 10x batch 1).
# It runs on the machine's own Python (the device image has JAX with CUDA, Flax, Optax,
# Orbax, PyYAML, matplotlib, imageio, tqdm), with this checkout on PYTHONPATH, and writes
# the logs and JSON under $OUT (default results/device). Each benchmark has its own time
# limit, so one slow part still leaves the others' figures.
#
#   bash benchmarks/device_checks.sh              # on the device (its python3)
#   PYTHON=.venv/bin/python bash benchmarks/device_checks.sh   # elsewhere
set -uo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
out="${OUT:-results/device}"
mkdir -p "$out"
"$python" -c "import jax; print('jax', jax.__version__, jax.devices())" 2>&1 | tee "$out/devices.txt"
timeout "${WORLD_LIMIT_S:-200}" "$python" benchmarks/world_steps.py --json "$out/world_steps.json" \
    2>&1 | tee "$out/world_steps.log"
timeout "${DESPOT_LIMIT_S:-240}" "$python" benchmarks/despot_search.py --vmap --batch 64 \
    --repeats 3 2>&1 | tee "$out/despot_search.log"
