"""Check that native demo files reproduce their episodes with the simulators' own means.

- ManiSkill: runs the unmodified ``python -m mani_skill.trajectory.replay_trajectory`` on the file
  (by actions, or with ``--use-env-states``), saving the replay, and compares each replayed
  episode's final success flag and cube positions with the recorded ones.
- robosuite: restores ``states`` in order (``sim.set_state_from_flattened``), as robomimic's
  playback does, and compares cube positions with the recorded observations and the success flag
  of the restored final state with the recorded one.
"""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from typing import Optional

import h5py
import numpy as np

from policies import geometry as g

from .native import MANISKILL, ROBOSUITE, DemoFileError, _episode_groups, json_path_of, open_demo


@dataclass
class VerifyReport:
    """Per file: how many episodes reproduced their recorded final success flag and positions."""

    path: str
    format: str
    mode: str
    episodes: int
    success_flags_equal: float
    """Fraction of episodes whose reproduced final success equals the recorded one."""
    recorded_success_rate: float
    reproduced_success_rate: float
    max_position_error_m: float
    """Largest cube position difference over every step of every episode (m)."""
    mismatched_episodes: list[int]

    def to_dict(self) -> dict:
        return asdict(self)


def _cube_positions_from_env_states(traj: h5py.Group) -> np.ndarray:
    """(T+1, 3, 3) cube positions from a ManiSkill trajectory's env_states."""
    actors = traj["env_states/actors"]
    return np.stack([actors[f"cube_{c}"][:, :3] for c in g.CUBE_NAMES], axis=1)


def verify_maniskill(path: str, use_env_states: bool = False, count: Optional[int] = None, timeout: float = 3600) -> VerifyReport:
    """Replay ``path`` with ManiSkill's own replay tool and compare with the recording."""
    demo = open_demo(path)
    if demo.format != MANISKILL:
        raise DemoFileError(f"{path}: a {demo.format} file, not a ManiSkill trajectory")
    with tempfile.TemporaryDirectory(prefix="dthrl-replay-") as tmp:
        # The tool names its output after the input's first dotted part, next to it: link the
        # file into a scratch folder so nothing is written beside the user's data.
        src = os.path.join(tmp, "source.h5")
        os.symlink(os.path.abspath(path), src)
        os.symlink(os.path.abspath(json_path_of(path)), json_path_of(src))
        cmd = [sys.executable, "-m", "mani_skill.trajectory.replay_trajectory", "--traj-path", src,
               "-b", "physx_cpu", "--save-traj", "--allow-failure"]
        if use_env_states:
            cmd.append("--use-env-states")
        if count is not None:
            cmd += ["--count", str(count)]
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if run.returncode != 0:
            tail = (run.stderr or run.stdout).strip().splitlines()[-1:] or ["no output"]
            raise DemoFileError(f"ManiSkill's replay tool failed on {path}: {tail[0]}")
        outputs = [p for p in glob.glob(os.path.join(tmp, "*.h5")) if not os.path.samefile(p, src)]
        if len(outputs) != 1:
            raise DemoFileError(f"ManiSkill's replay tool wrote no trajectory for {path}")
        with h5py.File(path, "r") as rec, h5py.File(outputs[0], "r") as rep:
            groups = _episode_groups(rec, MANISKILL)[:count]
            equal, rec_ok, rep_ok, worst, bad = 0, 0, 0, 0.0, []
            for i, grp in enumerate(groups):
                replayed = rep[f"traj_{i}"]
                a, b = bool(grp["success"][-1]), bool(replayed["success"][-1])
                rec_ok += a
                rep_ok += b
                if a == b:
                    equal += 1
                else:
                    bad.append(i)
                pa, pb = _cube_positions_from_env_states(grp), _cube_positions_from_env_states(replayed)
                n = min(len(pa), len(pb))
                worst = max(worst, float(np.abs(pa[:n] - pb[:n]).max()))
    n = len(groups)
    return VerifyReport(path, MANISKILL, "env states" if use_env_states else "actions", n, equal / n, rec_ok / n,
                        rep_ok / n, worst, bad)


def verify_robosuite(path: str, count: Optional[int] = None) -> VerifyReport:
    """Restore the recorded ``states`` in order and compare with the recording."""
    import robosuite

    import robosuite_dthrl  # noqa: F401  (registers the task envs)

    demo = open_demo(path)
    if demo.format != ROBOSUITE:
        raise DemoFileError(f"{path}: a {demo.format} file, not a robosuite demo.hdf5")
    env_name = demo.env_info["env"]
    env_kwargs = json.loads(demo.env_info["env_info"])
    env = robosuite.make(env_name, **env_kwargs)
    equal, rec_ok, rep_ok, worst, bad = 0, 0, 0, 0.0, []
    try:
        with h5py.File(path, "r") as f:
            groups = _episode_groups(f, ROBOSUITE)[:count]
            for i, grp in enumerate(groups):
                env.set_episode_config(json.loads(grp.attrs["ep_meta"])["episode_config"])
                env.reset()
                recorded = np.stack([grp[f"obs/cube_{c}_pos"][:] for c in g.CUBE_NAMES], axis=1)
                for t, state in enumerate(grp["states"][:]):
                    env.sim.set_state_from_flattened(state)
                    env.sim.forward()
                    worst = max(worst, float(np.abs(env.cube_positions() - recorded[t]).max()))
                env.sim.set_state_from_flattened(grp["final_state"][:])
                env.sim.forward()
                final = np.stack([grp[f"next_obs/cube_{c}_pos"][-1] for c in g.CUBE_NAMES])
                worst = max(worst, float(np.abs(env.cube_positions() - final).max()))
                a, b = bool(grp["macro"].attrs["success"]), bool(env.evaluate()["success"])
                rec_ok += a
                rep_ok += b
                if a == b:
                    equal += 1
                else:
                    bad.append(i)
    finally:
        env.close()
    n = len(groups)
    return VerifyReport(path, ROBOSUITE, "states", n, equal / n, rec_ok / n, rep_ok / n, worst, bad)


def format_verify(r: VerifyReport) -> str:
    lines = [
        f"{r.path} ({r.format}, replayed by {r.mode}), {r.episodes} episodes:",
        f"  final success flag equal   {r.success_flags_equal:.1%}",
        f"  success recorded/replayed  {r.recorded_success_rate:.1%} / {r.reproduced_success_rate:.1%}",
        f"  max cube position error    {r.max_position_error_m * 1000:.3f} mm",
    ]
    if r.mismatched_episodes:
        lines.append(f"  mismatched episodes        {r.mismatched_episodes[:20]}")
    return "\n".join(lines)
