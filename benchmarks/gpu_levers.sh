#!/usr/bin/env bash
# Second GPU call: the paper grid with MJX solver iterations 10 / line search 10, the
# solver levers against the model defaults, and the grid again with CUDA graphs.
# Usage on the device machine: bash benchmarks/gpu_levers.sh OUTDIR
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
cd benchmarks
timeout 170 python3 paper_grid.py --seeds 10 --generations 10 --chunk 5 --iterations 10 --ls-iterations 10 2>&1 | tee "$out/grid_it10.txt"
timeout 150 python3 mjx_levers.py --batch 4096 --steps 100 --check-steps 50 --levers 2 5 7 2>&1 | tee "$out/levers2.txt"
XLA_FLAGS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE \
  timeout 110 python3 paper_grid.py --seeds 10 --generations 5 --chunk 5 --iterations 10 --ls-iterations 10 2>&1 | tee "$out/grid_it10_cmdbuf.txt"
