"""The conversion script: native demo files -> training dataset, across simulators, and merging.

    python -m demos.convert dataset runs/demos/stack_maniskill.h5 runs/demos/sort_maniskill.h5 \\
        --out runs/datasets/maniskill.h5                    # (a) one macro-level training dataset
    python -m demos.convert cross runs/demos/stack_maniskill.h5 --to robosuite \\
        --out runs/demos/stack_from_maniskill.hdf5          # (b) re-execute in the other simulator
    python -m demos.convert merge a.h5 b.h5 --out ab.h5     # (c) concatenate native files

(also ``dthrl convert ...``). (a) needs no simulator: every native file carries its macro-level
annotation. (b) sets up each episode's initial configuration in the target simulator and runs
the same macro-actions there, recording natively; each converted episode's ``macro`` group keeps
``source`` = {file, episode, backend, success, reproduced}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from dataclasses import asdict, dataclass, replace
from typing import Optional, Sequence

import numpy as np

from demos.collect import SCENE_FIELDS, CollectReport, record_jobs
from demos.episodes import Behaviour, EpisodeJob
from demos.native import DATASET, NATIVE_SUFFIX, DemoFileError, merge, open_demo, refuse_existing, require_task
from demos.summary import format_collect
from policies.core.arguments import positive_int
from policies.core.executor import Workers, add_executor_arguments, executor_from_args
from policies.core.objects import from_vector
from policies.core.tasks import task_size_kwargs
from policies.data.dataset import QUALITIES, write_dataset


@dataclass
class DatasetReport:
    out: str
    episodes: int
    steps: int
    tasks: dict[str, int]
    qualities: dict[str, int]
    success_rate: float

    def to_dict(self) -> dict:
        return asdict(self)


def to_dataset(paths: Sequence[str], out: str, task: Optional[str] = None, overwrite: bool = False,
               layout: Optional[str] = None) -> DatasetReport:
    """(a) Write the macro-level episodes of ``paths`` (native files or datasets, any mix) as one
    training dataset ``out``; with ``task``, every input must hold only that task. ``layout``
    "objects": every state in the object-centric layout (3-cube vector states converted), so
    scenes of several sizes go into one dataset; None: as recorded."""
    refuse_existing(out, overwrite)
    demos = [open_demo(p) for p in paths]  # all inputs are checked before anything is written
    for d in demos:
        require_task(d, task)
    episodes = [e for d in demos for e in d.episodes()]
    if layout == "objects":
        episodes = [replace(e, states=np.stack([from_vector(s) for s in e.states])) if e.state_layout == "vector" else e
                    for e in episodes]
    elif layout is not None:
        raise ValueError(f"unknown layout {layout!r}; choose objects (or none: as recorded)")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    write_dataset(out, episodes, sources=[os.path.basename(p) for p in paths])
    return DatasetReport(
        out=out,
        episodes=len(episodes),
        steps=int(sum(e.length for e in episodes)),
        tasks=dict(Counter(e.task for e in episodes)),
        qualities={q: c for q in QUALITIES if (c := sum(e.quality == q for e in episodes))},
        success_rate=float(np.mean([e.success for e in episodes])),
    )


def cross_simulator(
    path: str,
    target: str,
    out: str,
    workers: Workers = 1,
    count: Optional[int] = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> CollectReport:
    """(b) Re-execute the episodes of the native file ``path`` in the ``target`` simulator and
    record them in its native format. ``report.extra`` gives the share of episodes whose success
    was reproduced, overall and per quality."""
    demo = open_demo(path)
    if demo.format == DATASET:
        raise DemoFileError(f"{path}: a training dataset; cross-simulator conversion needs a native demo file")
    if target not in NATIVE_SUFFIX:
        raise ValueError(f"unknown target simulator {target!r}; choose one of {', '.join(NATIVE_SUFFIX)}")
    if demo.format == target:
        raise DemoFileError(f"{path} is already a {target} file")
    if not out.endswith(NATIVE_SUFFIX[target]):
        raise ValueError(f"{target} demo files end in {NATIVE_SUFFIX[target]}: got {out}")
    if len(demo.tasks) != 1:
        raise DemoFileError(f"{path}: holds several tasks ({', '.join(demo.tasks)})")
    episodes = list(demo.episodes())[:count]
    scenes = {e.scene_task() for e in episodes}  # the size and start the target must build
    if len(scenes) > 1:
        raise DemoFileError(f"{path}: episodes of several scenes ({'; '.join(sorted(str(task_size_kwargs(t)) for t in scenes))})")
    jobs = [
        EpisodeJob(
            index=i, seed=e.seed, quality=e.quality, actions=[int(a) for a in e.actions],
            episode_config=e.episode_config,
            source={"file": os.path.basename(path), "episode": i, "backend": demo.format, "success": e.success},
        )
        for i, e in enumerate(episodes)
    ]
    scene = task_size_kwargs(scenes.pop()) if scenes else {}
    settings = {"kind": "cross", "source": os.path.abspath(path), "source_episodes": len(jobs), "target": target,
                **{k: v for k, v in scene.items() if k in SCENE_FIELDS}}  # as a collection records its scene
    description = f"{len(jobs)} episodes of {os.path.basename(path)} ({demo.format}) re-executed in {target}"
    reproduced: dict[str, list[bool]] = {}

    report = record_jobs(
        demo.tasks[0], target, jobs, Behaviour(), 0, out, settings, workers=workers, resume=resume,
        overwrite=overwrite, progress=progress, description=description,
        scene=scene or None,
    )
    out_demo = open_demo(out)
    for e, src in zip(out_demo.episodes(), out_demo.sources()):
        reproduced.setdefault(e.quality, []).append(bool(src["reproduced"]))
    every = [r for rs in reproduced.values() for r in rs]
    report.extra = {
        "source": path,
        "reproduced": float(np.mean(every)),
        "reproduced_by_quality": {q: float(np.mean(reproduced[q])) for q in QUALITIES if q in reproduced},
        "source_success_rate": float(np.mean([e.success for e in episodes])),
    }
    return report


def merge_native(paths: Sequence[str], out: str, overwrite: bool = False) -> int:
    """(c) Concatenate native files of one format and environment; returns the episode count."""
    refuse_existing(out, overwrite)
    return merge(paths, out)


def _print_report(report, text: str, as_json: bool) -> None:
    print(json.dumps(report.to_dict() if hasattr(report, "to_dict") else report) if as_json else text)


def add_arguments(p: argparse.ArgumentParser, backend_names: Sequence[str] = ("maniskill", "robosuite")) -> None:
    """The options of the conversion script (``dthrl convert`` and ``python -m demos.convert``)."""
    p.add_argument("mode", choices=["dataset", "cross", "merge"])
    p.add_argument("inputs", nargs="+", help="input files")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--task", choices=["stack", "sort"], default=None, help="dataset: require that every input holds this task")
    p.add_argument("--layout", choices=["objects"], default=None, help="dataset: every state in the object-centric "
                   "layout (3-cube vector states converted), so scenes of several sizes share one dataset")
    p.add_argument("--to", choices=backend_names, default="robosuite", help="cross: the target simulator")
    p.add_argument("--count", type=positive_int, default=None, help="cross: convert only the first COUNT episodes")
    add_executor_arguments(p, what="cross: simulator processes")
    p.add_argument("--resume", action="store_true", help="cross: continue an interrupted conversion")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")



def run(args: argparse.Namespace) -> int:
    """Carry out the conversion ``args`` name (from :func:`add_arguments`) and print its report."""
    if args.mode == "dataset":
        r = to_dataset(args.inputs, args.out, task=args.task, overwrite=args.overwrite, layout=args.layout)
        text = (f"wrote {r.out}: {r.episodes} episodes, {r.steps} macro steps, tasks {r.tasks}, "
                f"qualities {r.qualities}, success {r.success_rate:.1%}")
        _print_report(r, text, args.json)
    elif args.mode == "cross":
        if len(args.inputs) != 1:
            raise ValueError("cross converts one file at a time")
        r = cross_simulator(args.inputs[0], args.to, args.out, workers=executor_from_args(args), count=args.count,
                                    resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress)
        _print_report(r, format_collect(r), args.json)
    else:
        n = merge_native(args.inputs, args.out, overwrite=args.overwrite)
        _print_report({"out": args.out, "episodes": n}, f"wrote {args.out}: {n} episodes", args.json)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m demos.convert", description=__doc__.split("\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ValueError, FileNotFoundError) as exc:
        print(f"demos.convert: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
