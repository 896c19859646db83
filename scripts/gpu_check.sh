#!/usr/bin/env bash
# The GPU check of the ManiSkill tasks, in one go (under 10 minutes on one GPU):
#   1. python -m maniskill_dthrl.gpu_check: both tasks (3 cubes and the largest scenes) with 1024
#      sub-scenes on physx_cuda: seeds -> scenes against the CPU simulation, random actions,
#      reward / evaluate shapes, a partial reset, success and fail on known scenes, one rgb camera;
#   2. ManiSkill's own benchmark (mani_skill.examples.benchmarking.gpu_sim) on our two ids and on
#      the native StackCube-v1, 1024 sub-scenes, random actions, with its own settings;
#   3. PhysX's buffer-overflow warnings looked for in everything printed (GPUMemoryConfig too small).
#
# Usage:
#   bash scripts/gpu_check.sh          on a machine with an NVIDIA GPU
#   bash scripts/gpu_check.sh --cpu    the dry run: the same steps on physx_cpu with 1 sub-scene (~1 min)
# The log and the JSON summary go to $OUT (the device machine's output folder) or runs/gpu_check.
# Exit status: 0 when every step passed.
set -uo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-.venv/bin/python}
[ -x "$PY" ] || PY=python
OUT_DIR=${OUT:-runs/gpu_check}
mkdir -p "$OUT_DIR"
LOG="$OUT_DIR/gpu_check.log"
: > "$LOG"

MODE=gpu
if [ "${1:-}" = "--cpu" ]; then MODE=cpu; fi
status=0

# run LIMIT_S CMD...: run with a time limit, everything into the log; a failure marks the run failed
run() {
    local limit=$1; shift
    echo "+ $*" | tee -a "$LOG"
    local start=$SECONDS
    timeout "$limit" "$@" 2>&1 | tee -a "$LOG"
    local rc=${PIPESTATUS[0]}
    echo "  ($((SECONDS - start)) s, exit $rc)" | tee -a "$LOG"
    if [ "$rc" -ne 0 ]; then status=1; fi
}

{
    date -u
    uname -m
    command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
    "$PY" -c "import mani_skill, sapien, torch; print('mani_skill', mani_skill.__version__, 'sapien', sapien.__version__, 'torch', torch.__version__, 'cuda', torch.cuda.is_available())"
    git rev-parse --short HEAD 2> /dev/null
} 2>&1 | tee -a "$LOG"

if [ "$MODE" = gpu ]; then
    run 300 "$PY" -m maniskill_dthrl.gpu_check --num-envs 1024 --out "$OUT_DIR/gpu_check.json"
    BENCH=(-n 1024 -o state -c pd_joint_delta_pos)
    LIMIT=90
else
    run 300 "$PY" -m maniskill_dthrl.gpu_check --cpu --out "$OUT_DIR/gpu_check.json"
    BENCH=(--cpu-sim -n 1 -o state -c pd_joint_delta_pos)
    LIMIT=120
fi
# ManiSkill's benchmark imports only its own tasks: "module:id" makes gymnasium import ours first.
for env_id in maniskill_dthrl:StackCubeSequence-v1 maniskill_dthrl:SpatialSort-v1 StackCube-v1; do
    run "$LIMIT" "$PY" -m mani_skill.examples.benchmarking.gpu_sim -e "$env_id" "${BENCH[@]}"
done

if grep -qi "overflow" "$LOG"; then
    echo "PhysX reported a buffer overflow (see above): raise GPUMemoryConfig in maniskill_dthrl/tasks/common.py" | tee -a "$LOG"
    status=1
fi
echo "gpu_check ($MODE): $([ $status -eq 0 ] && echo passed || echo FAILED); log $LOG" | tee -a "$LOG"
exit $status
