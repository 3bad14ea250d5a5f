#!/usr/bin/env bash
# One GPU call after gpu_warp.sh: is the warp backend reproducible, does a killed run resume
# to the uninterrupted numbers, and what does a generation of the paper grid cost at 10 and
# 100 seeds.  Usage on the device machine: bash benchmarks/gpu_checks.sh OUTDIR
# (RUNS="a" skips the second uninterrupted run; RESUME=0 the killed one, GRID=0 the timing)
set -u
out=${1:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
d=/tmp/gpu_checks; rm -rf "$d"; mkdir -p "$d"
args="alternating_noisy --backend ${BACKEND:-warp} --seeds ${SEEDS:-10} --generations ${GENS:-6} --steps ${STEPS:-1000} --chunk 1 --checkpoint-every 1 --eval-episodes 1 --quiet"
{
  for r in ${RUNS:-a b}; do
    s=$(date +%s.%N)
    python3 -m cpgjax.run $args --out "$d/$r" 2>&1 | grep -v "^Module" | tail -n 3
    echo "run $r: $(python3 -c "print(round($(date +%s.%N) - $s, 1))") s"
  done
  # killed with SIGINT after KILL_S seconds (it checkpoints), then resumed
  [ "${RESUME:-1}" = 1 ] && timeout -s INT "${KILL_S:-45}" python3 -m cpgjax.run $args --out "$d/c" 2>&1 | grep -v "^Module" | tail -n 2
  if [ "${RESUME:-1}" = 1 ]; then
    echo "run c stopped with exit ${PIPESTATUS[0]}"; ls "$d/c/checkpoints" 2>/dev/null | tr '\n' ' '; echo
    python3 -m cpgjax.run $args --out "$d/c" --resume 2>&1 | grep -v "^Module" | tail -n 2
  fi
  python3 - "$d" <<'EOF'
import csv, sys
import numpy as np
d = sys.argv[1]
def rows(r):
    with open(f"{d}/{r}/metrics.csv") as f:
        return [row[:7] for row in csv.reader(f)]
def params(r, alg):
    with np.load(f"{d}/{r}/best_params_{alg}.npz") as z:
        return {k: z[k] for k in z.files}
a = rows("a")
import os
for other in [x for x in ("b", "c") if os.path.exists(f"{d}/{x}/metrics.csv")]:
    o = rows(other)
    same = a == o
    diff = 0.0
    if not same and len(a) == len(o):
        for x, y in zip(a[1:], o[1:]):
            for u, v in zip(x[4:6], y[4:6]):
                diff = max(diff, abs(float(u) - float(v)) / max(1.0, abs(float(u))))
    pa, po = params("a", "ea"), params(other, "ea")
    psame = all(np.array_equal(pa[k], po[k]) for k in pa)
    print(f"a vs {other}: metrics identical {same} (max rel diff of best/mean {diff:.3g}), "
          f"EA best params identical {psame}")
EOF
} 2>&1 | tee "$out/determinism.txt"
[ "${GRID:-1}" = 1 ] && (cd benchmarks
 for s in 10 100; do
   timeout 200 python3 paper_grid.py --seeds $s --generations 4 --chunk 2 2>&1 | grep -v "^Module" | tail -n 6
 done) 2>&1 | tee "$out/grid_timing.txt"
