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


def _timed_steps(steps: int, reset, action, step) -> float:
    """Control steps/s of ``step(action())`` over ``steps`` calls after a warm-up, calling
    ``reset(k)`` every ``RESET_EVERY`` steps; only ``step`` is timed."""
    elapsed = 0.0
    for k in range(WARMUP_STEPS + steps):
        if k % RESET_EVERY == 0:
            reset(k)
        a = action()
        t = time.perf_counter()
        step(a)
        if k >= WARMUP_STEPS:
            elapsed += time.perf_counter() - t
    return steps / elapsed


def _control_steps_per_second(env_id: str, control_mode: str, steps: int, seed: int) -> float:
    import gymnasium as gym
    import torch

    import maniskill_dthrl  # noqa: F401  (registers our ids)

    env = gym.make(
        env_id, obs_mode="state", control_mode=control_mode, sim_backend="physx_cpu",
        render_backend="none", disable_env_checker=True,
    )
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    sim = env.unwrapped
    home = {}

    def reset(k):
        env.reset(seed=seed + k)
        home["p"] = sim.agent.tcp.pose.p[0].cpu().numpy() - sim.agent.robot.pose.p[0].cpu().numpy()

    def action():
        if control_mode == "pd_ee_pose":
            # Pointing down, within 5 cm of the reset pose: the kind of target a primitive sends.
            return np.r_[home["p"] + rng.uniform(-0.05, 0.05, 3), np.pi, 0.0, 0.0, rng.choice([-1.0, 1.0])]
        return env.action_space.sample()

    try:
        return _timed_steps(steps, reset, action, lambda a: env.step(torch.as_tensor(a, dtype=torch.float32)))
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
    home = {}

    def reset(k):
        env.reset()
        site = env.robots[0].eef_site_id["right"]
        home["p"] = np.array(env.sim.data.site_xpos[site])
        home["rot"] = Rotation.from_matrix(env.sim.data.site_xmat[site].reshape(3, 3)).as_rotvec()

    def action():
        if controller == "absolute":
            return np.r_[home["p"] + rng.uniform(-0.05, 0.05, 3), home["rot"], rng.choice([-1.0, 1.0])]
        return rng.uniform(low, high)

    try:
        return _timed_steps(steps, reset, action, env.step)
    finally:
        env.close()


def _interleaved_medians(measure, modes, names, steps: int, seed: int, repeats: int, desc: str, progress: bool) -> dict:
    """{mode: {name: median steps/s}} of ``measure(name, mode, steps, seed + r)`` over ``repeats``
    rounds, each round measuring every (mode, name) once, so slow phases of the machine hit all
    alike; each table also gets ``<name>/native_ratio`` against its first name (the native task)."""
    from tqdm import tqdm

    jobs = [(r, m, n) for r in range(repeats) for m in modes for n in names]
    samples: dict = {}
    for r, mode, name in tqdm(jobs, desc=desc, disable=not progress, leave=False):
        samples.setdefault((mode, name), []).append(measure(name, mode, steps, seed + r))
    tables: dict = {}
    for (mode, name), values in samples.items():
        tables.setdefault(mode, {})[name] = float(np.median(values))
    native, ours = names[0], names[1:]
    for table in tables.values():
        for name in ours:
            table[f"{name}/native_ratio"] = table[name] / table[native]
    return tables


def run_bench(steps: int = 500, expert_episodes: int = 5, seed: int = 0, repeats: int = 3, progress: bool = True) -> dict:
    """All figures of ``dthrl bench`` as one dict (see the module docstring)."""
    from policies.core.expert import run_expert
    from policies.core.tasks import TASKS

    result: dict = {"machine": _machine(), "steps_per_measure": steps, "repeats": repeats}
    result["maniskill"] = _interleaved_medians(
        _control_steps_per_second, ("pd_joint_delta_pos", "pd_ee_pose"),
        [NATIVE_MANISKILL] + [t.maniskill_id for t in TASKS.values()],
        steps, seed, repeats, "bench ManiSkill", progress,
    )
    robosuite_tables = _interleaved_medians(
        _robosuite_steps_per_second, ("delta", "absolute"),
        [NATIVE_ROBOSUITE] + [t.robosuite_name for t in TASKS.values()],
        steps, seed, repeats, "bench robosuite", progress,
    )
    result["robosuite"] = {f"osc_pose_{mode}": table for mode, table in robosuite_tables.items()}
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
