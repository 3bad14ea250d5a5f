#!/usr/bin/env bash
# One GPU session in three calls, the host's cores training a study beside the GPU:
#   bash benchmarks/gpu_session.sh physics OUTDIR   # the physics table (gpu_warp.sh)
#   bash benchmarks/gpu_session.sh checks OUTDIR    # determinism, kill-resume, grid timing
#   bash benchmarks/gpu_session.sh grid OUTDIR      # `run all --seeds 10` end to end
# The C engine's rows are timed first on all cores; then the GPU work runs on cores 0-3
# and the study (STUDY, default noise: every unfinished run in one program, or those ONLY
# names; the C engine, nice'd) on the others, stopping with a checkpoint STUDY_MIN
# minutes in.  Its folder is copied to OUTDIR/results: put it back under results/ before
# the next call, which resumes it.
set -u
phase=$1; out=${2:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL=egl
cores=$(nproc)
study() {
  taskset -c 4-$((cores - 1)) nice -n 19 python3 -m cpgjax.study "${STUDY:-noise}" \
    ${ONLY:+--only "$ONLY"} --seeds 10 --backend mujoco \
    --budget-minutes "${STUDY_MIN:-8}" --quiet > "$out/study.log" 2>&1 &
}
gpu() { taskset -c 0-3 "$@"; }
case $phase in
  physics)
    (cd benchmarks && timeout 60 python3 physics_throughput.py --engines "raw rollout" mujoco \
      --batch 1200 16384 --steps 100 --repeats 1) 2>&1 | grep -v "^Module" > "$out/physics_c.txt"
    study; pid=$!
    C_ROWS=0 PHYSICS=1 RUN_S=0 gpu bash benchmarks/gpu_warp.sh "$out" ;;
  checks)
    study; pid=$!
    gpu bash benchmarks/gpu_checks.sh "$out" ;;
  grid)
    study; pid=$!
    s=$(date +%s)
    gpu timeout "${RUN_S:-420}" python3 -m cpgjax.run all --seeds 10 \
      --generations "${GENS:-100}" --out /tmp/grid --quiet 2>&1 | grep -v "^Module" \
      | tail -n 40 > "$out/grid_all.txt"
    echo "exit ${PIPESTATUS[0]}; wall s $(( $(date +%s) - s ))" >> "$out/grid_all.txt"
    tar -cf "$out/grid.tar" --exclude=checkpoints --exclude="*.png" -C /tmp grid ;;
  *) echo "phase: one of physics, checks, grid" >&2; exit 2 ;;
esac
wait "$pid"
echo "study exit $?" >> "$out/study.log"
mkdir -p "$out/results" && cp -r "results/${STUDY:-noise}" "$out/results/"
