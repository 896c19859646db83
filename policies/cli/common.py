"""What the ``dthrl`` commands share: argument types, option groups, output helpers."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
from typing import Iterator, Optional

from policies.core.arguments import fraction, positive_int, size_list  # noqa: F401 (the commands import them from here)


def tasks_of(args: argparse.Namespace) -> list[str]:
    """The tasks a ``--task stack|sort|both`` option names."""
    return ["stack", "sort"] if args.task == "both" else [args.task]


def backends(symbolic: bool = True) -> list[str]:
    """Backend names for ``--backend``; ``symbolic=False`` leaves out the symbolic model (for
    commands that write a simulator's native files)."""
    from policies.core.controller import BACKENDS, SIMULATORS

    return sorted(BACKENDS if symbolic else SIMULATORS)


def fmt(value: Optional[float], spec: str = ".2f") -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def print_report(report, text: str, as_json: bool) -> None:
    print(json.dumps(report.to_dict() if hasattr(report, "to_dict") else report) if as_json else text)


@contextlib.contextmanager
def no_empty_folder_left_on_failure(out: str) -> Iterator[None]:
    """Run a command that writes into folder ``out``; if it fails, remove the folders of ``out``
    that did not exist before and are still empty (a failed command leaves no empty run folder
    behind; anything it wrote stays, for a look or ``--resume``)."""
    missing, folder = [], os.path.abspath(out)
    while not os.path.exists(folder):
        missing.append(folder)  # deepest first
        parent = os.path.dirname(folder)
        if parent == folder:
            break
        folder = parent
    try:
        yield
    except BaseException:
        for created in missing:
            try:
                os.rmdir(created)  # removes only an empty folder
            except OSError:
                break
        raise


def add_episode_args(p: argparse.ArgumentParser, task: str, episodes: int, more_tasks: tuple = ()) -> None:
    """The options every episode-running command shares (``more_tasks``: task names beyond
    stack, sort and both that the command runs, e.g. ``rearrange``)."""
    p.add_argument("--task", choices=["stack", "sort", "both", *more_tasks], default=task)
    p.add_argument("--episodes", type=positive_int, default=episodes)
    p.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_control_argument(p: argparse.ArgumentParser) -> None:
    """How the primitives drive the robot (``policies.core.controller.CONTROL_PATHS``)."""
    from policies.core.controller import CONTROL_PATHS

    p.add_argument("--control", choices=CONTROL_PATHS, default=CONTROL_PATHS[0],
                   help="joint-position targets from IK once per waypoint (default), or the old path: a TCP pose "
                        "every control step (ManiSkill pd_ee_pose, robosuite OSC_POSE)")


def add_failure_argument(p: argparse.ArgumentParser) -> None:
    """Injected primitive failures (``policies.core.controller.injected_failures``)."""
    p.add_argument("--failure-rate", type=fraction, default=0.0,
                   help="each grasp and placement fails on purpose with this probability (a missed grasp, a cube "
                        "put down on the table), decided by the episode seed; the stochastic-primitive setting")


def cube_counts(text: str):
    """``--num-cubes`` of a command that takes several sizes: ``N`` (an int), ``A-B`` or ``A,B,..``
    (a tuple of ints)."""
    try:
        sizes = size_list(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return sizes if "-" in text or "," in text else sizes[0]


def add_scene_arguments(p: argparse.ArgumentParser, several: bool = False) -> None:
    """The scene's size and start (``policies.core.tasks.get_task``); ``several``: ``--num-cubes``
    also takes a range of sizes (``cube_counts``)."""
    p.add_argument("--num-cubes", type=cube_counts if several else int, default=3,
                   help="cubes (and slots) in the scene: stacking 3-6, sorting 3-5, rearrange 3-10 (default 3)"
                   + ("; rearrange also a range, e.g. 3-6 (episode i has the i-th size in turn)" if several else ""))
    p.add_argument("--initial-towers", action="store_true",
                   help="start with some cubes stacked in towers the goal does not want")


def scene_kwargs(args: argparse.Namespace) -> dict:
    """Env keyword arguments of ``add_scene_arguments``'s options (none at their defaults)."""
    kwargs = {}
    if args.num_cubes != 3:
        kwargs["num_cubes"] = args.num_cubes
    if args.initial_towers:
        kwargs["initial_towers"] = True
    return kwargs


REARRANGE_ONLY = ("num_places", "structure", "state")
"""Options that only the rearrangement family reads (``add_rearrange_arguments``)."""


def add_rearrange_arguments(p: argparse.ArgumentParser, reader: str = "the policy") -> None:
    """``--num-places``, ``--structure``, ``--state``: the rearrangement family's scene and observation."""
    from policies.core.rearrange import PLACE_COUNTS
    from policies.core.rearrange_observation import STATE_SETTINGS

    p.add_argument("--num-places", type=int, default=None,
                   help=f"rearrange: marked table places, {PLACE_COUNTS[0]}-{PLACE_COUNTS[-1]} (default by size)")
    p.add_argument("--structure", default=None, metavar="FILE",
                   help="rearrange: start and goal from a structure file (JSON; docs/rearrange.md)")
    p.add_argument("--state", choices=STATE_SETTINGS, default="camera",
                   help=f"rearrange: what {reader} reads: the camera's estimate (cubes inside towers hidden; "
                        "--perception adds a noise grade) or the true state, a reference")


def refuse_rearrange_only(args: argparse.Namespace, also: tuple[str, ...] = ()) -> None:
    """ValueError (one line) for a rearrange-only option given with another task (``also``: the
    command's own rearrange-only options besides ``REARRANGE_ONLY``, e.g. ``dthrl expert``'s video)."""
    given = [f"--{name.replace('_', '-')}" for name in REARRANGE_ONLY + also if getattr(args, name) not in (None, "camera")]
    if given:
        raise ValueError(f"{', '.join(given)}: only for --task rearrange")


def rearrange_kwargs(args: argparse.Namespace) -> dict:
    """Env keyword arguments of a ``--task rearrange`` command (``add_primitive_args``' and
    ``add_rearrange_arguments``' options; without ``num_cubes``); bad input (sizes, the structure
    file, the backend) is refused here, in one line, before any episode runs."""
    from policies.core.rearrange import get_rearrange_task, load_structure

    task = get_rearrange_task(args.num_cubes, args.num_places)
    kwargs = {k: v for k, v in primitive_kwargs(args).items() if k not in ("num_cubes", "initial_towers")}
    kwargs["num_places"] = task.num_places
    if args.structure:
        task.checked_episode(load_structure(args.structure))
        kwargs["structure"] = args.structure
    if args.state != "camera":
        kwargs["state"] = args.state
    return kwargs


def add_primitive_args(p: argparse.ArgumentParser) -> None:
    """How the primitives run: their approach phase, where they read their target object, how
    they drive the robot, and whether they fail on purpose; and the scene they run in."""
    add_scene_arguments(p)
    add_control_argument(p)
    from policies.core.controller import INNER_LOOPS

    p.add_argument("--inner-loop", choices=INNER_LOOPS, default=INNER_LOOPS[0],
                   help="how a primitive's control steps run: drive targets and physics only (default), or the previous "
                        "loop through the simulator's own step (legacy, for side-by-side timing; the same physics, bitwise)")
    p.add_argument("--early-stop", action=argparse.BooleanOptionalAction, default=None,
                   help="end a primitive's waits as soon as what they wait for holds: via waypoints once the TCP is within "
                        "1 cm, a grasp once the cube is held (a fifth fewer control steps; on by default, except when "
                        "recording demonstrations; --no-early-stop: the full waits the record store's records were made with)")
    add_failure_argument(p)
    p.add_argument("--approach", default="scripted", metavar="{scripted,learned,PATH}",
                   help="the pick primitive's approach: scripted waypoints, the shipped PPO policy, or a weights-only policy .pt")
    from policies.primitives.perception import PERCEPTION_MODES

    p.add_argument("--perception", choices=PERCEPTION_MODES, default="state",
                   help="target object positions from the simulator state, the RGB-D perception cameras, or the "
                   "cameras with a low or high level of sensor noise (depth noise, dropped pixels, calibration error, "
                   "swapped cube labels: policies.primitives.perception.SENSOR_NOISE)")


def primitive_kwargs(args: argparse.Namespace) -> dict:
    """Env and controller keyword arguments of ``add_primitive_args``'s options; an option left at
    its default passes nothing, so the controller's own default holds (``early_stop``: on, except
    when recording or under ``DTHRL_EARLY_STOP``) and the symbolic backend, which takes none of the
    simulators' options, still accepts a default run."""
    kwargs = scene_kwargs(args)
    if args.approach != "scripted":
        if args.approach != "learned":
            if not os.path.isfile(args.approach):
                raise ValueError(f"--approach: no policy file {args.approach!r} (or use scripted / learned)")
            from policies.primitives.approach import read_approach_file

            read_approach_file(args.approach)  # refuse a bad file here, before any simulator or worker starts
        kwargs["approach"] = args.approach
    if args.perception != "state":
        kwargs["perception"] = args.perception
    if args.control != "joint":  # CONTROL_PATHS[0], the controllers' default
        kwargs["control"] = args.control
    if args.inner_loop != "lean":  # INNER_LOOPS[0], the controllers' default
        kwargs["inner_loop"] = args.inner_loop
    if args.early_stop is not None:  # None: the controller's own default
        kwargs["early_stop"] = args.early_stop
    if args.failure_rate:
        from policies.core.controller import injected_failures

        kwargs["failure_probs"] = injected_failures(args.failure_rate)
    return kwargs


def add_config_arguments(p: argparse.ArgumentParser, config_class: type, skip: tuple = ()) -> None:
    """One option per field of the config dataclass ``config_class`` (``--field-name``), its
    default and help read from the dataclass (``policies.methods.registry.setting``): the one
    place training defaults live. Booleans get ``--name/--no-name``."""
    defaults = config_class()
    group = p.add_argument_group(f"{config_class.__name__} settings")
    for f in dataclasses.fields(config_class):
        if f.name in skip:
            continue
        default = getattr(defaults, f.name)
        meta = f.metadata
        help_text = (meta.get("help") or "") + f" (default {default})"
        flag = "--" + f.name.replace("_", "-")
        if isinstance(default, bool):
            group.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default, help=help_text)
            continue
        kind = {"positive": positive_int, "fraction": fraction}.get(meta.get("check"), type(default))
        group.add_argument(flag, dest=f.name, type=kind, default=default, choices=meta.get("choices"), help=help_text)


def config_from_args(config_class: type, args: argparse.Namespace):
    """The config dataclass of the options ``add_config_arguments`` added."""
    return config_class(**{f.name: getattr(args, f.name) for f in dataclasses.fields(config_class) if hasattr(args, f.name)})
