#!/usr/bin/env bash
# Issue 51's freeze on tuning scenes (symbolic, camera state), by the rule of design.json beside this
# script: one training seed, one job at a time. Resumable: a run whose record exists is skipped.
#  1. the decoding rule: every contender at 600 updates, trained with and without --action-mask; the
#     unmasked ones evaluated greedy (none) and --skip-refused;
#  2. the second candidate (1800 updates), trained and decoded with the rule step 1 chose
#     (scripts/long_horizon_freeze_table.py --chosen-decoding).
# Run from the repository root: bash docs/records/long_horizon_freeze/freeze.sh [decoding|grid|all]
# Checkpoints under runs/freeze/ (not committed); the --json records in this folder.
set -euo pipefail
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
REC=docs/records/long_horizon_freeze
RUNS=runs/freeze
DATA=$RUNS/rearrange_n3-6_2000.h5
SIZES="4 6 8 10"
dthrl() { .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" "$@"; }
# The shared set encoder and options (design.json "shared_architecture"); 335 macro steps per update.
SHARED="--embed-dim 32 --set-layers 1 --heads 2 --reverse-relations --settled"
declare -A CONTENDER=(
  [mtgc_dt]="--method mtgc_dt --architecture objects --pel-distance data --layers 2 --batch-size 16 --lr 2e-3 --warmup-steps 20"
  [mtgc_dt_memoryless]="--method mtgc_dt --architecture objects --pel-distance data --layers 2 --batch-size 16 --lr 2e-3 --warmup-steps 20 --no-history"
  [bc_step_data]="--method bc --network objects --step-filter --relabel --pel-distance data --batch-size 335"
  [cql]="--method cql --network objects --batch-size 335"
)
ORDER="mtgc_dt mtgc_dt_memoryless bc_step_data cql"

run() {  # CONTENDER TRAINING(mask|nomask) UPDATES DECODINGS(greedy and/or skip_refused)
  local contender=$1 training=$2 updates=$3 decodings=$4
  local name=${contender}_${training}_u${updates}_s0 mask=--no-action-mask
  [ $training = mask ] && mask=--action-mask
  local log=$REC/${name}_train_load.txt todo=no
  for n in $SIZES; do for decoding in $decodings; do [ -s $REC/${name}_n${n}_${decoding}.json ] || todo=yes; done; done
  [ -s $REC/${name}_train.json ] && [ $todo = no ] && return  # finished: its records (and load log) stay as they are
  if [ ! -s $REC/${name}_train.json ]; then
    rm -rf $RUNS/$name
    echo "train from $(date -u +%T): $(uptime)" > $log
    /usr/bin/time -f "%e s wall, %U s user" -a -o $log .venv/bin/python -c \
        "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" train ${CONTENDER[$contender]} \
        $SHARED $mask --steps $updates --seed 0 --dataset $DATA --out $RUNS/$name --no-progress --json > $RUNS/$name.train.json
    mv $RUNS/$name.train.json $REC/${name}_train.json  # written whole, or not at all
    echo "train done $(date -u +%T): $(uptime)" >> $log
  fi
  for n in $SIZES; do
    for decoding in $decodings; do
      local record=$REC/${name}_n${n}_${decoding}.json
      [ -s $record ] && continue
      echo "eval n=$n $decoding from $(date -u +%T): $(uptime)" >> $log
      dthrl eval --checkpoint $RUNS/$name/ckpt.pt --task rearrange --backend symbolic --state camera --num-cubes $n \
          --seed 500000 --seeds 1 --episodes 100 --no-progress --json $([ $decoding = skip_refused ] && echo --skip-refused) \
          > $RUNS/${name}_n${n}_${decoding}.json
      mv $RUNS/${name}_n${n}_${decoding}.json $record
    done
  done
  echo "evals done $(date -u +%T): $(uptime)" >> $log
}

[ -f $DATA ] || dthrl collect --task rearrange --backend symbolic --num-cubes 3-6 --episodes 2000 --seed 0 --out $DATA --no-progress
phase=${1:-all}
if [ $phase = decoding ] || [ $phase = all ]; then
  for contender in $ORDER; do
    run $contender mask 600 greedy
    run $contender nomask 600 "greedy skip_refused"
  done
fi
if [ $phase = grid ] || [ $phase = all ]; then
  rule=$(.venv/bin/python scripts/long_horizon_freeze_table.py --chosen-decoding)
  echo "decoding rule for all: $rule"
  case $rule in
    mask) training=mask decoding=greedy ;;
    skip_refused) training=nomask decoding=skip_refused ;;
    none) training=nomask decoding=greedy ;;
  esac
  for contender in $ORDER; do run $contender $training 1800 $decoding; done
fi
