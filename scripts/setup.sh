#!/usr/bin/env bash
# Sets up everything DT-HRL needs on a fresh Debian 12 machine, and nothing on a second run:
#   1. a virtual environment in .venv with the tested set of packages: pyproject.toml's ranges, each
#      pinned by constraints.txt (torch 2.13.0 CPU, numpy 1.26.4, ManiSkill 3.0.1, robosuite 1.5.2
#      with mujoco 3.8.0, ...), reinstalled only when pyproject.toml or constraints.txt changes;
#   2. Mesa's software Vulkan driver from bookworm-backports, only if SAPIEN finds no render device.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
VENV=.venv
STAMP="$VENV/.dthrl-installed"
CONSTRAINTS=constraints.txt
[ -f "$CONSTRAINTS" ] || { echo "[setup] $CONSTRAINTS is missing" >&2; exit 1; }
# the stamp holds the hash of both files: a change to either reinstalls
want="$(cat pyproject.toml "$CONSTRAINTS" | sha256sum | cut -d' ' -f1)"
PIP=("$VENV/bin/pip" install --quiet --disable-pip-version-check -c "$CONSTRAINTS")

if [ ! -x "$VENV/bin/python" ]; then
    echo "[setup] creating the virtual environment in $VENV"
    "$PYTHON" -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
    echo "[setup] installing the Python packages (first run: a few minutes)"
    # torch first, pinned by the constraints (2.13.0+cpu): an unpinned resolution would fetch a multi-GB CUDA build.
    "${PIP[@]}" torch
    # the test extra, the results' statistics (rliable), and the ecosystem extras whose tests run in CI
    # (Minari, ManiSkill -> LeRobot, Ray)
    "${PIP[@]}" -e '.[test,results,minari,lerobot,ray]'
    echo "$want" > "$STAMP"
else
    echo "[setup] Python packages are up to date"
fi
bash scripts/install_vulkan.sh "$VENV/bin/python"
