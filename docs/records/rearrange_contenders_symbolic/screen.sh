#!/usr/bin/env bash
# The issue-51 contenders' screening on tuning seeds (symbolic): one training seed each, then
# evaluation on 100 tuning episodes per size. Two rounds (docs/baselines.md):
#  - the set encoder as is: N = 4 and 8, greedy and skip-refused, checkpoints under runs/cont/;
#  - with the recipe that learns (--reverse-relations --action-mask --settled, docs/rearrange.md "A
#    recipe that learns"): N = 4, 6, 8, 10, greedy only (= masked: with --action-mask nothing is
#    refused, so skip-refused decodes the same), checkpoints under runs/equal/.
# Run from the repository root, one contender at a time: screen.sh NAME...; writes the --json
# records beside this script.
set -euo pipefail
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
REC=docs/records/rearrange_contenders_symbolic
RECIPE="--reverse-relations --action-mask --settled"
dthrl() { .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" "$@"; }
train() {  # NAME RUNS SIZES DECODINGS ARGS...: RUNS a folder under runs/, SIZES and DECODINGS space-separated
  local name=$1 runs=runs/$2 sizes=$3 decodings=$4; shift 4
  local data=$runs/rearrange_n3-6_2000.h5 log=$REC/${name}_s0_train_load.txt
  [ $runs = runs/cont ] && data=runs/cont/rearrange_3-6_2000.h5
  [ -f $data ] || dthrl collect --task rearrange --backend symbolic --num-cubes 3-6 --episodes 2000 --seed 0 --out $data --no-progress
  uptime > $log
  /usr/bin/time -f "%e s wall" -a -o $log .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" train "$@" --seed 0 --dataset $data --out $runs/${name}_s0 --no-progress --json > $REC/${name}_s0_train.json
  uptime >> $log
  for n in $sizes; do
    echo "eval n=$n from $(date +%T), $(uptime)" >> $log
    for decoding in $decodings; do
      dthrl eval --checkpoint $runs/${name}_s0/ckpt.pt --task rearrange --backend symbolic --num-cubes $n \
          --seed 500000 --seeds 1 --episodes 100 --no-progress --json $([ $decoding = skip_refused ] && echo --skip-refused) \
          > $REC/${name}_s0_n${n}_${decoding}.json
    done
  done
  echo "evals done $(date +%T)" >> $log
}
AS_IS=(cont "4 8" "greedy skip_refused")
WITH_RECIPE=(equal "4 6 8 10" "greedy")
BC="--method bc --network objects --step-filter --relabel --pel-distance data"
CQL="--method cql --network objects --batch-size 128"
for name in "$@"; do
  case $name in
    bc_step_data) train $name "${AS_IS[@]}" $BC --steps 1500 ;;
    cql) train $name "${AS_IS[@]}" $CQL --steps 1500 ;;
    # the second candidate of each (the main comparison's budget: two per contender)
    bc_step_data_750) train $name "${AS_IS[@]}" $BC --steps 750 ;;
    cql_a4) train $name "${AS_IS[@]}" $CQL --steps 1500 --alpha 4.0 ;;
    bc_step_data_recipe) train $name "${WITH_RECIPE[@]}" $BC --steps 1500 $RECIPE ;;
    cql_recipe_2500) train $name "${WITH_RECIPE[@]}" $CQL --steps 2500 $RECIPE ;;
    cql_recipe_2500_a4) train $name "${WITH_RECIPE[@]}" $CQL --steps 2500 --alpha 4.0 $RECIPE ;;
    cql_recipe_3500_a4) train $name "${WITH_RECIPE[@]}" $CQL --steps 3500 --alpha 4.0 $RECIPE ;;
    *) echo "unknown contender $name" >&2; exit 2 ;;
  esac
done
