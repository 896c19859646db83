"""``dthrl bench``: simulator throughput of our tasks against the native ManiSkill task, and the
expert's macro-level speed, measured in one run on this machine.

Control steps/s are timed over ``steps`` calls to ``env.step`` (resets excluded, after a short
warm-up), ``repeats`` times with the environments interleaved, and the median is reported; two
control modes: ``pd_joint_delta_pos`` with uniform random actions (ManiSkill's usual benchmark), and
``pd_ee_pose`` (the mode our primitives use) with targets jittered around the current TCP pose.
"""

from __future__ import annotations

import time

import numpy as np

NATIVE_MANISKILL = "StackCube-v1"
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
    for mode in modes:
        native = result["maniskill"][mode][NATIVE_MANISKILL]
        for t in TASKS.values():
            result["maniskill"][mode][f"{t.maniskill_id}/native_ratio"] = result["maniskill"][mode][t.maniskill_id] / native
    expert = {}
    for name in TASKS:
        report, _ = run_expert(name, "maniskill", episodes=expert_episodes, seed=seed, progress=progress)
        expert[name] = {
            "episodes_per_second": report.episodes_per_second,
            "macro_steps_per_second": report.episodes_per_second * (report.mean_macro_steps or 0.0),
            "success_rate": report.success_rate,
            "episodes": report.episodes,
        }
    result["expert_maniskill"] = expert
    result["min_native_ratio"] = min(
        v for mode in modes for k, v in result["maniskill"][mode].items() if k.endswith("native_ratio")
    )
    return result


def _machine() -> str:
    import os
    import platform

    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}, CPU simulation"


def format_bench(result: dict) -> str:
    lines = [
        f"machine: {result['machine']}",
        f"control steps/s, median of {result['repeats']} x {result['steps_per_measure']} steps (physx_cpu):",
    ]
    for mode, table in result["maniskill"].items():
        lines.append(f"  {mode}:")
        for key, value in table.items():
            if key.endswith("native_ratio"):
                lines.append(f"    {key:<38} {value:6.2f}")
            else:
                lines.append(f"    {key:<38} {value:8.1f} steps/s")
    lines.append("expert (ManiSkill, macro level):")
    for name, e in result["expert_maniskill"].items():
        lines.append(
            f"  {name:<6} {e['episodes_per_second']:.2f} episodes/s, {e['macro_steps_per_second']:.2f} macro-steps/s "
            f"(success {e['success_rate']:.0%} of {e['episodes']})"
        )
    lines.append(f"lowest ratio of ours to native: {result['min_native_ratio']:.2f}")
    return "\n".join(lines)
