"""``dthrl bench``: simulator throughput of our tasks against the native ManiSkill (``StackCube-v1``)
and robosuite (``Stack``) tasks, and the expert's macro-level speed, measured in one run.

Control steps/s are timed over ``steps`` calls to ``env.step`` (resets excluded, after a short
warm-up), ``repeats`` times with the environments interleaved, and the median is reported; two
control modes: ``pd_joint_delta_pos`` with uniform random actions (ManiSkill's usual benchmark), and
``pd_ee_pose`` (the mode our primitives use) with targets jittered around the current TCP pose;
robosuite likewise with its default delta OSC_POSE (random actions) and the absolute OSC_POSE of
our primitives (targets jittered around the reset pose), Panda, 20 Hz, ``hard_reset=False``.
"""

from __future__ import annotations

import time

import numpy as np

NATIVE_MANISKILL = "StackCube-v1"
NATIVE_ROBOSUITE = "Stack"
RESET_EVERY = 100
WARMUP_STEPS = 20


def _control_steps_per_second(env_id: str, control_mode: str, steps: int, seed: int) -> float:
    import gymnasium as gym
    import torch

    import maniskill_dthrl  # noqa: F401  (registers our ids)

    env = gym.make(
        env_id, obs_mode="state", control_mode=control_mode, sim_backend="physx_cpu",
        render_backend="none", disable_env_checker=True,
    )
    rng = np.random.default_rng(seed)
    try:
        env.action_space.seed(seed)
        sim = env.unwrapped
        elapsed = 0.0
        for k in range(WARMUP_STEPS + steps):
            if k % RESET_EVERY == 0:
                env.reset(seed=seed + k)
                home = sim.agent.tcp.pose.p[0].cpu().numpy() - sim.agent.robot.pose.p[0].cpu().numpy()
            if control_mode == "pd_ee_pose":
                # Pointing down, within 5 cm of the reset pose: the kind of target a primitive sends.
                action = np.r_[home + rng.uniform(-0.05, 0.05, 3), np.pi, 0.0, 0.0, rng.choice([-1.0, 1.0])]
            else:
                action = env.action_space.sample()
            t = time.perf_counter()
            env.step(torch.as_tensor(action, dtype=torch.float32))
            if k >= WARMUP_STEPS:
                elapsed += time.perf_counter() - t
        return steps / elapsed
    finally:
        env.close()


def _robosuite_steps_per_second(env_name: str, controller: str, steps: int, seed: int) -> float:
    """robosuite control steps/s, Panda, 20 Hz, no cameras, ``hard_reset=False``; ``controller``:
    "delta" (robosuite's default OSC_POSE, random actions) or "absolute" (our primitives' absolute
    OSC_POSE, targets within 5 cm of the reset pose)."""
    import robosuite
    from scipy.spatial.transform import Rotation

    import robosuite_dthrl  # noqa: F401  (registers our envs)
    from robosuite_dthrl.controller import absolute_osc_config

    kwargs = dict(
        robots="Panda", has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
        hard_reset=False, control_freq=20, horizon=10**6, ignore_done=True, seed=seed,
    )
    if controller == "absolute":
        kwargs["controller_configs"] = absolute_osc_config("Panda")
    env = robosuite.make(env_name, **kwargs)
    rng = np.random.default_rng(seed)
    low, high = env.action_spec
    try:
        elapsed = 0.0
        for k in range(WARMUP_STEPS + steps):
            if k % RESET_EVERY == 0:
                env.reset()
                site = env.robots[0].eef_site_id["right"]
                home = np.array(env.sim.data.site_xpos[site])
                home_rot = Rotation.from_matrix(env.sim.data.site_xmat[site].reshape(3, 3)).as_rotvec()
            if controller == "absolute":
                action = np.r_[home + rng.uniform(-0.05, 0.05, 3), home_rot, rng.choice([-1.0, 1.0])]
            else:
                action = rng.uniform(low, high)
            t = time.perf_counter()
            env.step(action)
            if k >= WARMUP_STEPS:
                elapsed += time.perf_counter() - t
        return steps / elapsed
    finally:
        env.close()


def run_bench(steps: int = 500, expert_episodes: int = 5, seed: int = 0, repeats: int = 3, progress: bool = True) -> dict:
    """All figures of ``dthrl bench`` as one dict (see the module docstring)."""
    from tqdm import tqdm

    from .expert import run_expert
    from .tasks import TASKS

    modes = ("pd_joint_delta_pos", "pd_ee_pose")
    envs = [NATIVE_MANISKILL] + [t.maniskill_id for t in TASKS.values()]
    jobs = [(r, m, e) for r in range(repeats) for m in modes for e in envs]
    result: dict = {"machine": _machine(), "steps_per_measure": steps, "repeats": repeats, "maniskill": {}}
    samples: dict = {}
    for r, mode, env_id in tqdm(jobs, desc="bench control steps", disable=not progress, leave=False):
        samples.setdefault((mode, env_id), []).append(_control_steps_per_second(env_id, mode, steps, seed + r))
    for (mode, env_id), values in samples.items():
        result["maniskill"].setdefault(mode, {})[env_id] = float(np.median(values))
    rs_modes = ("delta", "absolute")
    rs_envs = [NATIVE_ROBOSUITE] + [t.robosuite_name for t in TASKS.values()]
    rs_jobs = [(r, m, e) for r in range(repeats) for m in rs_modes for e in rs_envs]
    rs_samples: dict = {}
    for r, mode, name in tqdm(rs_jobs, desc="bench robosuite", disable=not progress, leave=False):
        rs_samples.setdefault((mode, name), []).append(_robosuite_steps_per_second(name, mode, steps, seed + r))
    result["robosuite"] = {}
    for (mode, name), values in rs_samples.items():
        result["robosuite"].setdefault(f"osc_pose_{mode}", {})[name] = float(np.median(values))
    for table in result["robosuite"].values():
        for t in TASKS.values():
            table[f"{t.robosuite_name}/native_ratio"] = table[t.robosuite_name] / table[NATIVE_ROBOSUITE]
    for mode in modes:
        native = result["maniskill"][mode][NATIVE_MANISKILL]
        for t in TASKS.values():
            result["maniskill"][mode][f"{t.maniskill_id}/native_ratio"] = result["maniskill"][mode][t.maniskill_id] / native
    for backend in ("maniskill", "robosuite"):
        expert = {}
        for name in TASKS:
            report, _ = run_expert(name, backend, episodes=expert_episodes, seed=seed, progress=progress)
            expert[name] = {
                "episodes_per_second": report.episodes_per_second,
                "macro_steps_per_second": report.episodes_per_second * (report.mean_macro_steps or 0.0),
                "success_rate": report.success_rate,
                "episodes": report.episodes,
            }
        result[f"expert_{backend}"] = expert
    for backend in ("maniskill", "robosuite"):
        result[f"min_native_ratio_{backend}"] = min(
            v for table in result[backend].values() for k, v in table.items() if k.endswith("native_ratio")
        )
    result["min_native_ratio"] = min(result["min_native_ratio_maniskill"], result["min_native_ratio_robosuite"])
    return result


def _machine() -> str:
    import os
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}, CPU simulation"


def format_bench(result: dict) -> str:
    lines = [
        f"machine: {result['machine']}",
        f"control steps/s, median of {result['repeats']} x {result['steps_per_measure']} steps (ManiSkill physx_cpu; robosuite MuJoCo):",
    ]
    for backend in ("maniskill", "robosuite"):
        lines.append(f" {backend}:")
        for mode, table in result[backend].items():
            lines.append(f"  {mode}:")
            for key, value in table.items():
                if key.endswith("native_ratio"):
                    lines.append(f"    {key:<38} {value:6.2f}")
                else:
                    lines.append(f"    {key:<38} {value:8.1f} steps/s")
    for backend in ("maniskill", "robosuite"):
        lines.append(f"expert ({backend}, macro level):")
        for name, e in result[f"expert_{backend}"].items():
            lines.append(
                f"  {name:<6} {e['episodes_per_second']:.2f} episodes/s, {e['macro_steps_per_second']:.2f} macro-steps/s "
                f"(success {e['success_rate']:.0%} of {e['episodes']})"
            )
    for backend in ("maniskill", "robosuite"):
        lines.append(f"lowest ratio of ours to native ({backend}): {result[f'min_native_ratio_{backend}']:.2f}")
    return "\n".join(lines)
