#!/usr/bin/env bash
# Does work on the host's other cores slow MuJoCo Warp's program on the GPU?  One device call
# (about 8 minutes).  In the campaign of 2026-12-23 (one H100) the GPU's program of 10 runs
# took 4.9 s a generation in some stretches and about 20 s in others while the C engine
# trained on cores 2-15 (benchmarks/README.md, "Studies on one GPU host").  Each row times
# the same thing under one condition:
#   physics: MuJoCo Warp's episode_return on WORLDS worlds (physics_throughput.py), and
#   training: a short warp run (alternating_noisy, SEEDS seeds, a checkpoint every 4 generations),
#             its seconds a generation from metrics.csv (compile left out),
# alone on cores 0-1; beside the C engine on cores 2..; beside it with the GPU's program on
# cores 0-3; beside a disk writer (fsync'd 8 MB files, as checkpoints are written).
#   bash benchmarks/gpu_contention.sh OUTDIR        (WORLDS=5000 SEEDS=10 GENS=12)
set -u
out=$(realpath -m "${1:-/tmp/contention}"); mkdir -p "$out"; cd "$(dirname "$0")/.."
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
cores=$(nproc); worlds=${WORLDS:-5000}; report="$out/contention.txt"
echo "# $(nproc) cores; $(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null)" > "$report"

c_engine() {  # the C engine's physics on cores FIRST.., until killed
  CPGJAX_THREADS=$((cores - $1)) JAX_PLATFORMS=cpu taskset -c "$1-$((cores - 1))" \
    python3 benchmarks/physics_throughput.py --engines "raw rollout" --batch 20000 \
    --steps 1000 --repeats 1000 --error-max-batch 0 > /dev/null 2>&1 &
  echo $!
}
disk() {  # checkpoint-like writes: 8 MB files, each fsync'd, until killed
  python3 -c "
import os
while True:
    with open('/tmp/contention_disk', 'wb') as f:
        f.write(os.urandom(8 << 20)); f.flush(); os.fsync(f.fileno())
" > /dev/null 2>&1 &
  echo $!
}
measure() {  # NAME GPU_CORES LOAD(none|c|disk)
  local name=$1 gcores=$2 load=$3 pid=""
  case $load in c) pid=$(c_engine $(( ${gcores#*-} + 1 ))) ;; disk) pid=$(disk) ;; esac
  [ -n "$pid" ] && sleep 20  # the load at full speed first
  physics=$(taskset -c "$gcores" timeout 150 python3 benchmarks/physics_throughput.py \
    --engines warp --batch "$worlds" --steps 1000 --repeats 3 --error-max-batch 0 2>/dev/null \
    | awk -F'|' -v b="$worlds" '$3+0 == b {print $0}' | tail -1)
  rm -rf "$out/run_$name"
  taskset -c "$gcores" timeout 200 python3 -m cpgjax.run alternating_noisy --backend warp \
    --seeds "${SEEDS:-10}" --generations "${GENS:-12}" --chunk 4 --checkpoint-every 1 \
    --eval-episodes 1 --quiet --out "$out/run_$name" > "$out/run_$name.log" 2>&1
  train=$(python3 - "$out/run_$name/metrics.csv" <<'EOF'
import csv, sys
try:
    rows = [r for r in csv.DictReader(open(sys.argv[1])) if r["seed"] == "0"]
except OSError:
    sys.exit(print("no metrics.csv"))
ea = [float(r["wall_seconds"]) for r in rows if r["algorithm"] == rows[0]["algorithm"]]
print(f"{(ea[-1] - ea[3]) / (len(ea) - 4):.2f} s a generation (generations 5-{len(ea)})"
      if len(ea) > 4 else "too few generations")  # the first chunk holds the compile
EOF
)
  [ -n "$pid" ] && kill -- "$pid" 2>/dev/null; pkill -f physics_throughput.py 2>/dev/null; wait 2>/dev/null
  echo "| $name | cores $gcores | load: $load | training: $train | physics row: $physics" >> "$report"
}
measure alone 0-1 none
measure beside_c_engine 0-1 c
measure beside_c_engine_4_cores 0-3 c
measure beside_disk 0-1 disk
cat "$report"
