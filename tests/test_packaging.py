"""The wheel carries the shipped weights as package data, and the code finds them there (not
through the source tree), so a non-editable ``pip install .`` runs ``dthrl eval`` as it is."""

import os
import shutil
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_wheel_holds_every_package_and_the_shipped_weights(tmp_path):
    # built from a copy: setuptools leaves build/ behind, which would also leak into later wheels
    source = tmp_path / "src"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", "runs", "build", "*.egg-info",
                                                                "__pycache__", ".pytest_cache"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    "--disable-pip-version-check", "-w", str(tmp_path), str(source)], check=True, capture_output=True)
    (wheel,) = tmp_path.glob("dthrl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for shipped in ("mtgc_dt_goal_pel.pt", "approach.pt", "approach_ppo.zip"):
        assert f"policies/checkpoints/{shipped}" in names
    for package in ("policies/core", "policies/primitives", "policies/data", "policies/models", "policies/methods",
                    "policies/evaluation", "policies/experiments/reproduce", "policies/cli", "maniskill_dthrl/tasks",
                    "robosuite_dthrl/tasks", "demos"):
        assert f"{package}/__init__.py" in names, package
    assert not any(n.startswith("tests/") for n in names)


def test_the_shipped_weights_are_found_as_package_resources():
    from policies.checkpoints import shipped
    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT
    from policies.primitives.approach import SHIPPED_APPROACH

    folder = os.path.join(ROOT, "policies", "checkpoints")
    assert SHIPPED_CHECKPOINT == shipped("mtgc_dt_goal_pel.pt") and os.path.dirname(SHIPPED_CHECKPOINT) == folder
    assert os.path.isfile(SHIPPED_CHECKPOINT) and os.path.isfile(SHIPPED_APPROACH)
