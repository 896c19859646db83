#!/usr/bin/env bash
# Issue 51's ManiSkill probe of the recipe (tuning seeds 500000+): the recipe trained on the symbolic
# dataset, evaluated in ManiSkill on the camera state at each N given (4 8 10), 10 episodes each, one after the
# other. Run from the worktree root after training runs/learn/recipe600 (the commands in
# docs/rearrange.md, "A recipe that learns", with --reverse-relations --action-mask --settled, seed 0).
# Writes beside this script: nN.json (the `dthrl eval --json` line), nN_steps.jsonl (every macro
# step's outcome), nN_time.txt (uptime before and after; /usr/bin/time's "wall user sys" seconds).
# EPISODES=1 probe.sh 4 writes n4_1ep*: the same command for one episode, to tell start-up from episodes.
set -euo pipefail
export OMP_NUM_THREADS=1 PYTHONPATH=$PWD
REC=docs/records/rearrange_maniskill_probe
EPISODES=${EPISODES:-10}
TAG=$([ "$EPISODES" = 10 ] || echo "_${EPISODES}ep")
for n in "$@"; do
  uptime > $REC/n${n}${TAG}_time.txt
  /usr/bin/time -f "%e %U %S" -a -o $REC/n${n}${TAG}_time.txt .venv/bin/python $REC/probe.py $REC/n${n}${TAG}_steps.jsonl -- \
      eval --checkpoint runs/learn/recipe600/ckpt.pt --task rearrange --backend maniskill --num-cubes $n \
      --seeds 1 --episodes $EPISODES --seed 500000 --json --no-progress > $REC/n${n}${TAG}.json
  uptime >> $REC/n${n}${TAG}_time.txt
done
