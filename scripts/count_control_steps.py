"""Where the expert's control steps go, per primitive phase: the segments and settle waits of each
primitive's moves (via waypoints apart from the grasp and release poses), the gripper's waits and
the waits for the cubes to rest (docs/tasks_and_primitives.md, "Fewer control steps").

    PYTHONPATH=. .venv/bin/python scripts/count_control_steps.py --task stack --num-cubes 3 --episodes 20 [--early-stop]

It wraps the shared waypoint methods of this process (``policies.primitives.waypoints``) to label
each control step with the phase it runs in; the physics is untouched.
"""
import argparse
import collections
import time

from policies.primitives.waypoints import WaypointPrimitiveController as Waypoints

phase = ["other"]
steps = collections.Counter()  # phase -> control steps
segment_steps = collections.Counter()  # phase -> control steps of its moves' segments (the rest: settling)


def _labelled(method, label):
    """``method`` of the waypoint controller, running its control steps under ``label(args)``."""
    def run(self, *args, **kwargs):
        outer = phase[0]
        phase[0] = label(outer, args, kwargs)
        try:
            return method(self, *args, **kwargs)
        finally:
            phase[0] = outer
    return run


def _instrument() -> None:
    step, segment = Waypoints._step, Waypoints._segment_qpos

    def counted_step(self, *args, **kwargs):
        steps[phase[0]] += 1
        return step(self, *args, **kwargs)

    def counted_segment(self, start, goal, yaw_start, yaw_goal, n):
        segment_steps[phase[0]] += n
        return segment(self, start, goal, yaw_start, yaw_goal, n)

    Waypoints._step, Waypoints._segment_qpos = counted_step, counted_segment
    Waypoints._move_to = _labelled(Waypoints._move_to, lambda outer, a, k: outer + ("/via move" if k.get("via") else "/move"))
    Waypoints._set_gripper = _labelled(Waypoints._set_gripper, lambda outer, a, k: outer + "/gripper " + a[0])
    Waypoints._close_on = _labelled(Waypoints._close_on, lambda outer, a, k: outer + "/gripper close on the cube")
    Waypoints._wait_static = _labelled(Waypoints._wait_static, lambda outer, a, k: outer + "/wait for the cubes to rest")
    Waypoints._pick = _labelled(Waypoints._pick, lambda outer, a, k: "pick")
    Waypoints._place = _labelled(Waypoints._place, lambda outer, a, k: "place")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--backend", default="maniskill")
    p.add_argument("--task", default="stack")
    p.add_argument("--num-cubes", type=int, default=3)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--early-stop", action="store_true")
    args = p.parse_args()
    import gymnasium as gym

    from policies.core.expert import run_expert_episode
    from policies.core.tasks import get_task

    _instrument()
    env = gym.make(get_task(args.task, args.num_cubes).gym_id, backend=args.backend, disable_env_checker=True,
                   num_cubes=args.num_cubes, early_stop=args.early_stop)
    run_expert_episode(env, 10**6)  # warm-up
    steps.clear()
    segment_steps.clear()
    start, successes = time.perf_counter(), 0
    for seed in range(args.episodes):
        successes += run_expert_episode(env, seed).success
    seconds = time.perf_counter() - start
    env.close()
    total, n = sum(steps.values()), args.episodes
    print(f"{args.backend} {args.task} N={args.num_cubes} early_stop={args.early_stop}: {n} expert episodes, "
          f"success {successes}/{n}, {total / n:.1f} control steps per episode, {n / seconds:.2f} episodes/s")
    for name, count in steps.most_common():
        moving = segment_steps.get(name, 0)
        split = f"  (segments {moving / n:.1f}, settling {(count - moving) / n:.1f})" if "move" in name else ""
        print(f"  {name:38s} {count / n:6.1f} per episode {100 * count / total:5.1f} %{split}")


if __name__ == "__main__":
    main()
