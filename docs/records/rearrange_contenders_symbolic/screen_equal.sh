#!/usr/bin/env bash
# The issue-51 contenders with the recipe that learns (--reverse-relations --action-mask --settled,
# docs/rearrange.md "A recipe that learns"), screened on tuning seeds (symbolic): one training seed,
# then evaluation at N = 4, 6, 8, 10, greedy (= masked: with --action-mask nothing is refused, so
# skip-refused decodes the same). Run from the worktree root, one contender at a time; writes the
# --json records beside this script and the checkpoints under runs/equal/.
set -euo pipefail
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
REC=docs/records/rearrange_contenders_symbolic
DATA=runs/equal/rearrange_n3-6_2000.h5
RECIPE="--reverse-relations --action-mask --settled"
dthrl() { .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" "$@"; }
[ -f $DATA ] || dthrl collect --task rearrange --backend symbolic --num-cubes 3-6 --episodes 2000 --seed 0 --out $DATA --no-progress
train() {  # NAME ARGS...
  local name=$1; shift
  uptime > $REC/${name}_s0_train_load.txt
  /usr/bin/time -f "%e s wall" -a -o $REC/${name}_s0_train_load.txt .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" train "$@" --seed 0 --dataset $DATA --out runs/equal/${name}_s0 --no-progress --json > $REC/${name}_s0_train.json
  uptime >> $REC/${name}_s0_train_load.txt
  for n in 4 6 8 10; do
    echo "eval n=$n from $(date +%T), $(uptime)" >> $REC/${name}_s0_train_load.txt
    dthrl eval --checkpoint runs/equal/${name}_s0/ckpt.pt --task rearrange --backend symbolic --num-cubes $n \
        --seed 500000 --seeds 1 --episodes 100 --no-progress --json > $REC/${name}_s0_n${n}_greedy.json
  done
  echo "evals done $(date +%T)" >> $REC/${name}_s0_train_load.txt
}
for name in "$@"; do
  case $name in
    bc_step_data_recipe) train $name --method bc --network objects --step-filter --relabel --pel-distance data --steps 1500 $RECIPE ;;
    cql_recipe_2500) train $name --method cql --network objects --steps 2500 --batch-size 128 $RECIPE ;;
    cql_recipe_2500_a4) train $name --method cql --network objects --steps 2500 --batch-size 128 --alpha 4.0 $RECIPE ;;
    cql_recipe_3500_a4) train $name --method cql --network objects --steps 3500 --batch-size 128 --alpha 4.0 $RECIPE ;;
    *) echo "unknown contender $name" >&2; exit 2 ;;
  esac
done
