"""``dthrl bench``: simulator throughput of our tasks (at 3 cubes, and at their largest scenes too:
``LARGEST_SCENES``, ``LARGEST_ROBOSUITE_SCENES``) against the native ManiSkill (``StackCube-v1``)
and robosuite (``Stack``) tasks, the raw physics rate of our scenes, and the expert's macro-level
speed on the old and the new control path side by side, measured in one run; and the
rearrangement family's expert in ManiSkill at its smallest and largest scene (``REARRANGE_SIZES``).

Control steps/s are timed over ``steps`` calls to ``env.step`` (resets excluded, after a short
warm-up), ``repeats`` times with the environments interleaved, and the median is reported; three
ManiSkill control modes: ``pd_joint_delta_pos`` with uniform random actions (ManiSkill's usual
benchmark), ``pd_ee_pose`` (the primitives' old path) with targets jittered around the reset TCP
pose and ``pd_joint_pos`` (their joint path) with targets jittered around the reset joints;
robosuite likewise with its default delta OSC_POSE (random actions), the absolute OSC_POSE of the
old path (targets jittered around the reset pose) and the absolute JOINT_POSITION of the joint
path, Panda, 20 Hz, ``hard_reset=False``.

Raw physics: the scene's physics steps alone (``scene.step()`` / ``mj_step``, as many per control
step as the env takes: 5 in ManiSkill, 25 in robosuite), in control-step equivalents per second.

Expert: ``expert_episodes`` episodes per task, backend and control path in one warm env each (made
and warmed up with one episode before timing), the two paths interleaved ``repeats`` times on the
same seeds; episodes/s and control steps/s over all of them, and the share of the raw physics rate
those control steps reach.
"""

from __future__ import annotations

import time

import numpy as np

from policies.core.controller import CONTROL_PATHS
from policies.core.scene import SCENE_SIZES
from policies.core.tasks import TASKS

NATIVE_MANISKILL = "StackCube-v1"
NATIVE_ROBOSUITE = "Stack"
RESET_EVERY = 100
WARMUP_STEPS = 20


LARGEST_SCENES = tuple(f"{TASKS[name].maniskill_id}@{max(SCENE_SIZES[name])}" for name in ("stack", "sort"))
"""Our ManiSkill tasks at their largest scenes (6 cubes stacking, 5 sorting), timed beside the rest."""
LARGEST_ROBOSUITE_SCENES = tuple(f"{TASKS[name].robosuite_name}@{max(SCENE_SIZES[name])}" for name in ("stack", "sort"))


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
    """``env_id`` may name a scene size: ``StackCubeSequence-v1@6`` is that task with 6 cubes."""
    import gymnasium as gym
    import torch

    import maniskill_dthrl  # noqa: F401  (registers our ids)

    env_id, _, size = env_id.partition("@")
    env = gym.make(
        env_id, obs_mode="state", control_mode=control_mode, sim_backend="physx_cpu",
        render_backend="none", disable_env_checker=True, **({"num_cubes": int(size)} if size else {}),
    )
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    sim = env.unwrapped
    home = {}

    def reset(k):
        env.reset(seed=seed + k)
        home["p"] = sim.agent.tcp.pose.p[0].cpu().numpy() - sim.agent.robot.pose.p[0].cpu().numpy()
        home["q"] = sim.agent.robot.get_qpos()[0, :7].cpu().numpy()

    def action():
        if control_mode == "pd_ee_pose":
            # Pointing down, within 5 cm of the reset pose: the kind of target a primitive sends.
            return np.r_[home["p"] + rng.uniform(-0.05, 0.05, 3), np.pi, 0.0, 0.0, rng.choice([-1.0, 1.0])]
        if control_mode == "pd_joint_pos":
            return np.r_[home["q"] + rng.uniform(-0.05, 0.05, 7), rng.choice([-1.0, 1.0])]
        return env.action_space.sample()

    try:
        return _timed_steps(steps, reset, action, lambda a: env.step(torch.as_tensor(a, dtype=torch.float32)))
    finally:
        env.close()


def _robosuite_steps_per_second(env_name: str, controller: str, steps: int, seed: int) -> float:
    """robosuite control steps/s, Panda, 20 Hz, no cameras, ``hard_reset=False``; ``controller``:
    "delta" (robosuite's default OSC_POSE, random actions), "absolute" (the old path's absolute
    OSC_POSE, targets within 5 cm of the reset pose) or "joint" (the joint path's absolute
    JOINT_POSITION, targets within 0.05 rad of the reset joints). ``env_name`` may name a scene
    size: ``StackCubeSequence@6``."""
    import robosuite
    from scipy.spatial.transform import Rotation

    import robosuite_dthrl  # noqa: F401  (registers our envs)
    from robosuite_dthrl.controller import absolute_osc_config, joint_position_config

    kwargs = dict(
        robots="Panda", has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
        hard_reset=False, control_freq=20, horizon=10**6, ignore_done=True, seed=seed,
    )
    env_name, _, size = env_name.partition("@")
    if size:
        kwargs["num_cubes"] = int(size)
    if controller == "absolute":
        kwargs["controller_configs"] = absolute_osc_config("Panda")
    elif controller == "joint":
        kwargs["controller_configs"] = joint_position_config("Panda")
    env = robosuite.make(env_name, **kwargs)
    rng = np.random.default_rng(seed)
    low, high = env.action_spec
    home = {}

    def reset(k):
        env.reset()
        site = env.robots[0].eef_site_id["right"]
        home["p"] = np.array(env.sim.data.site_xpos[site])
        home["rot"] = Rotation.from_matrix(env.sim.data.site_xmat[site].reshape(3, 3)).as_rotvec()
        home["q"] = np.array(env.sim.data.qpos[env.robots[0]._ref_joint_pos_indexes])

    def action():
        if controller == "absolute":
            return np.r_[home["p"] + rng.uniform(-0.05, 0.05, 3), home["rot"], rng.choice([-1.0, 1.0])]
        if controller == "joint":
            return np.r_[home["q"] + rng.uniform(-0.05, 0.05, 7), rng.choice([-1.0, 1.0])]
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


def _physics_rate(physics_step, per_control: int, steps: int) -> float:
    """Control-step equivalents/s of ``physics_step()`` called ``per_control`` times per control
    step (``_timed_steps`` with no resets and no actions)."""

    def control_step(_):
        for _ in range(per_control):
            physics_step()

    return _timed_steps(steps, reset=lambda k: None, action=lambda: None, step=control_step)


def _raw_physics_maniskill(env_id: str, steps: int, seed: int) -> float:
    """Control-step equivalents/s of the scene's physics alone (``scene.step()`` x sim steps per
    control step), robot and cubes at rest after the reset; ``env_id`` may name a size (``...@6``)."""
    import gymnasium as gym

    import maniskill_dthrl  # noqa: F401

    env_id, _, size = env_id.partition("@")
    env = gym.make(env_id, obs_mode="state", control_mode="pd_joint_pos", sim_backend="physx_cpu",
                   render_backend="none", disable_env_checker=True, **({"num_cubes": int(size)} if size else {}))
    try:
        env.reset(seed=seed)
        sim = env.unwrapped
        return _physics_rate(sim.scene.step, sim._sim_steps_per_control, steps)
    finally:
        env.close()


def _raw_physics_robosuite(env_name: str, steps: int, seed: int) -> float:
    """Control-step equivalents/s of MuJoCo alone (``mj_step`` x physics substeps per control
    step); ``env_name`` may name a size (``...@6``)."""
    import robosuite

    import robosuite_dthrl  # noqa: F401

    env_name, _, size = env_name.partition("@")
    env = robosuite.make(env_name, robots="Panda", has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False, hard_reset=False, control_freq=20, seed=seed,
                         **({"num_cubes": int(size)} if size else {}))
    try:
        env.reset()
        return _physics_rate(env.sim.step, int(round(env.control_timestep / env.model_timestep)), steps)
    finally:
        env.close()


EVAL_BASE_SEED = 100_000
"""First seed of the bench's ``dthrl eval`` episodes (``dthrl eval``'s own default)."""
INNER_LOOP_SIZES = (min(SCENE_SIZES["stack"]), max(SCENE_SIZES["stack"]))
"""Stacking scenes whose expert runs on both inner loops side by side (3 cubes and the largest)."""


class _PhysicsClock:
    """Seconds spent in the physics steps of both simulators while it is entered (ManiSkill's
    ``ManiSkillScene.step``, MuJoCo's ``mj_step1``/``mj_step2``/``mj_step``, wrapped for the
    time), whichever loop calls them."""

    def __init__(self):
        self.seconds = 0.0
        self._saved: list = []

    def _timed(self, step):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return step(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start
        return timed

    def __enter__(self):
        import mujoco
        from mani_skill.envs.scene import ManiSkillScene

        for owner, name in ((ManiSkillScene, "step"), (mujoco, "mj_step1"), (mujoco, "mj_step2"), (mujoco, "mj_step")):
            original = getattr(owner, name)
            self._saved.append((owner, name, original))
            setattr(owner, name, self._timed(original))
        return self

    def __exit__(self, *exc):
        for owner, name, original in reversed(self._saved):
            setattr(owner, name, original)
        self._saved.clear()


def _expert_inner_loops(backend: str, num_cubes: int, episodes: int, seed: int, repeats: int) -> dict:
    """``_interleaved_expert`` of the expert on the joint path for stacking at ``num_cubes``, one
    warm env per inner loop (``INNER_LOOPS``, the legacy one first)."""
    import gymnasium as gym

    from policies.core.controller import INNER_LOOPS

    size = {} if num_cubes == 3 else {"num_cubes": num_cubes}
    return _interleaved_expert(
        lambda loop: gym.make(TASKS["stack"].gym_id, backend=backend, disable_env_checker=True, inner_loop=loop, **size),
        tuple(reversed(INNER_LOOPS)), episodes, seed, repeats)


def _interleaved_expert(make_env, names: tuple, episodes: int, seed: int, repeats: int, run_episode=None) -> dict:
    """{name: {episodes, seconds, physics_seconds, control_steps, successes}} of the expert in one
    warm env per name (``make_env(name)``, warmed up with one untimed episode), the envs
    interleaved ``repeats`` times on the seeds ``seed .. seed + episodes - 1``; the physics timed
    by ``_PhysicsClock``. ``run_episode(env, seed)``: the expert's episode, by default
    ``expert.run_expert_episode`` (the stacking and sorting expert)."""
    from policies.core.expert import run_expert_episode

    run_expert_episode = run_episode or run_expert_episode
    envs = {name: make_env(name) for name in names}
    totals = {name: dict(episodes=0, seconds=0.0, physics_seconds=0.0, control_steps=0, successes=0) for name in names}
    try:
        for env in envs.values():
            run_expert_episode(env, seed + 10**6)  # warm-up, not timed
        for _ in range(repeats):
            for name, env in envs.items():
                with _PhysicsClock() as clock:
                    start = time.perf_counter()
                    records = [run_expert_episode(env, s) for s in range(seed, seed + episodes)]
                    seconds = time.perf_counter() - start
                t = totals[name]
                t["seconds"] += seconds
                t["physics_seconds"] += clock.seconds
                t["episodes"] += len(records)
                t["control_steps"] += sum(r.low_level_steps for r in records)
                t["successes"] += sum(r.success for r in records)
    finally:
        for env in envs.values():
            env.close()
    return totals


def _expert_figures(t: dict, raw: float) -> dict:
    """The figures of one ``_interleaved_expert`` total ``t`` against the raw physics rate ``raw``
    (control-step equivalents/s) of its scene."""
    rate = t["control_steps"] / t["seconds"]
    return {
        "episodes_per_second": t["episodes"] / t["seconds"],
        "control_steps_per_second": rate,
        "raw_physics_share": rate / raw,
        "physics_time_share": t["physics_seconds"] / t["seconds"],
        "success_rate": t["successes"] / t["episodes"],
        "episodes": t["episodes"],
    }


def _inner_loop_rows(expert_episodes: int, seed: int, repeats: int, steps: int, progress: bool,
                     raw_at_three: dict) -> dict:
    """{backend: {"stack@N": {loop: figures, "speedup": lean over legacy}}}: the expert's control
    steps/s on each inner loop, their share of the raw physics rate of the same scene (measured
    here, robot and cubes at rest; at 3 cubes ``raw_at_three``'s, {backend: rate}, measured before)
    and the share of their wall time spent in the physics."""
    from tqdm import tqdm

    rows: dict = {"maniskill": {}, "robosuite": {}}
    jobs = [(backend, n) for backend in rows for n in INNER_LOOP_SIZES]
    for backend, n in tqdm(jobs, desc="bench inner loop", disable=not progress, leave=False):
        raw_of = _raw_physics_maniskill if backend == "maniskill" else _raw_physics_robosuite
        name = TASKS["stack"].maniskill_id if backend == "maniskill" else TASKS["stack"].robosuite_name
        if n == 3:  # the default scene's, measured already
            raw = raw_at_three[backend]
        else:
            raw = float(np.median([raw_of(f"{name}@{n}", steps, seed) for _ in range(repeats)]))
        entry: dict = {"raw_physics": raw}
        for loop, t in _expert_inner_loops(backend, n, expert_episodes, seed, repeats).items():
            entry[loop] = _expert_figures(t, raw)
        entry["speedup"] = entry["lean"]["control_steps_per_second"] / entry["legacy"]["control_steps_per_second"]
        rows[backend][f"stack@{n}"] = entry
    return rows


def _eval_inner_loops(episodes: int, seed: int, progress: bool) -> dict:
    """``dthrl eval`` of the shipped default in ManiSkill, in this process, on both inner loops:
    {task: {loop: {episodes_per_second, success_rate, episodes}, "speedup"}}, the same seeds."""
    from policies.checkpoints import policy_checkpoint
    from policies.core.controller import INNER_LOOPS
    from policies.evaluation.runner import evaluate_checkpoint

    checkpoint = policy_checkpoint("default")
    table: dict = {}
    for task in ("stack", "sort"):
        entry: dict = {}
        for loop in reversed(INNER_LOOPS):
            start = time.perf_counter()
            report = evaluate_checkpoint(checkpoint, task, "maniskill", episodes=episodes, seeds=1, base_seed=seed,
                                         workers=1, progress=progress, controller_kwargs={"inner_loop": loop})
            seconds = time.perf_counter() - start
            entry[loop] = {"episodes_per_second": episodes / seconds, "success_rate": report.success_rate_mean,
                           "episodes": episodes}
        entry["speedup"] = entry["lean"]["episodes_per_second"] / entry["legacy"]["episodes_per_second"]
        table[task] = entry
    return table


REARRANGE_SIZES = (3, 10)
"""Rearrangement scenes whose expert episodes ``dthrl bench`` times in ManiSkill (the smallest and
the largest of the family)."""
REARRANGE_ID = "RearrangeCubes-v1"


def _rearrange_rows(episodes: int, seed: int, repeats: int, steps: int, progress: bool) -> dict:
    """{"N=n": figures} of the rearrangement expert in ManiSkill (true state) at ``REARRANGE_SIZES``:
    episodes/s, control steps/s and their share of the scene's raw physics rate, measured here."""
    import gymnasium as gym
    from tqdm import tqdm

    from policies.core.rearrange_expert import run_rearrange_episode

    rows = {}
    for n in tqdm(REARRANGE_SIZES, desc="bench rearrange", disable=not progress, leave=False):
        raw = float(np.median([_raw_physics_maniskill(f"{REARRANGE_ID}@{n}", steps, seed) for _ in range(repeats)]))
        totals = _interleaved_expert(
            lambda state: gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=n, state=state,
                                   disable_env_checker=True),
            ("true",), episodes, seed, repeats, run_episode=run_rearrange_episode)
        rows[f"N={n}"] = {state: _expert_figures(t, raw) for state, t in totals.items()} | {"raw_physics": raw}
    return rows


CONTROL_PATHS_OLD_NEW = tuple(reversed(CONTROL_PATHS))
"""The expert's two control paths, the old one (``ee_pose``) first."""


def _expert_paths(task: str, backend: str, episodes: int, seed: int, repeats: int) -> dict:
    """``_interleaved_expert`` of the expert on both control paths, one warm env each."""
    import gymnasium as gym

    from policies.core.tasks import get_task

    spec = get_task(task)
    return _interleaved_expert(
        lambda path: gym.make(spec.gym_id, backend=backend, disable_env_checker=True, control=path),
        CONTROL_PATHS_OLD_NEW, episodes, seed, repeats)


def run_bench(steps: int = 500, expert_episodes: int = 5, seed: int = 0, repeats: int = 3, progress: bool = True,
              full: bool = False, eval_episodes: int = 5) -> dict:
    """All figures of ``dthrl bench`` as one dict (see the module docstring). Without ``full``: the
    ratios a user needs in a few minutes, the primitives' joint control path only, scenes of 3 cubes,
    the expert's two paths once each; ``full``: every control mode, the largest scenes too, the
    expert ``repeats`` times."""
    from tqdm import tqdm

    from policies.core.tasks import TASKS

    result: dict = {"machine": _machine(), "steps_per_measure": steps, "repeats": repeats, "full": full}
    result["maniskill"] = _interleaved_medians(
        _control_steps_per_second, ("pd_joint_delta_pos", "pd_ee_pose", "pd_joint_pos") if full else ("pd_joint_pos",),
        [NATIVE_MANISKILL] + [t.maniskill_id for t in TASKS.values()] + (list(LARGEST_SCENES) if full else []),
        steps, seed, repeats, "bench ManiSkill", progress,
    )
    robosuite_tables = _interleaved_medians(
        _robosuite_steps_per_second, ("delta", "absolute", "joint") if full else ("joint",),
        [NATIVE_ROBOSUITE] + [t.robosuite_name for t in TASKS.values()] + (list(LARGEST_ROBOSUITE_SCENES) if full else []),
        steps, seed, repeats, "bench robosuite", progress,
    )
    names = {"delta": "osc_pose_delta", "absolute": "osc_pose_absolute", "joint": "joint_position_absolute"}
    result["robosuite"] = {names[mode]: table for mode, table in robosuite_tables.items()}
    raw = {"maniskill": {}, "robosuite": {}}
    for spec in TASKS.values():
        raw["maniskill"][spec.name] = float(np.median([_raw_physics_maniskill(spec.maniskill_id, steps, seed) for _ in range(repeats)]))
        raw["robosuite"][spec.name] = float(np.median([_raw_physics_robosuite(spec.robosuite_name, steps, seed) for _ in range(repeats)]))
    result["raw_physics"] = raw
    jobs = [(backend, name) for backend in ("maniskill", "robosuite") for name in TASKS]
    result["expert"] = {"maniskill": {}, "robosuite": {}}
    for backend, name in tqdm(jobs, desc="bench expert", disable=not progress, leave=False):
        entry = {}
        for path, t in _expert_paths(name, backend, expert_episodes, seed, repeats if full else 1).items():
            entry[path] = _expert_figures(t, raw[backend][name])
        entry["speedup"] = entry["joint"]["episodes_per_second"] / entry["ee_pose"]["episodes_per_second"]
        result["expert"][backend][name] = entry
    result["inner_loop"] = _inner_loop_rows(expert_episodes, seed, repeats if full else 1, steps, progress,
                                            {backend: raw[backend]["stack"] for backend in raw})
    result["eval_inner_loop"] = _eval_inner_loops(eval_episodes, EVAL_BASE_SEED, progress)
    result["rearrange"] = _rearrange_rows(expert_episodes, seed, repeats if full else 1, steps, progress)
    for backend in ("maniskill", "robosuite"):
        result[f"min_native_ratio_{backend}"] = min(
            v for table in result[backend].values() for k, v in table.items() if k.endswith("native_ratio")
        )
        result[f"min_expert_speedup_{backend}"] = min(e["speedup"] for e in result["expert"][backend].values())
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
    lines.append("raw physics (control-step equivalents/s):")
    for backend, table in result["raw_physics"].items():
        lines.append("  " + backend + ": " + ", ".join(f"{name} {rate:.0f}" for name, rate in table.items()))
    lines.append(f"expert, macro level, old (ee_pose) vs new (joint) control path, same seeds, warm envs, "
                 f"{result['repeats'] if result.get('full', True) else 1} rounds:")
    lines.append(f"  {'backend':<10}{'task':<6}{'path':<9}{'episodes/s':>11}{'control steps/s':>17}{'of raw physics':>16}{'success':>9}")
    for backend, tasks in result["expert"].items():
        for name, entry in tasks.items():
            for path in CONTROL_PATHS_OLD_NEW:
                e = entry[path]
                lines.append(f"  {backend:<10}{name:<6}{path:<9}{e['episodes_per_second']:>11.2f}{e['control_steps_per_second']:>17.0f}"
                             f"{e['raw_physics_share']:>16.0%}{e['success_rate']:>9.0%}")
            lines.append(f"  {'':<16}speedup {entry['speedup']:.2f}x")
    lines.append("expert, joint path, stacking, lean vs legacy inner loop, same seeds, warm envs "
                 "(of raw physics: control steps/s over the scene's raw physics rate; in physics: share of wall time):")
    lines.append(f"  {'backend':<10}{'scene':<9}{'loop':<8}{'episodes/s':>11}{'control steps/s':>17}{'of raw physics':>16}"
                 f"{'in physics':>12}{'success':>9}")
    for backend, scenes in result["inner_loop"].items():
        for scene, entry in scenes.items():
            for loop in ("legacy", "lean"):
                e = entry[loop]
                lines.append(f"  {backend:<10}{scene:<9}{loop:<8}{e['episodes_per_second']:>11.2f}{e['control_steps_per_second']:>17.0f}"
                             f"{e['raw_physics_share']:>16.0%}{e['physics_time_share']:>12.0%}{e['success_rate']:>9.0%}")
            lines.append(f"  {'':<19}speedup {entry['speedup']:.2f}x (raw physics {entry['raw_physics']:.0f}/s)")
    lines.append("dthrl eval, shipped default, ManiSkill, one process, lean vs legacy inner loop, same seeds:")
    for task, entry in result["eval_inner_loop"].items():
        lean, legacy = entry["lean"], entry["legacy"]
        lines.append(f"  {task:<6} {lean['episodes']} episodes: legacy {legacy['episodes_per_second']:.2f} episodes/s "
                     f"(success {legacy['success_rate']:.0%}), lean {lean['episodes_per_second']:.2f} episodes/s "
                     f"(success {lean['success_rate']:.0%}): {entry['speedup']:.2f}x")
    lines.append("expert, rearrangement (DTHRL-Rearrange-v0), ManiSkill, joint path, lean inner loop, warm env:")
    lines.append(f"  {'scene':<7}{'state':<8}{'episodes/s':>11}{'control steps/s':>17}{'of raw physics':>16}"
                 f"{'in physics':>12}{'success':>9}")
    for scene, entry in result["rearrange"].items():
        for state, e in entry.items():
            if state != "raw_physics":
                lines.append(f"  {scene:<7}{state:<8}{e['episodes_per_second']:>11.2f}{e['control_steps_per_second']:>17.0f}"
                             f"{e['raw_physics_share']:>16.0%}{e['physics_time_share']:>12.0%}{e['success_rate']:>9.0%}")
        lines.append(f"  {'':<15}raw physics {entry['raw_physics']:.0f}/s")
    for backend in ("maniskill", "robosuite"):
        lines.append(f"lowest ratio of ours to native ({backend}): {result[f'min_native_ratio_{backend}']:.2f}; "
                     f"lowest expert speedup: {result[f'min_expert_speedup_{backend}']:.2f}x")
    return "\n".join(lines)
