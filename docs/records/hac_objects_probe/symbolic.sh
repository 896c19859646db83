#!/bin/bash
# HAC online on the set encoder, symbolic backend, N = 3..6 in turn: a probe on tuning seeds, not a
# result (docs/baselines.md, "HAC online on the set encoder"). One training seed; greedy evaluation
# on the screenings' tuning seeds 500000-500099. Run from the repository root; writes the --json
# outputs and load/time lines beside this script; the run folder goes to runs/hac_objects_probe/.
# SEED=k: training seed k (default 0), its files named symbolic_s<k>_* (seed 0's: symbolic_*).
set -euo pipefail
seed=${SEED:-0}
tag=$([ "$seed" = 0 ] && echo symbolic || echo "symbolic_s$seed")
here=docs/records/hac_objects_probe
run=runs/hac_objects_probe/symbolic_n3-6_s$seed
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD  # this checkout, not an installed copy
DTHRL=(python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))")  # dthrl, from here
R="--reverse-relations --action-mask --settled"
uptime > $here/${tag}_train_load.txt
/usr/bin/time -f "%e %U %S" -o $here/${tag}_train_time.txt \
  "${DTHRL[@]}" train --method hac_online --network objects --backend symbolic --scene-sizes 3-6 $R \
    --env-steps 6000 --updates-per-step 1 --batch-size 128 --seed $seed --out $run --no-progress --json \
    > $here/${tag}_train.json
uptime >> $here/${tag}_train_load.txt
for n in 3 4 5 6 8; do
  "${DTHRL[@]}" eval --checkpoint $run/ckpt.pt --task rearrange --backend symbolic --num-cubes $n \
    --seed 500000 --seeds 1 --episodes 100 --json --no-progress > $here/${tag}_eval_n$n.json
done
uptime >> $here/${tag}_train_load.txt
