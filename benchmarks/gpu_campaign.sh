#!/usr/bin/env bash
# One slice (one device call, at most ~9 minutes) of the campaign on a GPU host, used whole.
# PHASE=train: `cpgjax.study STUDIES --engines warp,mujoco` splits the runs between MuJoCo
# Warp on the GPU and the C engine on the host's other cores and trains both at once (its
# --list, the projection, goes to OUTDIR/plan.txt first; ONLY: which of their runs).
# PHASE=measure: the C engine trains CPU_STUDY (ONLY: its runs) on cores 4.. while the GPU
# measures warp's determinism cost and the ISA check of the pinned tests, then trains
# GPU_STUDY for what is left.
#   bash benchmarks/gpu_campaign.sh PHASE OUTDIR
# Studies live in /tmp/host_results on the host while it stays warm (copied from the tree's
# results/ the first time); every call brings back the run folders it wrote as
# OUTDIR/results.tar.part*: `bash benchmarks/gpu_import.sh OUTDIR` puts them back under
# results/; commit them after every call.  MIN: each program's budget in minutes.
# OUTDIR/monitor.csv: seconds into the call, the host's load, then the GPU's SM and memory clocks
# (MHz), utilisation, memory used, power, temperature and active throttle reasons, every 10 s.
set -u
phase=$1; out=${2:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
cores=$(nproc); hr=/tmp/host_results; min=${MIN:-8}
[ -d "$hr" ] || cp -r results "$hr"
stamp=$(mktemp)  # this call's start: a run folder with a file newer than it was written now
python3 -m cpgjax.versions > "$out/versions.txt" 2>&1
s=$(date +%s)
gpu() { taskset -c 0-3 "$@"; }
# the GPU's clocks, load and throttle reasons and the host's load every 10 s (OUTDIR/monitor.csv),
# to read a slow stretch of a program's generations against
smi() { local r; r=$(nvidia-smi --format=csv,noheader --query-gpu="$1" 2>/dev/null) && echo "${r// /}"; }
(while :; do
   why=$(smi clocks_event_reasons.active || smi clocks_throttle_reasons.active)
   echo "$(( $(date +%s) - s )),$(cut -d' ' -f1 /proc/loadavg),$(smi \
     clocks.sm,clocks.mem,utilization.gpu,memory.used,power.draw,temperature.gpu),$why"
   sleep 10
 done > "$out/monitor.csv") &
monitor=$!
trap 'kill $monitor 2>/dev/null' EXIT
case $phase in
  measure)
    CPGJAX_THREADS=$((cores - 4)) taskset -c 4-$((cores - 1)) python3 -m cpgjax.study \
      "${CPU_STUDY:-paper}" ${ONLY:+--only "$ONLY"} --backend mujoco --out "$hr" \
      --budget-minutes "$min" --checkpoint-every 1 --quiet > "$out/cpu_study.log" 2>&1 &
    cpu=$!
    # the pinned-number tests on this host's CPU: its own ISA, then capped at AVX2 as the tests do
    (JAX_PLATFORMS=cpu CPGJAX_THREADS=1 taskset -c 0 python3 -c "from cpgjax import versions; print('host ISA', versions.cpu_isa())"
     for flags in "--xla_cpu_max_isa=AVX2" "--xla_cpu_max_isa=AVX512"; do
       echo "XLA_FLAGS=$flags"
       JAX_PLATFORMS=cpu CPGJAX_THREADS=1 XLA_FLAGS="$flags" taskset -c 0 timeout 300 python3 -m pytest -q -p no:cacheprovider \
         -o addopts="" "tests/test_config.py::test_a_first_format_run_resumes_to_its_own_numbers" 2>&1 | grep -E "index|passed|failed" | head -3
     done) > "$out/isa_check.txt" 2>&1 &
    isa=$!
    (cd benchmarks && gpu timeout $((min * 60)) python3 physics_throughput.py \
      --engines warp "warp, deterministic contacts" "warp, deterministic all" \
      --batch 1200 16384 --steps 100 --repeats 2 --error-max-batch 0) 2>&1 | grep -v "^Module" > "$out/determinism_cost.txt"
    wait "$isa"
    # the cheapest determinism that makes two calls equal at 1,200 worlds, if within 30 %
    det=$(python3 - "$out/determinism_cost.txt" <<'EOF2'
import sys
rows = {}
for line in open(sys.argv[1]):
    c = [x.strip() for x in line.split("|")[1:-1]]
    if len(c) > 11 and c[1] == "1200":
        rows[c[0]] = (float(c[7]), c[11] == "yes")
base = rows.get("warp", (None,))[0]
pick = "none"
for name, det in (("warp, deterministic contacts", "contacts"), ("warp, deterministic all", "all")):
    if base and name in rows and rows[name][1] and rows[name][0] <= 1.3 * base:
        pick = det
        break
print(pick)
EOF2
)
    echo "determinism chosen for the GPU study: ${det:-none}" >> "$out/determinism_cost.txt"
    left=$(( min * 60 - ($(date +%s) - s) ))  # what is left of the slice: the GPU trains
    if [ "$left" -gt 120 ]; then
      gpu python3 -m cpgjax.study "${GPU_STUDY:-strategies}" ${GPU_ONLY:+--only "$GPU_ONLY"} \
        --backend warp --warp-deterministic "${det:-none}" --out "$hr" --budget-minutes "$(( left / 60 ))" \
        --checkpoint-every 1 --quiet > "$out/gpu_study.log" 2>&1
      echo "gpu study exit $? after $(( $(date +%s) - s )) s" >> "$out/gpu_study.log"
    fi ;;
  train)
    python3 -m cpgjax.study "${STUDIES:-paper,strategies}" ${ONLY:+--only "$ONLY"} --engines warp,mujoco \
      --out "$hr" --list > "$out/plan.txt" 2>&1
    python3 -m cpgjax.study "${STUDIES:-paper,strategies}" ${ONLY:+--only "$ONLY"} --engines warp,mujoco \
      --out "$hr" --budget-minutes "$min" --checkpoint-every 1 ${WARP_ARGS:-} > "$out/gpu_study.log" 2>&1
    echo "split exit $? after $(( $(date +%s) - s )) s" >> "$out/gpu_study.log" ;;
  *) echo "phase: one of measure, train" >&2; exit 2 ;;
esac
if [ -n "${cpu:-}" ]; then
  wait "$cpu"
  echo "cpu study exit $? after $(( $(date +%s) - s )) s" >> "$out/cpu_study.log"
fi
# the run folders (cpgjax.folders.find) this call wrote, whole, in one archive (a deep
# folder does not come back) in parts under the 16 MiB a file may bring; uncompressed
# (their checkpoints are compressed already: the 8 warp runs of a call come to about 5 MB):
# cat OUTDIR/results.tar.part* | tar -x -C DIR
rm -f "$out"/results.tar.part*
python3 - "$hr" "$stamp" > "$out/written.txt" <<'PY'
import os
import sys
from pathlib import Path

from cpgjax import folders

root, since = Path(sys.argv[1]), os.stat(sys.argv[2]).st_mtime_ns
for rf, _ in folders.find([root]):
    if any(p.is_file() and p.stat().st_mtime_ns > since for p in rf.path.rglob("*")):
        print(rf.path.relative_to(root))
PY
if [ -s "$out/written.txt" ]; then
  tar -c -C "$hr" -T "$out/written.txt" | split -b 15m -d - "$out/results.tar.part"
  [ "${PIPESTATUS[0]}" = 0 ] || echo "tar of $hr failed: the parts are incomplete" >&2
fi
rm -f "$stamp"
