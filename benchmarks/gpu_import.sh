#!/usr/bin/env bash
# Puts the run folders a gpu_campaign.sh call brought back under results/: each folder of
# DIR/results.tar.part* replaces the tree's where the host's is further along (finished, or
# a newer checkpoint), and is left alone otherwise.  Run from the repository root:
#   bash benchmarks/gpu_import.sh DIR
# then commit results/.
set -eu
src=${1:-}
[ -n "$src" ] || { echo "usage: bash benchmarks/gpu_import.sh DIR (the folder with results.tar.part*)" >&2; exit 2; }
ls "$src"/results.tar.part* > /dev/null 2>&1 || { echo "no results.tar.part* in $src" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
cat "$src"/results.tar.part* | tar -x -C "$tmp"
progress() {  # a finished run counts past any generation; a missing folder as none
  if [ -f "$1/summary.json" ]; then echo 1000000000; return; fi
  ls "$1/checkpoints" 2>/dev/null | grep -E '^[0-9]+$' | sort -n | tail -1 || true
}
shown() { case ${1:-} in 1000000000) echo finished ;; "") echo none ;; *) echo "$1" ;; esac; }
(cd "$tmp" && find . -name config.json -printf '%h\n' | sort) | while read -r run; do
  run=${run#./}; here=results/$run
  host=$(progress "$tmp/$run"); tree=$(progress "$here")
  if [ "${host:-0}" -gt "${tree:-0}" ]; then
    echo "take $run: ${tree:-none} -> $(shown "$host")"
    rm -rf "$here"; mkdir -p "$(dirname "$here")"; cp -r "$tmp/$run" "$here"
    rm -f "$here/.writer.lock"
  else
    echo "keep $run: here $(shown "$tree"), host $(shown "$host")"
  fi
done
