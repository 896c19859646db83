"""How the long-horizon study's pieces (``experiments.long_horizon``) are made: each one the
`dthrl` command its record names (`dthrl collect` per size and `dthrl convert`, `dthrl train`,
`dthrl eval`, `dthrl expert`), called in process through `dthrl`'s own parser; and ``StudyMaker``,
which makes what the record store lacks in the study's order, each piece recorded as it ends. The
functions are looked up at call time, so a test can replace them."""

from __future__ import annotations

import concurrent.futures
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from typing import Optional

from experiments.long_horizon import (
    FROZEN,
    ONLINE,
    PLANNERS,
    TRAINING_SIZES,
    ZERO_SHOT,
    Piece,
    Setting,
    dataset_piece,
    eval_piece,
    train_piece,
)
from experiments.long_horizon_results import study_rows
from experiments.making import dataset_contents, trained_record_data, write_json
from experiments.plan import ResultsPlan
from policies.core.executor import worker_context
from policies.experiments.records import episode_columns, key_sha256
from policies.methods import get_method
from policies.methods.checkpoint import export_checkpoint, file_sha256, weights_sha256


def dthrl_args(argv: list[str]):
    """``argv`` parsed by `dthrl`'s own parser: the options, defaults and checks a user's command gets."""
    from policies.cli import build_parser

    return build_parser(argv).parse_args(argv)


def _study_scene_argv(key: dict) -> list[str]:
    """A long-horizon evaluation key's scenes as `dthrl eval` / `dthrl expert` options: ``episodes``
    scenes from ``base_seed``; a noise grade reads the camera through that sensor, a failure rate
    injects failures of each grasp and placement; a simulator key runs the full waits (``SIMULATOR_WAITS``)."""
    argv = ["--task", key["task"], "--backend", key["backend"], "--num-cubes", str(key["num_cubes"]),
            "--episodes", str(key["episodes"]), "--seed", str(key["base_seed"]), "--state", key.get("state", "camera")]
    if key.get("noise"):
        argv += ["--perception", f"camera_noise_{key['noise']}"]
    if key.get("failure_rate"):
        argv += ["--failure-rate", str(key["failure_rate"])]
    if key.get("early_stop") is False:
        argv += ["--no-early-stop"]
    return argv


def study_eval_argv(checkpoint: str, key: dict) -> list[str]:
    """The `dthrl eval --task rearrange` command of a long-horizon eval key (``long_horizon.eval_piece``): one run."""
    return ["eval", "--checkpoint", checkpoint, *_study_scene_argv(key), "--seeds", "1"]


STUDY_EPISODE_COLUMNS = ("failed_primitives", "injected_failures", "disturbed_steps", "hidden_misplaced")
"""Per-episode outcomes a study eval record keeps beside ``records.EPISODE_COLUMNS``."""


def evaluate_study_piece(checkpoint: str, key: dict, plan: ResultsPlan, progress: bool) -> dict:
    """An eval record's data for a long-horizon eval ``key``: the call `dthrl eval` makes for
    ``study_eval_argv`` (its report, failure keys included), the per-episode outcomes, the weights."""
    from policies.cli.learn import evaluation_reports

    argv = study_eval_argv(checkpoint, key)
    args = dthrl_args(argv)
    start = time.perf_counter()
    (report,) = evaluation_reports(args, lambda: plan.fan_out(args.seeds * args.episodes), progress)
    columns = episode_columns(report.runs)
    for column in STUDY_EPISODE_COLUMNS:
        columns[column] = [getattr(o, column) for run in report.runs for o in run]
    return {"report": report.to_dict(), "episodes": columns, "seconds": time.perf_counter() - start,
            "command": ["dthrl", *argv[:2], "CHECKPOINT", *argv[3:]],
            "checkpoint_sha256": file_sha256(checkpoint), "weights_sha256": weights_sha256(checkpoint)}


def study_train_argv(flags: str, dataset: Optional[str], folder: str, seed: int) -> list[str]:
    """The `dthrl train` command of a long-horizon contender's ``flags`` (``long_horizon.FROZEN``);
    ``dataset`` None: one that reads none (HAC online)."""
    return ["train", *flags.split(), "--seed", str(seed), *(["--dataset", dataset] if dataset else []), "--out", folder]


def train_study_piece(flags: str, dataset: str, folder: str, seed: int, progress: bool) -> dict:
    """Train a contender into ``folder`` the way `dthrl train` does for ``study_train_argv`` (resumed
    from its last checkpoint there); its ``summary.json`` (with the command and the config) returned,
    or that of the same command finished before."""
    argv = study_train_argv(flags, dataset, folder, seed)
    command = ["dthrl", *argv]
    summary_path = os.path.join(folder, "summary.json")
    if os.path.exists(summary_path) and os.path.exists(os.path.join(folder, "ckpt.pt")):
        with open(summary_path) as f:
            summary = json.load(f)
        if summary.get("command") == command:
            return summary
    from policies.cli.common import config_from_args

    args = dthrl_args(argv)
    method = get_method(args.method)
    cfg = config_from_args(method.config_class, args)
    start = time.perf_counter()
    extra = method.train(cfg, folder, dataset, resume=True, progress=progress, evaluate_fn=None, backend=args.backend)
    summary = {**{k: v for k, v in extra.items() if k != "history"}, "method": method.name, "dataset": dataset,
               "command": command, "wall_seconds": time.perf_counter() - start, "config": asdict(cfg)}
    write_json(summary_path, summary)
    return summary


def train_study_alone(flags: str, dataset: str, folder: str, seed: int, threads: int) -> dict:
    """``train_study_piece`` in a process of its own with ``threads`` torch threads (side by side)."""
    import torch

    torch.set_num_threads(threads)
    return train_study_piece(flags, dataset, folder, seed, progress=False)


def collect_study_dataset(key: dict, out: str, progress: bool, processes: Optional[int] = None,
                          demo_dir: Optional[str] = None) -> str:
    """The training dataset ``out`` of a long-horizon dataset ``key`` (``long_horizon.dataset_piece``),
    the camera's estimate as its states (the true state beside them). Symbolic: one collection over
    the sizes in turn (`dthrl collect --task rearrange --backend symbolic`). A simulator: one native
    file per size in ``demo_dir`` (None: OUT/../../demos/long_horizon), named by the key's hash (`dthrl collect --task
    rearrange --backend maniskill`; size k of K takes ``episodes // K`` episodes from seed
    ``seed + k * (episodes // K)``), each kept once whole, then converted together (`dthrl convert
    dataset`); an interrupted size is collected again. The missing sizes are collected ``processes``
    at a time (None: one per core), the largest first."""
    sizes, perception = tuple(key["num_cubes"]), f"camera_noise_{key['noise']}" if key.get("noise") else "camera"
    mix = {"state": "camera", "perception": perception, "failure_rate": key.get("failure_rate", 0.0)}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    if key["backend"] == "symbolic":
        from demos.collect import RearrangeCollectionSpec, collect_rearrange

        collect_rearrange(RearrangeCollectionSpec(episodes=key["episodes"], sizes=sizes, seed=key["seed"], **mix), out,
                          overwrite=True, progress=progress)
        return out
    from demos.convert import to_dataset
    from demos.native import NATIVE_SUFFIX
    from demos.rearrange import RearrangeDemoSpec, collect_rearrange

    per_size, demos, missing = key["episodes"] // len(sizes), [], []
    demo_dir = demo_dir or os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(out))), "demos", "long_horizon")
    for k, n in enumerate(sizes):
        demo = os.path.join(demo_dir, f"{os.path.basename(out)[:-3]}_{key_sha256(key)[:12]}_n{n}{NATIVE_SUFFIX[key['backend']]}")
        if not os.path.exists(demo):
            shutil.rmtree(demo + ".parts", ignore_errors=True)  # an interrupted collection of this size
            os.makedirs(os.path.dirname(demo), exist_ok=True)
            missing.append((RearrangeDemoSpec(num_cubes=n, episodes=per_size, seed=key["seed"] + k * per_size,
                                              backend=key["backend"], **mix), demo))
        demos.append(demo)
    # One process records one size (a collection runs in one process): the sizes side by side, the
    # largest first so the last to start is the shortest; each file is whole once its process ends.
    missing.sort(key=lambda job: -job[0].num_cubes)
    processes = min(len(missing), processes or os.cpu_count() or 1)
    if processes > 1:
        with concurrent.futures.ProcessPoolExecutor(processes, mp_context=worker_context()) as pool:
            for job in [pool.submit(collect_rearrange, spec, demo) for spec, demo in missing]:  # in the order sent
                job.result()
    else:
        for spec, demo in missing:
            collect_rearrange(spec, demo, progress=progress)
    to_dataset(demos, out, overwrite=True)
    return out


def run_study_planner(key: dict, plan: ResultsPlan, progress: bool) -> dict:
    """A planner record's data for a long-horizon planner ``key``: the call `dthrl expert --task
    rearrange` makes (the expert reading the key's state) on its scenes, its report and per-episode outcomes."""
    from policies.cli.common import rearrange_kwargs
    from policies.core.rearrange_expert import run_rearrange_expert

    argv = ["expert", *_study_scene_argv(key)]
    args = dthrl_args(argv)
    report, episodes = run_rearrange_expert(args.num_cubes, args.backend, episodes=args.episodes, seed=args.seed,
                                            progress=progress, workers=plan.fan_out(args.episodes), **rearrange_kwargs(args))
    columns = {c: [getattr(e, c) for e in episodes]
               for c in ("seed", "success", "macro_steps", "optimal_steps", "low_level_steps", "failure", "hidden_misplaced")}
    columns.update(failed_primitives=[len(e.primitive_failures) for e in episodes],
                   injected_failures=[sum(f.endswith(" (injected)") for f in e.primitive_failures) for e in episodes])
    return {"report": report.to_dict(), "episodes": columns, "command": ["dthrl", *argv]}


@dataclass(frozen=True)
class _Run:
    """One training piece to make: where it trains, its record if the store has one, its dataset."""

    setting: Setting
    contender: str
    seed: int
    piece: Piece
    folder: str
    record: Optional[dict]
    dataset: Optional[str]
    """None: a contender that reads no dataset (HAC online acts)."""


@dataclass
class StudyMaker:
    """Makes the pieces of a study the ``store`` lacks (the functions above), each recorded as it
    ends, so a stopped run loses at most the piece in progress: runs (resumed from their last
    checkpoint) in RUNS/train/<name>; the datasets and the runs' weights kept beside the store."""

    store: object
    plan: ResultsPlan
    data_dir: str
    runs_dir: str
    progress: bool = False

    def dataset(self, setting: Setting) -> str:
        """The file of the setting's dataset piece, kept beside the record store (committed with its
        record: a few MB, against hours of collection), collected where missing (recorded once;
        the native files in DATA_DIR/demos)."""
        piece = dataset_piece(setting)
        path = os.path.join(os.path.dirname(os.path.abspath(self.store.root)), "datasets", f"{piece.name}.h5")
        record = self.store.find(piece.kind, piece.name, piece.key)
        if record is None or not os.path.exists(path):  # no record: a file left here may be half written
            self.store.require_missing(piece.kind, piece.name)
            collect_study_dataset(piece.key, path, self.progress, demo_dir=os.path.join(self.data_dir, "demos", "long_horizon"))
            if record is None:
                self.store.write(piece.kind, piece.name, piece.key, dataset_contents(path, file_sha256(path)))
        return path

    def kept_checkpoint(self, setting: Setting, contender: str, seed: int) -> str:
        """Where a training piece's weights are kept beside the record store (``export_checkpoint``: no
        resume states, the same weights): committed with its record, so evaluations on another machine
        run the recorded weights, not a retrained copy."""
        name = train_piece(setting, contender, seed).name
        return os.path.join(os.path.dirname(os.path.abspath(self.store.root)), "checkpoints", f"{name}.pt")

    def checkpoint(self, setting: Setting, contender: str, seed: int) -> str:
        """The kept checkpoint of a training piece, trained where the store or its kept file lacks it."""
        kept = self.kept_checkpoint(setting, contender, seed)
        piece = train_piece(setting, contender, seed)
        if self.store.find(piece.kind, piece.name, piece.key) is None or not os.path.exists(kept):
            self.train([(setting, contender, seed)])
        return kept

    def train(self, runs: list) -> None:
        """Train the (setting, contender, seed) ``runs`` side by side (``plan.train_processes`` at a
        time, the cores' torch threads shared), each resumed from its last checkpoint in
        RUNS/train/<name>, recorded (if new) and kept as it ends; a failure is raised once the rest end."""
        jobs = []
        for setting, contender, seed in runs:
            piece = train_piece(setting, contender, seed)
            self.store.require_missing(piece.kind, piece.name)
            folder = os.path.join(self.runs_dir, "train", piece.name)
            record = self.store.find(piece.kind, piece.name, piece.key)
            if record is None and self.store.rerunning(piece.name):  # from scratch, not resumed at its end
                shutil.rmtree(folder, ignore_errors=True)
            dataset = self.dataset(setting) if piece.key["data"] else None  # HAC online reads none
            jobs.append(_Run(setting, contender, seed, piece, folder, record, dataset))
        processes = max(1, min(self.plan.train_processes, len(jobs)))
        threads = max(1, (os.cpu_count() or 1) // processes)

        def finished(job: _Run, summary: dict) -> None:
            kept = self.kept_checkpoint(job.setting, job.contender, job.seed)
            os.makedirs(os.path.dirname(kept), exist_ok=True)
            export_checkpoint(os.path.join(job.folder, "ckpt.pt"), kept)
            if job.record is None:
                self.store.write(job.piece.kind, job.piece.name, job.piece.key,
                                 trained_record_data({**summary, "side_by_side": processes}, kept,
                                                     file_sha256(job.dataset) if job.dataset else None))
            if self.progress:
                print(f"[long horizon] trained {job.piece.name}", flush=True)

        if processes == 1:  # one run (or one at a time): in this process
            for job in jobs:
                finished(job, train_study_piece(job.piece.key["flags"], job.dataset, job.folder, job.seed, self.progress))
            return
        failures = []
        with concurrent.futures.ProcessPoolExecutor(processes, mp_context=worker_context()) as pool:
            futures = {pool.submit(train_study_alone, job.piece.key["flags"], job.dataset, job.folder, job.seed, threads): job
                       for job in jobs}
            for future in concurrent.futures.as_completed(futures):
                if future.exception() is not None:
                    failures.append(future.exception())
                else:
                    finished(futures[future], future.result())
        if failures:
            raise failures[0]

    def evaluation(self, setting: Setting, contender: str, seed: int, n: int) -> dict:
        """An eval piece's record, evaluated where missing."""
        piece = eval_piece(setting, contender, seed, n)
        record = self.store.find(piece.kind, piece.name, piece.key)
        if record is None:
            self.store.require_missing(piece.kind, piece.name)
            data = evaluate_study_piece(self.checkpoint(setting, contender, seed), piece.key, self.plan, self.progress)
            record = self.store.write(piece.kind, piece.name, piece.key, data)
        return record

    def planner(self, setting: Setting, contender: str, n: int) -> dict:
        """A planner piece's record, run where missing."""
        piece = eval_piece(setting, contender, 0, n)
        record = self.store.find(piece.kind, piece.name, piece.key)
        if record is None:
            self.store.require_missing(piece.kind, piece.name)
            record = self.store.write(piece.kind, piece.name, piece.key, run_study_planner(piece.key, self.plan, self.progress))
        return record

    def make(self, study: tuple) -> None:
        """Every piece of ``study`` this code makes, setting by setting: its dataset, the planners at
        the primary comparisons' sizes (``ZERO_SHOT``: the gap the learners are to close), then the
        offline contenders and after them HAC online (hours of acting per seed; a secondary
        comparison), each group's runs side by side and then their evaluations, then the planners'
        other sizes (``MAKING_MISSING``: the rest)."""
        for s in study:
            if s.own_data and self._lacks(dataset_piece(s)):  # a recorded dataset's file: made only when a run needs it
                self.dataset(s)
            learners = [c for c in s.learners if c in FROZEN and s.own_data]
            planners = [(n, c) for n in sorted(s.sizes) for c in PLANNERS if n in s.sizes_of(c)]
            for n, c in planners:
                if n in ZERO_SHOT:
                    self.planner(s, c, n)
            self._train_and_evaluate(s, [c for c in learners if c not in ONLINE])
            self._train_and_evaluate(s, [c for c in learners if c in ONLINE])
            for n, c in planners:  # the rest (the zero-shot ones served)
                self.planner(s, c, n)

    def _lacks(self, piece: Piece) -> bool:
        return self.store.find(piece.kind, piece.name, piece.key) is None

    def _train_and_evaluate(self, s: Setting, learners: list) -> None:
        """``learners``' missing runs side by side, then their missing evaluations: the zero-shot
        sizes first, seed by seed across the contenders (a stopped study holds whole pairs)."""
        evaluations = sorted(((n, seed, c) for c in learners for seed in range(s.runs_of(c)) for n in s.sizes_of(c)),
                             key=lambda e: (e[0] not in ZERO_SHOT, e[0] not in TRAINING_SIZES, e[1], e[0],
                                            learners.index(e[2])))
        evaluations = [e for e in evaluations if self._lacks(eval_piece(s, e[2], e[1], e[0]))]
        needed = sorted({(c, seed) for _, seed, c in evaluations} | {
            (c, seed) for c in learners for seed in range(s.runs_of(c)) if self._lacks(train_piece(s, c, seed))},
            key=lambda r: (r[1], learners.index(r[0])))
        untrained = [(s, c, seed) for c, seed in needed if self._lacks(train_piece(s, c, seed))
                     or not os.path.exists(self.kept_checkpoint(s, c, seed))]
        if untrained:
            self.train(untrained)
        for n, seed, c in evaluations:
            self.evaluation(s, c, seed, n)


def section_rows(run) -> dict:
    """The section's rows in ``dthrl reproduce`` (``run``: a ``pipeline.SectionRun``): its pieces made
    only when the section is asked for by name (``--sections long-horizon``, not store-only), since
    the study costs tens of CPU hours; a full rebuild lists them."""
    c = run.c
    maker = StudyMaker(c.store, c.plan, c.data_dir, c.runs_dir, c.progress) if "long horizon" in run.named else None
    return study_rows(c.store, maker=maker)
