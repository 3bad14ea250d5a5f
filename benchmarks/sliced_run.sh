#!/usr/bin/env bash
# A run sliced by its budget and resumed, against the same run uninterrupted, on one engine:
# every metrics.csv number but the wall time compared exactly.  On a GPU, MuJoCo Warp's
# deterministic execution (DET, default all) is what can make them equal.
#   bash benchmarks/sliced_run.sh OUTDIR      (BACKEND=warp GENS=6 STEPS=300 SLICE_MIN=0.01)
# The budget is checked after each chunk (of one generation): slices 1-3 train one each.
set -u
out=$(realpath -m "${1:-/tmp/sliced}"); rm -rf "$out/whole" "$out/sliced" "$out"/*.log
mkdir -p "$out"; cd "$(dirname "$0")/.."  # the repository root: the cpgjax it imports
export PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}"
backend=${BACKEND:-warp}
args=(nominal --seeds 2 --generations "${GENS:-6}" --steps "${STEPS:-300}" --backend "$backend"
      --chunk 1 --checkpoint-every 1 --eval-episodes 1 --quiet)
[ "$backend" = warp ] && args+=(--warp-deterministic "${DET:-all}")
python3 -m cpgjax.run "${args[@]}" --out "$out/whole" > "$out/whole.log" 2>&1
echo "uninterrupted: exit $?" > "$out/sliced.txt"
for slice in 1 2 3 4; do  # budgeted slices (exit 3 each), then one to the end
  budget=(--budget-minutes "${SLICE_MIN:-0.01}"); [ "$slice" = 4 ] && budget=()
  resume=(--resume); [ "$slice" = 1 ] && resume=()
  python3 -m cpgjax.run "${args[@]}" --out "$out/sliced" "${resume[@]}" "${budget[@]}" \
    >> "$out/sliced.log" 2>&1
  code=$?
  echo "slice $slice: exit $code, at generation $(tail -1 "$out/sliced/metrics.csv" 2>/dev/null \
    | cut -d, -f4)" >> "$out/sliced.txt"
  [ "$code" = 3 ] || break
done
python3 - "$out" >> "$out/sliced.txt" <<'EOF'
import csv, sys
from pathlib import Path

def rows(run):
    with open(Path(sys.argv[1]) / run / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_seconds"} for r in csv.DictReader(f)]

a, b = rows("whole"), rows("sliced")
same = [x == y for x, y in zip(a, b)]
if len(a) != len(b):
    print(f"{len(a)} and {len(b)} rows: the sliced run did not reach the end")
elif all(same):
    print(f"{len(a)} rows each: identical")
else:
    print(f"{len(a)} rows each: {same.count(False)} differ, the first {a[same.index(False)]}")
EOF
cat "$out/sliced.txt"
