#!/usr/bin/env bash
# Cross-simulator parity at every scene size (docs/tasks_and_primitives.md, "Scenes of more cubes"):
#   scripts/scene_parity.sh [part parts]
# 50 seeds per (task, cubes, start), one `dthrl parity --json` line each in runs/scenes/parity.jsonl.
# Rows already there are kept (rerun to continue after an interruption). `part parts` runs every
# parts-th row from row part, so two processes (0 2 and 1 2) share the list on 2 cores (~30 min).
set -euo pipefail
cd "$(dirname "$0")/.."
part="${1:-0}"
parts="${2:-1}"
out=runs/scenes/parity.jsonl
mkdir -p "$(dirname "$out")"
i=0
mapfile -t rows < <(grep -v '^#' scripts/scene_rows.txt)  # the rows of the tables, in their order
for cfg in "${rows[@]}"; do
  i=$((i + 1))
  [ $(( (i - 1) % parts )) = "$part" ] || continue
  set -- $cfg
  key="$1 $2 $3"
  if [ -f "$out" ] && grep -q "\"key\": \"$key\"" "$out"; then continue; fi
  towers=""; [ "$3" = 1 ] && towers="--initial-towers"
  start=$(date +%s)
  json=$(OMP_NUM_THREADS=1 .venv/bin/dthrl parity --task "$1" --num-cubes "$2" $towers --episodes 50 --json --no-progress)
  line="{\"key\": \"$key\", \"seconds\": $(( $(date +%s) - start )), \"report\": $json}"
  (flock 9; echo "$line" >> "$out") 9>>"$out.lock"
done
