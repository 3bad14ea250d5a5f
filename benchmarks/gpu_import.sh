#!/usr/bin/env bash
# Puts the run folders a gpu_campaign.sh call brought back under results/: each folder of
# DIR/results.tar.part* replaces the tree's where the host's is further along (finished, or
# more generations trained: cpgjax.folders' rules), and is left alone otherwise.  Run from
# the repository root:
#   bash benchmarks/gpu_import.sh DIR
# then commit results/.
set -eu
src=${1:-}
[ -n "$src" ] || { echo "usage: bash benchmarks/gpu_import.sh DIR (the folder with results.tar.part*)" >&2; exit 2; }
ls "$src"/results.tar.part* > /dev/null 2>&1 || { echo "no results.tar.part* in $src" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cat "$src"/results.tar.part* | tar -x -C "$tmp"
PYTHONPATH="$(pwd)${PYTHONPATH:+:$PYTHONPATH}" python3 - "$tmp" results <<'PY'
import shutil
import sys
from pathlib import Path

from cpgjax import folders

host, tree = Path(sys.argv[1]), Path(sys.argv[2])


def progress(rf: folders.RunFolder) -> float:
    """A finished run is past any generation; a folder with nothing trained is at 0."""
    return float("inf") if rf.finished() else rf.generations_done()


def shown(p: float) -> str:
    return "finished" if p == float("inf") else str(int(p)) if p else "none"


for theirs, _ in folders.find([host]):
    run = theirs.path.relative_to(host)
    ours = folders.RunFolder(tree / run)
    a, b = progress(theirs), progress(ours)
    if a > b:
        print(f"take {run}: {shown(b)} -> {shown(a)}")
        shutil.rmtree(ours.path, ignore_errors=True)
        shutil.copytree(theirs.path, ours.path)
        (ours.path / folders.LOCK_FILE).unlink(missing_ok=True)  # the host's writer's
    else:
        print(f"keep {run}: here {shown(b)}, host {shown(a)}")
PY
