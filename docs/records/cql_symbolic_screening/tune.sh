#!/bin/bash
# Tuning: two candidates per method, training seed 0, 50 tuning episodes (seeds 900000+i), greedy with and without --skip-refused.
set -e
cd /work/wt-cql
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
D=runs/cql/stack300.h5
train() { local name=$1; shift; [ -f runs/cql/$name/ckpt.pt ] || .venv/bin/dthrl train "$@" --dataset $D --out runs/cql/$name --json --no-progress > runs/cql/$name.train.json; }
ev() { local name=$1 tag=$2; shift 2; .venv/bin/dthrl eval --checkpoint runs/cql/$name/ckpt.pt --backend symbolic --task stack "$@" --json --no-progress > runs/cql/$name.$tag.json; }
for spec in "cql_a1 --method cql --alpha 1.0" "cql_a4 --method cql --alpha 4.0" \
            "hac_lr1e-3 --method hac_offline --lr 1e-3" "hac_lr3e-4 --method hac_offline --lr 3e-4" \
            "bc_3000 --method bc --steps 3000" "bc_1000 --method bc --steps 1000"; do
  set -- $spec; name=$1; shift
  s=$(date +%s); train ${name}_s0 "$@" --seed 0; echo "$name trained $(( $(date +%s)-s )) s $(uptime)"
  s=$(date +%s); ev ${name}_s0 tune --seed 900000 --episodes 50 --seeds 1; ev ${name}_s0 tune_skip --seed 900000 --episodes 50 --seeds 1 --skip-refused
  echo "$name evaluated $(( $(date +%s)-s )) s: $(grep -o '"success_rate_mean": [0-9.]*' runs/cql/${name}_s0.tune.json) skip $(grep -o '"success_rate_mean": [0-9.]*' runs/cql/${name}_s0.tune_skip.json)"
done
