#!/bin/bash
# HAC online on the set encoder in ManiSkill, camera state, N = 3..6 in turn: 300 macro steps, only
# to price the study's HAC row (CPU s per macro step and per update), not to train it. HAC's
# defaults (2 updates of 256 per macro step from 200 transitions on), the recipe's three options.
# Run from the repository root; writes beside this script; the run folder goes to runs/hac_objects_probe/.
set -euo pipefail
here=docs/records/hac_objects_probe
run=runs/hac_objects_probe/maniskill_n3-6_s0
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD  # this checkout, not an installed copy
DTHRL=(python -c "import sys; from policies.cli import main; sys.exit(main(sys.argv[1:]))")  # dthrl, from here
R="--reverse-relations --action-mask --settled"
uptime > $here/maniskill_load.txt
/usr/bin/time -f "%e %U %S" -o $here/maniskill_time.txt \
  "${DTHRL[@]}" train --method hac_online --network objects --backend maniskill --scene-sizes 3-6 $R \
    --env-steps 300 --seed 0 --out $run --no-progress --json > $here/maniskill_train.json
uptime >> $here/maniskill_load.txt
python - <<'PY'
import json
from policies.methods.checkpoint import read_weights_only
here = "docs/records/hac_objects_probe"
s = json.load(open(f"{here}/maniskill_train.json"))
cfg = read_weights_only("runs/hac_objects_probe/maniskill_n3-6_s0/ckpt.pt")["config"]
price = {"cpu_s_per_macro_step": s["act_cpu_seconds"] / s["env_steps"],
         "cpu_s_per_update": s["update_cpu_seconds"] / s["updates"],
         "wall_s_per_macro_step": s["act_seconds"] / s["env_steps"], "wall_s_per_update": s["update_seconds"] / s["updates"],
         "env_steps": s["env_steps"], "updates": s["updates"], "batch_size": cfg["batch_size"], "updates_per_step": cfg["updates_per_step"],
         "scene_sizes": s["scene_sizes"], "backend": s["backend"],
         "source": "maniskill_train.json: act_cpu_seconds / env_steps, update_cpu_seconds / updates (process CPU, all threads)"}
json.dump(price, open(f"{here}/maniskill_price.json", "w"), indent=1)
print(json.dumps(price))
PY
