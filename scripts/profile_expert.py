"""Where the expert's macro steps spend their time: a cProfile of warm expert episodes, the top
entries by own time, and the share of wall time in the physics (docs/tasks_and_primitives.md);
with ``--policy NAME|PATH``, a checkpoint's ``dthrl eval`` episodes in this process instead, and
the share of its time in the policy's decisions.

    .venv/bin/python scripts/profile_expert.py --backend maniskill --inner-loop lean --episodes 10
    .venv/bin/python scripts/profile_expert.py --policy default --episodes 10
    .venv/bin/python scripts/profile_expert.py --task rearrange --num-cubes 8 --episodes 3   # camera state

Run it from an older checkout (``PYTHONPATH=<checkout>``) for the profile before a change; an
option the checkout lacks (``--inner-loop``) is left out by passing ``--inner-loop none``.
"""
import argparse
import cProfile
import io
import pstats
import time

RENDER = ("<built-in method sapien.pysapien.render.take_picture>", "<built-in method sapien.pysapien.render.get_picture>")
"""SAPIEN's pictures of the perception cameras (the rearrangement's camera state; Mesa's software Vulkan here)."""
PHYSICS = ("<built-in method sapien.pysapien.step>", "<built-in method mujoco._functions.mj_step1>",
           "<built-in method mujoco._functions.mj_step2>", "<built-in method mujoco._functions.mj_step>")


def _expert_episodes(backend: str, task: str, episodes: int, kwargs: dict) -> tuple:
    """``episodes`` warm expert episodes under the profiler; what they were."""
    import gymnasium as gym

    from policies.core.expert import run_expert_episode
    from policies.core.tasks import get_task

    if task == "rearrange":  # the family's expert on its default state, the camera's estimate
        from policies.core.rearrange_expert import run_rearrange_episode as run_expert_episode

        env = gym.make("DTHRL-Rearrange-v0", backend=backend, disable_env_checker=True, **kwargs)
    else:
        env = gym.make(get_task(task).gym_id, backend=backend, disable_env_checker=True, **kwargs)
    try:
        run_expert_episode(env, 10**6)  # warm-up: imports, first scene, caches
        with _profiled() as run:
            steps = sum(run_expert_episode(env, seed).low_level_steps for seed in range(episodes))
    finally:
        env.close()
    return run, f"{episodes} expert episodes, {steps} control steps", steps


def _policy_episodes(policy: str, backend: str, task: str, episodes: int, kwargs: dict) -> tuple:
    """``episodes`` of ``dthrl eval`` in this process under the profiler (its env start included)."""
    from policies.checkpoints import policy_checkpoint
    from policies.evaluation.runner import evaluate_checkpoint

    checkpoint = policy_checkpoint(policy)
    evaluate_checkpoint(checkpoint, task, backend, episodes=1, seeds=1, base_seed=10**6, progress=False,
                        controller_kwargs=kwargs)  # warm-up
    with _profiled() as run:
        report = evaluate_checkpoint(checkpoint, task, backend, episodes=episodes, seeds=1, progress=False,
                                     controller_kwargs=kwargs)
    return run, f"{episodes} episodes of {policy} (success {report.success_rate_mean:.0%})", None


class _profiled:
    """A cProfile of the ``with`` block and its wall seconds."""

    def __enter__(self):
        self.profiler = cProfile.Profile()
        self.start = time.perf_counter()
        self.profiler.enable()
        return self

    def __exit__(self, *exc):
        self.profiler.disable()
        self.seconds = time.perf_counter() - self.start


def profile(backend: str, task: str, inner_loop: str, episodes: int, num_cubes: int, top: int,
            policy: str = "") -> str:
    """The report: the rate (profiled), the physics' share (and the policy's), then the ``top``
    entries by own time."""
    kwargs = {} if inner_loop == "none" else {"inner_loop": inner_loop}
    if num_cubes != 3 or task == "rearrange":
        kwargs["num_cubes"] = num_cubes
    if policy:
        run, what, steps = _policy_episodes(policy, backend, task, episodes, kwargs)
    else:
        run, what, steps = _expert_episodes(backend, task, episodes, kwargs)
    out = io.StringIO()
    stats = pstats.Stats(run.profiler, stream=out).sort_stats("tottime")
    physics = sum(row[2] for func, row in stats.stats.items() if func[2] in PHYSICS)
    render = sum(row[2] for func, row in stats.stats.items() if func[2] in RENDER)
    deciding = sum(row[3] for func, row in stats.stats.items() if func[2] == "act" and "policies/models/policy.py" in func[0])
    stats.print_stats(top)
    rate = f" ({steps / run.seconds:.0f} control steps/s)" if steps else ""
    head = (f"{backend} {task} N={num_cubes} inner loop {inner_loop}: {what} in {run.seconds:.2f} s profiled{rate}; "
            f"physics {physics:.2f} s = {physics / run.seconds:.0%} of it"
            + (f"; the cameras' pictures {render:.2f} s = {render / run.seconds:.0%}" if render else "")
            + (f"; the policy's decisions {deciding:.2f} s = {deciding / run.seconds:.0%}" if policy else ""))
    return head + "\n" + out.getvalue()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["maniskill", "robosuite"], default="maniskill")
    parser.add_argument("--task", choices=["stack", "sort", "rearrange"], default="stack")
    parser.add_argument("--inner-loop", default="lean", help="lean, legacy, or none (a checkout without the option)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--num-cubes", type=int, default=3)
    parser.add_argument("--top", type=int, default=12)
    parser.add_argument("--policy", default="", help="a checkpoint (name or path): its dthrl eval episodes, not the expert's")
    args = parser.parse_args()
    print(profile(args.backend, args.task, args.inner_loop, args.episodes, args.num_cubes, args.top, args.policy))
