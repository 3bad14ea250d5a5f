#!/usr/bin/env bash
# Second GPU call: the paper grid with MJX line search 5 (the lever that costs most on a
# GPU), with and without CUDA graphs for XLA's loops.
# Usage on the device machine: bash benchmarks/gpu_levers.sh OUTDIR
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
cd benchmarks
timeout 110 python3 paper_grid.py --seeds 10 --generations 2 --chunk 1 --ls-iterations 5 2>&1 | tee "$out/grid_ls5.txt"
XLA_FLAGS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE \
  timeout 90 python3 paper_grid.py --seeds 10 --generations 1 --chunk 1 --ls-iterations 5 2>&1 | tee "$out/grid_ls5_cmdbuf.txt"
