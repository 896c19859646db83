#!/usr/bin/env bash
# The ManiSkill expert at every scene size (docs/tasks_and_primitives.md, "Scenes of more cubes"):
# 200 seeds per (task, cubes, start), one JSON line each in runs/scenes/experts_maniskill.jsonl.
# Rows already there are kept (rerun to continue after an interruption). Takes about 1.5 h on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
out=runs/scenes/experts_maniskill.jsonl
mkdir -p "$(dirname "$out")"
for cfg in "stack 6 1" "stack 5 1" "sort 5 1" "stack 4 1" "sort 4 1" "stack 6 0" "stack 5 0" "stack 4 0" "sort 5 0" "sort 4 0" "stack 3 1" "sort 3 1"; do
  set -- $cfg
  key="$1 $2 $3"
  if [ -f "$out" ] && grep -q "\"key\": \"$key\"" "$out"; then continue; fi
  towers=""; [ "$3" = 1 ] && towers="--initial-towers"
  start=$(date +%s)
  json=$(OMP_NUM_THREADS=1 .venv/bin/dthrl expert --task "$1" --num-cubes "$2" $towers --episodes 200 --json --no-progress)
  echo "{\"key\": \"$key\", \"seconds\": $(( $(date +%s) - start )), \"report\": $json}" >> "$out"
done
