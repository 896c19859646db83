"""Where the expert's macro steps spend their time: a cProfile of warm expert episodes, the top
entries by own time, and the share of wall time in the physics (docs/tasks_and_primitives.md).

    .venv/bin/python scripts/profile_expert.py --backend maniskill --inner-loop lean --episodes 10

Run it from an older checkout (``PYTHONPATH=<checkout>``) for the profile before a change; an
option the checkout lacks (``--inner-loop``) is left out by passing ``--inner-loop none``.
"""
import argparse
import cProfile
import io
import pstats
import time


def profile(backend: str, task: str, inner_loop: str, episodes: int, num_cubes: int, top: int) -> str:
    """The report: control steps/s (profiled), then the ``top`` entries by own time."""
    import gymnasium as gym

    from policies.core.expert import run_expert_episode
    from policies.core.tasks import get_task

    kwargs = {} if inner_loop == "none" else {"inner_loop": inner_loop}
    if num_cubes != 3:
        kwargs["num_cubes"] = num_cubes
    env = gym.make(get_task(task).gym_id, backend=backend, disable_env_checker=True, **kwargs)
    try:
        run_expert_episode(env, 10**6)  # warm-up: imports, first scene, caches
        profiler = cProfile.Profile()
        start = time.perf_counter()
        profiler.enable()
        steps = sum(run_expert_episode(env, seed).low_level_steps for seed in range(episodes))
        profiler.disable()
        seconds = time.perf_counter() - start
    finally:
        env.close()
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out).sort_stats("tottime")
    physics = sum(row[2] for func, row in stats.stats.items()
                  if func[2] in ("<built-in method sapien.pysapien.step>", "<built-in method mujoco._functions.mj_step1>",
                                 "<built-in method mujoco._functions.mj_step2>", "<built-in method mujoco._functions.mj_step>"))
    stats.print_stats(top)
    head = (f"{backend} {task} N={num_cubes} inner loop {inner_loop}: {episodes} episodes, {steps} control steps in "
            f"{seconds:.2f} s profiled ({steps / seconds:.0f}/s); physics {physics:.2f} s = {physics / seconds:.0%} of it")
    return head + "\n" + out.getvalue()


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=["maniskill", "robosuite"], default="maniskill")
    parser.add_argument("--task", choices=["stack", "sort"], default="stack")
    parser.add_argument("--inner-loop", default="lean", help="lean, legacy, or none (a checkout without the option)")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--num-cubes", type=int, default=3)
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args()
    print(profile(args.backend, args.task, args.inner_loop, args.episodes, args.num_cubes, args.top))
