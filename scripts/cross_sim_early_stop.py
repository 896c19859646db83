"""The cross-simulator check of ``tests/test_demos.py``'s five-cube collection over more episodes,
with ``early_stop`` forced one way in both simulators (docs/tasks_and_primitives.md, "Fewer
control steps"): collect in ManiSkill, verify the file by ManiSkill's replay, re-execute its
macro-actions in robosuite (``demos.convert.cross_simulator``) and count the episodes whose
success the other simulator reproduced.

    PYTHONPATH=. .venv/bin/python scripts/cross_sim_early_stop.py --early-stop --episodes 40 --json on.json
    PYTHONPATH=. .venv/bin/python scripts/cross_sim_early_stop.py --no-early-stop --episodes 40 --json off.json

The option is forced by giving both controller classes that keyword's default in this process
(collection and conversion run here, one worker), whatever the installed default is; a caller that
passes it explicitly still wins.
"""
import argparse
import functools
import json
import os
import tempfile


def force_early_stop(flag: bool) -> None:
    """Both simulators' primitive controllers (and their subclasses) default to ``early_stop=flag``."""
    from maniskill_dthrl.controller import ManiSkillPrimitiveController
    from robosuite_dthrl.controller import RobosuitePrimitiveController

    for cls in (ManiSkillPrimitiveController, RobosuitePrimitiveController):
        cls.__init__ = functools.partialmethod(cls.__init__, early_stop=flag)


def check(task: str, num_cubes: int, initial_towers: bool, episodes: int, seed: int, workdir: str) -> dict:
    """Per episode (quality, ManiSkill success, robosuite success, reproduced) and the shares."""
    from demos.collect import CollectionSpec, collect
    from demos.convert import cross_simulator
    from demos.native import open_demo
    from demos.verify import verify_maniskill

    spec = CollectionSpec(task, "maniskill", episodes=episodes, expert_fraction=0.5, suboptimal_fraction=0.5,
                          seed=seed, num_cubes=num_cubes, initial_towers=initial_towers)
    source = os.path.join(workdir, "source.h5")
    collect(spec, out=source, progress=False)
    replay = verify_maniskill(source)
    crossed = os.path.join(workdir, "crossed.hdf5")
    report = cross_simulator(source, "robosuite", crossed, progress=False)
    rows = [{"seed": int(e.seed), "quality": e.quality, "maniskill": bool(src["success"]), "robosuite": bool(e.success),
             "reproduced": bool(src["reproduced"])}
            for e, src in zip(open_demo(crossed).episodes(), open_demo(crossed).sources())]
    return {"task": task, "num_cubes": num_cubes, "initial_towers": initial_towers, "first_seed": seed,
            "episodes": episodes, "replay_success_flags_equal": replay.success_flags_equal, **report.extra, "rows": rows}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--early-stop", action=argparse.BooleanOptionalAction, required=True)
    p.add_argument("--task", default="sort")
    p.add_argument("--num-cubes", type=int, default=5)
    p.add_argument("--initial-towers", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=3, help="first seed (the test's: 3)")
    p.add_argument("--json", metavar="PATH", required=True)
    args = p.parse_args()
    force_early_stop(args.early_stop)
    with tempfile.TemporaryDirectory() as workdir:
        result = {"early_stop": args.early_stop,
                  **check(args.task, args.num_cubes, args.initial_towers, args.episodes, args.seed, workdir)}
    with open(args.json, "w") as f:
        json.dump(result, f, indent=1)
    print(f"early_stop={args.early_stop} {args.task} N={args.num_cubes} towers={args.initial_towers}: "
          f"reproduced {result['reproduced']:.3f} {result['reproduced_by_quality']}, ManiSkill replay flags equal "
          f"{result['replay_success_flags_equal']:.3f}, ManiSkill success {result['source_success_rate']:.3f}", flush=True)
