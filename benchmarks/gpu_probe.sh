#!/usr/bin/env bash
# One GPU call: environment, the paper grid's wall time (with and without CUDA graphs for
# XLA's loops), MJX physics throughput by batch (up to the memory limit), the MJX levers.
# Usage on the device machine: bash benchmarks/gpu_probe.sh OUTDIR
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
python3 -c "import jax, mujoco; from cpgjax.physics import mjx; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" 2>&1 | tee -a "$out/gpu.txt"
cd benchmarks
timeout "${GRID_S:-170}" python3 paper_grid.py --seeds 10 --generations 10 2>&1 | tee "$out/grid_gpu.txt"
XLA_FLAGS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE \
  timeout "${GRID_S:-170}" python3 paper_grid.py --seeds 10 --generations 10 2>&1 | tee "$out/grid_gpu_cmdbuf.txt"
timeout "${PHYS_S:-110}" python3 physics_throughput.py --engines mjx --batch 1200 16384 131072 524288 --steps 100 --repeats 1 2>&1 | tee "$out/physics_gpu.txt"
timeout "${LEVERS_S:-120}" python3 mjx_levers.py --batch 4096 --steps 100 --check-steps 50 2>&1 | tee "$out/levers_gpu.txt"
