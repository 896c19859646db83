"""Check that native demo files reproduce their episodes with the simulators' own means.

- ManiSkill: runs the unmodified ``python -m mani_skill.trajectory.replay_trajectory`` on the file
  (by actions, or with ``--use-env-states``), saving the replay, and compares each replayed
  episode's final success flag and cube positions with the recorded ones.
- robosuite: plays the file back as robosuite's ``playback_demonstrations_from_hdf5.py`` does,
  with public conventions only: the env from ``env_args`` (``robosuite.make(env_name,
  **env_kwargs)``), then per demo ``reset()``, ``reset_from_xml_string(edit_model_xml(model_file))``,
  ``sim.reset()`` and ``sim.set_state_from_flattened`` for each of ``states`` (no ``ep_meta``: the
  model file alone must restore the episode); compares cube positions with the recorded
  observations, the restored ``goal`` and ``slot_containers`` observations with the recorded ones,
  and the success flag of the restored final state with the recorded one. With ``use_actions``
  (the script's ``--use-actions``): from the first recorded state, the recorded actions through
  ``env.step``, each step's cube positions against the recorded ``next_obs``.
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

from demos.native import MANISKILL, ROBOSUITE, DemoFileError, episode_groups, json_path_of, open_demo
from policies.core.scene import ALL_CUBE_COLOURS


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
    """Episodes whose success flag (or, where checked, goal) was not reproduced."""
    goals_equal: Optional[float] = None
    """Fraction of episodes whose restored goal (``goal`` and ``slot_containers`` observations;
    rearrangement: ``goal`` and the final supports against ``rearrange/true_supports``) equals the
    recorded one (robosuite; None where not checked)."""

    def to_dict(self) -> dict:
        return asdict(self)


class _Tally:
    """Accumulates per-episode comparisons into a :class:`VerifyReport`."""

    def __init__(self):
        self.recorded, self.reproduced, self.worst, self.mismatched = [], [], 0.0, []
        self.goals: list[bool] = []

    def position_error(self, a: np.ndarray, b: np.ndarray) -> None:
        self.worst = max(self.worst, float(np.abs(a - b).max()))

    def success(self, episode: int, recorded: bool, reproduced: bool, goal_equal: Optional[bool] = None) -> None:
        self.recorded.append(recorded)
        self.reproduced.append(reproduced)
        if goal_equal is not None:
            self.goals.append(goal_equal)
        if recorded != reproduced or goal_equal is False:
            self.mismatched.append(episode)

    def report(self, path: str, fmt: str, mode: str) -> VerifyReport:
        n = max(1, len(self.recorded))
        flags_equal = sum(a == b for a, b in zip(self.recorded, self.reproduced)) / n
        return VerifyReport(path, fmt, mode, len(self.recorded), flags_equal,
                            sum(self.recorded) / n, sum(self.reproduced) / n, self.worst, self.mismatched,
                            sum(self.goals) / n if self.goals else None)


def _cube_positions_from_env_states(traj: h5py.Group) -> np.ndarray:
    """(T+1, N, 3) cube positions from a ManiSkill trajectory's env_states (the N cubes it holds)."""
    actors = traj["env_states/actors"]
    return np.stack([actors[f"cube_{c}"][:, :3] for c in ALL_CUBE_COLOURS if f"cube_{c}" in actors], axis=1)


def verify_maniskill(path: str, use_env_states: bool = False, count: Optional[int] = None, workers: int = 1,
                     timeout: float = 6 * 3600) -> VerifyReport:
    """Replay ``path`` with ManiSkill's own replay tool (``-n workers`` processes) and compare
    with the recording."""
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
        if workers > 1:
            cmd += ["-n", str(workers)]
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if run.returncode != 0:
            tail = (run.stderr or run.stdout).strip().splitlines()[-1:] or ["no output"]
            raise DemoFileError(f"ManiSkill's replay tool failed on {path}: {tail[0]}")
        outputs = [p for p in glob.glob(os.path.join(tmp, "*.h5")) if not os.path.samefile(p, src)]
        # (with -n the tool merges its per-process files, which keep the episode order)
        if len(outputs) != 1:
            raise DemoFileError(f"ManiSkill's replay tool wrote no trajectory for {path}")
        with h5py.File(path, "r") as rec, h5py.File(outputs[0], "r") as rep:
            tally = _Tally()
            groups = episode_groups(rec, MANISKILL)[:count]
            if len(rep.keys()) != len(groups):
                raise DemoFileError(f"the replay of {path} holds {len(rep.keys())} of its {len(groups)} episodes")
            for i, grp in enumerate(groups):
                replayed = rep[f"traj_{i}"]
                tally.success(i, bool(grp["success"][-1]), bool(replayed["success"][-1]))
                pa, pb = _cube_positions_from_env_states(grp), _cube_positions_from_env_states(replayed)
                n = min(len(pa), len(pb))
                tally.position_error(pa[:n], pb[:n])
    return tally.report(path, MANISKILL, "env states" if use_env_states else "actions")


def verify_robosuite(path: str, count: Optional[int] = None, use_actions: bool = False) -> VerifyReport:
    """Play ``path`` back robosuite's way (see the module docstring), by states or with
    ``use_actions`` by actions, and compare with the recording."""
    import robosuite

    import robosuite_dthrl  # noqa: F401  (registers the task envs, as any user's script must)

    demo = open_demo(path)
    if demo.format != ROBOSUITE:
        raise DemoFileError(f"{path}: a {demo.format} file, not a robosuite demo.hdf5")
    env_args = json.loads(demo.env_info["env_args"])
    env = robosuite.make(env_args["env_name"], **env_args["env_kwargs"])
    spec = env.task_spec
    rearrange = not hasattr(spec, "scene")  # the rearrangement family (RearrangeCubes): cubes by index, no slots
    if rearrange:
        from policies.core.rearrange import cube_name

        names = [cube_name(i) for i in range(spec.num_cubes)]
    else:
        names = spec.scene.cube_names  # the file's scene size, from its env kwargs
    goal_keys = ("goal",) if rearrange else ("goal", "slot_containers")
    tally = _Tally()
    try:
        with h5py.File(path, "r") as f:
            for i, grp in enumerate(episode_groups(f, ROBOSUITE)[:count]):
                env.reset()
                env.reset_from_xml_string(env.edit_model_xml(grp.attrs["model_file"]))
                env.sim.reset()
                recorded = np.stack([grp[f"obs/cube_{c}_pos"][:] for c in names], axis=1)
                if use_actions:
                    after = np.stack([grp[f"next_obs/cube_{c}_pos"][:] for c in names], axis=1)
                    env.sim.set_state_from_flattened(grp["states"][0])
                    env.sim.forward()
                    for t, action in enumerate(grp["actions"][:]):
                        env.step(action)
                        tally.position_error(env.cube_positions(), after[t])
                else:
                    for t, state in enumerate(grp["states"][:]):
                        env.sim.set_state_from_flattened(state)
                        env.sim.forward()
                        tally.position_error(env.cube_positions(), recorded[t])
                    env.sim.set_state_from_flattened(grp["final_state"][:])
                    env.sim.forward()
                obs = env._get_observations(force_update=True)  # as robomimic's EnvRobosuite.get_observation
                tally.position_error(np.stack([obs[f"cube_{c}_pos"] for c in names]),
                                     np.stack([grp[f"next_obs/cube_{c}_pos"][-1] for c in names]))
                goal_equal = all(np.array_equal(obs[k], grp[f"obs/{k}"][0]) for k in goal_keys)
                if rearrange:  # and the final structure: the supports read from the restored poses
                    goal_equal = goal_equal and list(env.supports()) == grp["rearrange/true_supports"][-1].tolist()
                tally.success(i, bool(grp["macro"].attrs["success"]), bool(env._check_success()), goal_equal)
    finally:
        env.close()
    return tally.report(path, ROBOSUITE, "actions" if use_actions else "states")


def format_verify(r: VerifyReport) -> str:
    lines = [
        f"{r.path} ({r.format}, replayed by {r.mode}), {r.episodes} episodes:",
        f"  final success flag equal   {r.success_flags_equal:.1%}",
        f"  success recorded/replayed  {r.recorded_success_rate:.1%} / {r.reproduced_success_rate:.1%}",
        f"  max cube position error    {r.max_position_error_m * 1000:.3f} mm",
    ]
    if r.goals_equal is not None:
        lines.append(f"  goal equal                 {r.goals_equal:.1%}")
    if r.mismatched_episodes:
        lines.append(f"  mismatched episodes        {r.mismatched_episodes[:20]}")
    return "\n".join(lines)
