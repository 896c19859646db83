#!/usr/bin/env bash
# Issue 51's freeze of HAC online on tuning scenes (symbolic, camera state), by the rule of
# hac_online_design.json beside this script: one training seed, two candidates (1 and 2 updates per
# macro step, 20000 macro steps each), one job at a time under nice. Resumable: a run whose record
# exists is skipped, and an interrupted training continues from its snapshot (--resume).
# Run from the repository root: bash docs/records/long_horizon_freeze/hac_online_freeze.sh [ups1|ups2|all]
# Checkpoints under runs/freeze/ (not committed); the --json records and load logs in this folder.
set -euo pipefail
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
REC=docs/records/long_horizon_freeze
RUNS=runs/freeze
SIZES="4 6 8 10"
PY=.venv/bin/python
DTHRL=(-c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))")
# design.json's shared set encoder and decoding rule (the mask), then HAC online's own budget.
SHARED="--embed-dim 32 --set-layers 1 --heads 2 --reverse-relations --settled --action-mask"
HAC="--method hac_online --network objects --backend symbolic --scene-sizes 3-6 --env-steps 20000"

run() {  # UPDATES_PER_STEP
  local ups=$1 name=hac_online_mask_ups$1_s0
  local log=$REC/${name}_train_load.txt todo=no
  for n in $SIZES; do [ -s $REC/${name}_n${n}_greedy.json ] || todo=yes; done
  [ -s $REC/${name}_train.json ] && [ $todo = no ] && return  # finished: its records stay as they are
  if [ ! -s $REC/${name}_train.json ]; then
    echo "train from $(date -u +%T): $(uptime)" >> $log
    /usr/bin/time -f "%e s wall, %U s user" -a -o $log nice -n 15 $PY "${DTHRL[@]}" train $HAC $SHARED \
        --updates-per-step $ups --seed 0 --out $RUNS/$name --resume --no-progress --json > $RUNS/$name.train.json
    mv $RUNS/$name.train.json $REC/${name}_train.json  # written whole, or not at all
    echo "train done $(date -u +%T): $(uptime)" >> $log
  fi
  for n in $SIZES; do
    local record=$REC/${name}_n${n}_greedy.json
    [ -s $record ] && continue
    echo "eval n=$n greedy from $(date -u +%T): $(uptime)" >> $log
    /usr/bin/time -f "%e s wall, %U s user" -a -o $log nice -n 15 $PY "${DTHRL[@]}" eval \
        --checkpoint $RUNS/$name/ckpt.pt --task rearrange --backend symbolic --state camera --num-cubes $n \
        --seed 500000 --seeds 1 --episodes 100 --no-progress --json > $RUNS/${name}_n${n}_greedy.json
    mv $RUNS/${name}_n${n}_greedy.json $record
  done
  echo "evals done $(date -u +%T): $(uptime)" >> $log
}

mkdir -p $RUNS
phase=${1:-all}
if [ $phase = ups1 ] || [ $phase = all ]; then run 1; fi
if [ $phase = ups2 ] || [ $phase = all ]; then run 2; fi
