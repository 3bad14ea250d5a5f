#!/usr/bin/env bash
# Does work on the host's other cores slow MuJoCo Warp's program on the GPU?  In the campaign
# of 2026-12-23 (one H100) the GPU's program of 10 runs took 4.9 s a generation in some
# stretches and about 20 s in others while the C engine trained on cores 2-15
# (benchmarks/README.md, "Studies on one GPU host").  Each row times the same two things
# under one condition:
#   physics: MuJoCo Warp's episode_return on WORLDS worlds (physics_throughput.py), and
#   training: a short warp run (alternating_noisy, SEEDS seeds, a checkpoint every 4
#             generations), its seconds a generation from metrics.csv (compile left out).
# Conditions (CONDITIONS, in order; up to 4.5 minutes each, so two calls of 10 minutes):
#   alone             the GPU's program on cores 0-1, nothing beside it
#   c_training_4      a C-engine training program (JAX on the CPU) on cores 4.., the GPU's on 0-3
#   c_training        the same on cores 2.., the GPU's on 0-1
#   c_physics         the C engine's physics alone (no JAX) on cores 2..
#   disk              a disk writer on cores 2.. (fsync'd 8 MB files, as checkpoints are written)
#   CONDITIONS="alone c_training" bash benchmarks/gpu_contention.sh OUTDIR
#   CONDITIONS="c_training_4 c_physics disk" bash benchmarks/gpu_contention.sh OUTDIR   (next call)
set -u
out=$(realpath -m "${1:-/tmp/contention}"); mkdir -p "$out"; cd "$(dirname "$0")/.."
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
cores=$(nproc); worlds=${WORLDS:-5000}; report="$out/contention.txt"; pid=""
echo "# $cores cores; $(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null)" >> "$report"
trap '[ -n "$pid" ] && kill "$pid" 2>/dev/null' EXIT

start_load() {  # KIND FIRST_CORE: a load in the background of this shell ($pid)
  local first=$2 c="CPGJAX_THREADS=$((cores - $2)) JAX_PLATFORMS=cpu"
  case $1 in
    c_training) rm -rf /tmp/contention_c
      env $c taskset -c "$first-$((cores - 1))" python3 -m cpgjax.run alternating_noisy \
        --backend mujoco --seeds 40 --generations 100000 --quiet --out /tmp/contention_c \
        > "$out/c_training.log" 2>&1 & ;;
    c_physics)
      env $c taskset -c "$first-$((cores - 1))" python3 benchmarks/physics_throughput.py \
        --engines "raw rollout" --batch 20000 --steps 1000 --repeats 1000 --error-max-batch 0 \
        > /dev/null 2>&1 & ;;
    disk) taskset -c "$first-$((cores - 1))" python3 -c "
import os
block = os.urandom(8 << 20)
while True:
    with open('/tmp/contention_disk', 'wb') as f:
        f.write(block); f.flush(); os.fsync(f.fileno())
" > /dev/null 2>&1 & ;;
  esac
  pid=$!
}

stop_load() {  # SIGTERM lets a training program end its chunk: wait for it to be gone
  [ -n "$pid" ] && { kill "$pid" 2>/dev/null; wait "$pid" 2>/dev/null; }
  pid=""
}

pace() {  # METRICS_CSV: seconds a generation after the first chunk (it holds the compile)
  python3 - "$1" <<'EOF'
import csv, sys
try:
    rows = [r for r in csv.DictReader(open(sys.argv[1])) if r["seed"] == "0"]
except OSError:
    sys.exit(print("no metrics.csv"))
ea = [float(r["wall_seconds"]) for r in rows if r["algorithm"] == (rows or [{}])[0].get("algorithm")]
print(f"{(ea[-1] - ea[3]) / (len(ea) - 4):.2f} s a generation (generations 5-{len(ea)})"
      if len(ea) > 4 else f"{len(ea)} generations: too few")
EOF
}

measure() {  # NAME GPU_CORES LOAD
  local name=$1 gcores=$2 physics train
  physics=$(taskset -c "$gcores" timeout -k 5 100 python3 benchmarks/physics_throughput.py \
    --engines warp --batch "$worlds" --steps 1000 --repeats 2 --error-max-batch 0 \
    2> "$out/physics_$name.err" | awk -F'|' -v b="$worlds" '$3+0 == b' | tail -1)
  rm -rf "$out/run_$name"
  taskset -c "$gcores" timeout -k 20 110 python3 -m cpgjax.run alternating_noisy --backend warp \
    --seeds "${SEEDS:-10}" --generations "${GENS:-12}" --chunk 4 --checkpoint-every 1 \
    --eval-episodes 1 --quiet --out "$out/run_$name" > "$out/run_$name.log" 2>&1
  train=$(pace "$out/run_$name/metrics.csv")
  echo "| $name | cores $gcores | load: $3 | training: $train | physics row: ${physics:-none (see physics_$name.err)}" >> "$report"
}

for condition in ${CONDITIONS:-alone c_training}; do
  case $condition in
    alone) measure alone 0-1 none ;;
    c_training_4) start_load c_training 4; sleep 60  # its compile first: time it training
      measure c_training_4 0-3 "C-engine training on 4-$((cores - 1))"
      echo "  the C engine's own pace: $(pace /tmp/contention_c/metrics.csv)" >> "$report"
      stop_load ;;
    c_training) start_load c_training 2; sleep 60
      measure c_training 0-1 "C-engine training on 2-$((cores - 1))"
      echo "  the C engine's own pace: $(pace /tmp/contention_c/metrics.csv)" >> "$report"
      stop_load ;;
    c_physics) start_load c_physics 2; sleep 15
      measure c_physics 0-1 "C-engine physics on 2-$((cores - 1))"; stop_load ;;
    disk) start_load disk 2; sleep 5
      measure disk 0-1 "disk writer on 2-$((cores - 1))"; stop_load ;;
    *) echo "CONDITIONS: $condition; allowed: alone c_training_4 c_training c_physics disk" >&2
       exit 2 ;;
  esac
done
cat "$report"
