#!/usr/bin/env bash
# The shortest GPU measurement (about 4 minutes): MuJoCo Warp raw and through the warp
# backend at two batch sizes, then two identical warp runs compared bit for bit.
# Usage on the device machine: bash benchmarks/gpu_quick.sh OUTDIR
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$out/env.txt"
python3 -c "import jax, mujoco, warp, importlib.metadata as m; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__, 'mujoco-mjx', m.version('mujoco-mjx'), 'warp', warp.__version__)" >> "$out/env.txt" 2>&1
(cd benchmarks && timeout "${PHYSICS_S:-110}" python3 physics_throughput.py --engines "raw mjwarp" warp --batch 1200 16384 --steps 100 --repeats 1) 2>&1 | grep -v "^Module" > "$out/physics.txt"
SEEDS=${SEEDS:-10} GENS=${GENS:-2} STEPS=${STEPS:-200} RESUME=0 GRID=0 bash benchmarks/gpu_checks.sh "$out"
