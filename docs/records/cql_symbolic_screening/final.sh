#!/bin/bash
# Final: the chosen candidate of each method with training seeds 0-2, each on the same 100 fresh scenes (seeds 3000000+i).
# usage: final.sh "cql_a1 --method cql --alpha 1.0" "hac_lr1e-3 ..." "bc_3000 ..." -- [--skip-refused]
set -e
cd /work/wt-cql
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
D=runs/cql/stack300.h5
specs=(); while [ "$1" != "--" ]; do specs+=("$1"); shift; done; shift; decode="$*"
for spec in "${specs[@]}"; do
  set -- $spec; name=$1; shift
  for seed in 0 1 2; do
    run=runs/cql/${name}_s$seed
    s=$(date +%s)
    [ -f $run/ckpt.pt ] || .venv/bin/dthrl train "$@" --seed $seed --dataset $D --out $run --json --no-progress > $run.train.json
    .venv/bin/dthrl eval --checkpoint $run/ckpt.pt --backend symbolic --task stack --seed 3000000 --episodes 100 --seeds 1 $decode --json --no-progress > $run.test.json
    echo "$name seed $seed $(( $(date +%s)-s )) s: $(grep -o '"success_rate_mean": [0-9.]*' $run.test.json) $(uptime)"
  done
done
