#!/usr/bin/env bash
# Does work on the host's other cores slow MuJoCo Warp's program on the GPU?  One device call
# (about 9 minutes).  In the campaign of 2026-12-23 (one H100) the GPU's program of 10 runs
# took 4.9 s a generation in some stretches and about 20 s in others while the C engine
# trained on cores 2-15 (benchmarks/README.md, "Studies on one GPU host").  Each row times
# the same two things under one condition:
#   physics: MuJoCo Warp's episode_return on WORLDS worlds (physics_throughput.py), and
#   training: a short warp run (alternating_noisy, SEEDS seeds, a checkpoint every 4
#             generations), its seconds a generation from metrics.csv (compile left out),
# alone on cores 0-1; beside a C-engine training program (JAX on the CPU, the C engine on
# cores 2..), with the GPU's program on cores 0-1 and on 0-3; beside the C engine's physics
# alone (no JAX); beside a disk writer (fsync'd 8 MB files, as checkpoints are written).
#   bash benchmarks/gpu_contention.sh OUTDIR        (WORLDS=5000 SEEDS=10 GENS=12)
set -u
out=$(realpath -m "${1:-/tmp/contention}"); mkdir -p "$out"; cd "$(dirname "$0")/.."
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
cores=$(nproc); worlds=${WORLDS:-5000}; report="$out/contention.txt"
echo "# $cores cores; $(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null)" > "$report"
c_env() { echo "CPGJAX_THREADS=$((cores - $1)) JAX_PLATFORMS=cpu taskset -c $1-$((cores - 1))"; }

load() {  # KIND FIRST_CORE: start a load in the background, print its pid
  case $1 in
    c_training) rm -rf /tmp/contention_c
      env $(c_env "$2") python3 -m cpgjax.run alternating_noisy --backend mujoco --seeds 40 \
        --generations 100000 --quiet --out /tmp/contention_c > "$out/c_training.log" 2>&1 & ;;
    c_physics)
      env $(c_env "$2") python3 benchmarks/physics_throughput.py --engines "raw rollout" \
        --batch 20000 --steps 1000 --repeats 1000 --error-max-batch 0 > /dev/null 2>&1 & ;;
    disk) python3 -c "
import os
while True:
    with open('/tmp/contention_disk', 'wb') as f:
        f.write(os.urandom(8 << 20)); f.flush(); os.fsync(f.fileno())
" > /dev/null 2>&1 & ;;
  esac
  echo $!
}

measure() {  # NAME GPU_CORES LOAD
  local name=$1 gcores=$2 physics train
  physics=$(taskset -c "$gcores" timeout 120 python3 benchmarks/physics_throughput.py \
    --engines warp --batch "$worlds" --steps 1000 --repeats 2 --error-max-batch 0 2>/dev/null \
    | awk -F'|' -v b="$worlds" '$3+0 == b' | tail -1)
  rm -rf "$out/run_$name"
  taskset -c "$gcores" timeout 150 python3 -m cpgjax.run alternating_noisy --backend warp \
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
  echo "| $name | cores $gcores | load: $3 | training: $train | physics row: $physics" >> "$report"
}

measure alone 0-1 none
pid=$(load c_training 4); sleep 60  # its compile first: time it training
measure beside_c_training_4_cores 0-3 "c_training on 4-$((cores - 1))"
kill "$pid"; wait "$pid" 2>/dev/null
pid=$(load c_training 2); sleep 60
measure beside_c_training 0-1 "c_training on 2-$((cores - 1))"
tail -2 "$out/c_training.log" >> "$report"
kill "$pid"; wait "$pid" 2>/dev/null
pid=$(load c_physics 2); sleep 15
measure beside_c_physics 0-1 "c_physics on 2-$((cores - 1))"
kill "$pid"; wait "$pid" 2>/dev/null
pid=$(load disk 0); sleep 5
measure beside_disk 0-1 disk
kill "$pid"; wait "$pid" 2>/dev/null
cat "$report"
