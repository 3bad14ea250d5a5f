#!/usr/bin/env bash
# First GPU call: environment, MJX physics throughput by batch, trainer generations/s.
# Usage on the device machine: bash benchmarks/gpu_probe.sh OUTDIR
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
python3 -c "import jax, mujoco; from cpgjax.physics import mjx; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" | tee -a "$out/gpu.txt"
cd benchmarks
timeout 330 python3 physics_throughput.py --backends mjx --batch 256 1024 4096 16384 65536 --steps 1000 --repeats 1 2>&1 | tee "$out/physics_gpu.txt"
timeout 200 python3 generations_per_second.py --backends mjx --seeds 1 10 100 --gens 3 2>&1 | tee "$out/gens_gpu.txt"
