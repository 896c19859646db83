#!/usr/bin/env bash
# The issue-51 contenders' screening on tuning seeds (symbolic): one training seed each, then
# evaluation at N = 4 and 8, greedy and skip-refused. Run from the worktree root; writes the
# --json records beside this script and the checkpoints under runs/cont/.
set -euo pipefail
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
REC=docs/records/rearrange_contenders_symbolic
DATA=runs/cont/rearrange_3-6_2000.h5
dthrl() { .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" "$@"; }
[ -f $DATA ] || dthrl collect --task rearrange --backend symbolic --num-cubes 3-6 --episodes 2000 --seed 0 --out $DATA --no-progress
train() {  # NAME ARGS...
  local name=$1; shift
  uptime > $REC/${name}_s0_train_load.txt
  /usr/bin/time -f "%e s wall" -a -o $REC/${name}_s0_train_load.txt .venv/bin/python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))" train "$@" --seed 0 --dataset $DATA --out runs/cont/${name}_s0 --no-progress --json > $REC/${name}_s0_train.json
  uptime >> $REC/${name}_s0_train_load.txt
  for n in 4 8; do
    echo "eval n=$n from $(date +%T), $(uptime)" >> $REC/${name}_s0_train_load.txt
    dthrl eval --checkpoint runs/cont/${name}_s0/ckpt.pt --task rearrange --backend symbolic --num-cubes $n \
        --seed 500000 --seeds 1 --episodes 100 --no-progress --json > $REC/${name}_s0_n${n}_greedy.json
    dthrl eval --checkpoint runs/cont/${name}_s0/ckpt.pt --task rearrange --backend symbolic --num-cubes $n \
        --seed 500000 --seeds 1 --episodes 100 --no-progress --json --skip-refused > $REC/${name}_s0_n${n}_skip_refused.json
  done
  echo "evals done $(date +%T)" >> $REC/${name}_s0_train_load.txt
}
for name in "$@"; do
  case $name in
    bc_step_data) train bc_step_data --method bc --network objects --step-filter --relabel --pel-distance data --steps 1500 ;;
    cql) train cql --method cql --network objects --steps 1500 --batch-size 128 ;;
    # the second candidate of each (the main comparison's budget: two per contender)
    bc_step_data_750) train bc_step_data_750 --method bc --network objects --step-filter --relabel --pel-distance data --steps 750 ;;
    cql_a4) train cql_a4 --method cql --network objects --steps 1500 --batch-size 128 --alpha 4.0 ;;
    *) echo "unknown contender $name" >&2; exit 2 ;;
  esac
done
