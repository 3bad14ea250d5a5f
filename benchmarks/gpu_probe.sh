#!/usr/bin/env bash
# First GPU call: environment, MJX physics throughput by batch (up to the memory limit),
# the MJX speed levers, trainer generations/s.
# Usage on the device machine: bash benchmarks/gpu_probe.sh OUTDIR
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
python3 -c "import jax, mujoco; from cpgjax.physics import mjx; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1 | tee -a "$out/gpu.txt"
cd benchmarks
timeout 200 python3 physics_throughput.py --backends mjx --batch 256 2048 16384 131072 524288 --steps 100 --repeats 1 2>&1 | tee "$out/physics_gpu.txt"
timeout 250 python3 mjx_levers.py --batch 4096 --steps 100 --check-steps 50 2>&1 | tee "$out/levers_gpu.txt"
timeout 120 python3 generations_per_second.py --backends mjx --algorithms ea --seeds 10 100 --gens 2 2>&1 | tee "$out/gens_gpu.txt"
