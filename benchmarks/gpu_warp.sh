#!/usr/bin/env bash
# One GPU call: versions, physics throughput of every engine by batch (the warp rows up to
# the memory limit), then the paper grid on the default backend for as long as RUN_S allows
# (interrupted with Ctrl-C's signal, so it checkpoints; the next call resumes it).
# Usage on the device machine: bash benchmarks/gpu_warp.sh OUTDIR [RUN_TAR]
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/env.txt"
python3 -c "import jax, mujoco, warp, importlib.metadata as m; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__, 'mujoco-mjx', m.version('mujoco-mjx'), 'warp', warp.__version__)" 2>&1 | tee -a "$out/env.txt"
if [ "${PHYSICS:-1}" = 1 ]; then
  (cd benchmarks
   t="python3 physics_throughput.py --steps 100"
   timeout 150 $t --engines "raw mjwarp" warp --batch 1200 16384 131072 --repeats 2
   [ "${C_ROWS:-1}" = 1 ] && timeout 60 $t --engines "raw rollout" mujoco --batch 1200 16384 --repeats 1
   timeout 70 $t --engines "raw mjwarp" warp --batch 524288 1048576 2097152 --repeats 1
   timeout 90 $t --engines mjx "mjx, its own line search" --batch 1200 16384 --repeats 1
   timeout 60 $t --engines "warp, episode graph" "raw mjwarp, no early exit" --batch 1200 16384 --repeats 2
  ) 2>&1 | grep -v "^Module" | tee "$out/physics.txt"
fi
if [ "${RUN_S:-0}" -gt 0 ]; then
  run=/tmp/runs; resume=""
  if [ -n "${2:-}" ] && [ -f "$2" ]; then mkdir -p "$run" && tar -xf "$2" -C "$run" && resume="--resume"; fi
  start=$(date +%s)
  timeout -s INT "$RUN_S" python3 -m cpgjax.run all --seeds "${SEEDS:-10}" --out "$run" $resume 2>&1 | grep -v "^Module" | tr '\r' '\n' | grep -v "^\s*$" | tail -n 60 | tee "$out/grid.txt"
  echo "call wall s $(( $(date +%s) - start ))" | tee -a "$out/grid.txt"
  tar -cf "$out/run.tar" -C "$run" .
fi
