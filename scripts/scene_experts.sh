#!/usr/bin/env bash
# The expert at every scene size (docs/tasks_and_primitives.md, "Scenes of more cubes"):
#   scripts/scene_experts.sh [maniskill|robosuite] [workers]
# 200 seeds per (task, cubes, start) in ManiSkill, 100 in robosuite, one JSON line each in
# runs/scenes/experts_<backend>.jsonl. Rows already there are kept (rerun to continue after an
# interruption). ManiSkill: about 1.5 h on 2 cores with 1 worker; robosuite: about 1 h with 2.
set -euo pipefail
cd "$(dirname "$0")/.."
backend="${1:-maniskill}"
workers="${2:-1}"
case "$backend" in
  maniskill) episodes=200 ;;
  robosuite) episodes=100 ;;
  *) echo "usage: $0 [maniskill|robosuite] [workers]" >&2; exit 2 ;;
esac
out="runs/scenes/experts_${backend}.jsonl"
mkdir -p "$(dirname "$out")"
mapfile -t rows < <(grep -v '^#' scripts/scene_rows.txt)  # the rows of the tables, in their order
for cfg in "${rows[@]}"; do
  set -- $cfg
  key="$1 $2 $3"
  if [ -f "$out" ] && grep -q "\"key\": \"$key\"" "$out"; then continue; fi
  towers=""; [ "$3" = 1 ] && towers="--initial-towers"
  start=$(date +%s)
  json=$(OMP_NUM_THREADS=1 .venv/bin/dthrl expert --task "$1" --backend "$backend" --num-cubes "$2" $towers \
         --episodes "$episodes" --workers "$workers" --json --no-progress)
  echo "{\"key\": \"$key\", \"seconds\": $(( $(date +%s) - start )), \"report\": $json}" >> "$out"
done
