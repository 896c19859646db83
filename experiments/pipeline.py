"""The reproduce pipeline (``run_reproduce``; its steps: the package docstring): collect the data,
train the runs, evaluate them, run the peer benchmark, then write the figures and RESULTS.md.

Every finished piece leaves a record in the committed store (``policies.experiments.records``,
``results/records``) and is served from it next time, on this machine or a fresh one: a training
run for the same config and dataset spec, an evaluation for the same training record and
settings, the planner for the same episodes. What a missing piece needs is made on demand: a
dataset collected and converted, a checkpoint retrained (files under the ignored runs folder,
which also lets an interrupted run resume). The simulator-facing functions
(``demos.collect.collect``, ``policies.evaluation.runner.evaluate_checkpoint``, each method's
``train``) are looked up at call time, so a test can replace them."""

from __future__ import annotations

import concurrent.futures
import contextlib
import datetime
import json
import multiprocessing
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Optional

from experiments.blocks import result_blocks, rewrite_quotes
from experiments.figures import (
    plot_comparison,
    plot_generalization,
    plot_headroom,
    plot_seeded_curves,
)
from experiments.generalization import generalization_datasets, run_generalization
from experiments.plan import (
    SECTIONS,
    TASK_ORDER,
    DataSpec,
    Headroom,
    ResultsPlan,
    RunSpec,
    demo_path,
    failure_trained_setting,
    headroom_settings,
    run_config,
    setting_named,
    with_base,
)
from experiments.provenance import check as check_provenance
from experiments.provenance import counts as provenance_counts
from experiments.provenance import label_rows
from experiments.report import (
    write_comparison_markdown,
    write_generalization_markdown,
    write_markdown,
)
from experiments.seeded import (
    OURS,
    run_deployment,
    run_hac_online,
    run_headroom_setting,
    run_seeded_comparison,
    run_seeded_curves,
    summarize_contender,
)
from experiments.settings import EvalSetting
from policies.experiments.records import (
    CREATED_FORMAT,
    DEFAULT_ROOT,
    MissingRecord,
    RecordStore,
    episode_columns,
    episode_runs,
    machine_description,
    software_description,
    write_atomically,
)
from policies.methods import get_method
from policies.methods.checkpoint import file_sha256, weights_sha256


def _write_json(path: str, data) -> None:
    """``data`` to ``path`` in one move (never half-written)."""
    write_atomically(path, json.dumps(data, indent=1))


# ---- data ----------------------------------------------------------------------------------------

def _collection(spec: DataSpec, task: str, plan: ResultsPlan, num_cubes: int = 3):
    from demos.collect import CollectionSpec

    return CollectionSpec(task, spec.backend, episodes=plan.demo_episodes, expert_fraction=spec.expert_fraction,
                          noise=spec.noise, seed=0, failure_rate=spec.failure_rate, num_cubes=num_cubes)


def _check_demo_file(path: str, wanted) -> None:
    import h5py

    with h5py.File(path, "r") as f:
        recorded = json.loads(f.attrs["dthrl"]) if "dthrl" in f.attrs else {}
    defaults = asdict(type(wanted)(wanted.task))  # a setting recorded before it existed had its default
    differ = sorted(k for k, v in asdict(wanted).items() if recorded.get(k, defaults[k]) != v)
    if differ:
        raise ValueError(f"{path} was recorded with other settings ({', '.join(differ)}); move it away to collect "
                         "the demonstrations this run needs")


def ensure_dataset(spec: DataSpec, plan: ResultsPlan, data_dir: str, progress: bool,
                   sources: Optional[dict] = None, members: tuple = ()) -> str:
    """The training dataset of ``spec`` (path), collecting and converting only what is missing; a
    subset (``spec.source``) is cut from the dataset ``sources[spec.source]``; a union
    (``spec.union``) converts the demonstrations of its ``members`` (their DataSpecs) together."""
    from demos.convert import to_dataset

    if spec.source:
        from policies.data.subsets import write_subset

        source = (sources or {})[spec.source]
        out = os.path.join(data_dir, "datasets", f"{spec.name}.h5")
        if not os.path.exists(out) or os.path.getmtime(out) < os.path.getmtime(source):
            write_subset(source, out, per_task=spec.per_task, goals=spec.goals)
        return out
    demos = [d for member in (members or (spec,)) for d in _demo_files(member, plan, data_dir, progress)]
    out = os.path.join(data_dir, "datasets", f"{spec.name}.h5")
    if not os.path.exists(out) or os.path.getmtime(out) < max(os.path.getmtime(d) for d in demos):
        to_dataset(demos, out, overwrite=True, layout=spec.layout)
    return out


def _demo_files(spec: DataSpec, plan: ResultsPlan, data_dir: str, progress: bool) -> list[str]:
    """The demonstration files of ``spec`` (both tasks, each size), collecting those that are missing."""
    from demos.collect import collect

    demos = []
    for num_cubes in spec.sizes:
        for task in TASK_ORDER:
            path, wanted = demo_path(spec, task, data_dir, num_cubes), _collection(spec, task, plan, num_cubes)
            if os.path.exists(path):
                _check_demo_file(path, wanted)
            else:
                os.makedirs(os.path.dirname(path), exist_ok=True)
                collect(wanted, out=path, workers=plan.fan_out(), resume=True, progress=progress)
            demos.append(path)
    return demos


# ---- training and evaluation ---------------------------------------------------------------------

def train_run(spec: RunSpec, dataset: Optional[str], plan: ResultsPlan, folder: str, progress: bool) -> dict:
    """Train ``spec`` into ``folder`` (``ckpt.pt``, ``summary.json``), or return the summary of the
    same run finished before."""
    from policies.evaluation.runner import learning_curve_evaluator

    method = get_method(spec.method)
    cfg = run_config(spec, plan)
    summary_path = os.path.join(folder, "summary.json")
    if os.path.exists(summary_path) and os.path.exists(os.path.join(folder, "ckpt.pt")):
        with open(summary_path) as f:
            summary = json.load(f)
        recorded = asdict(method.recorded_config(summary.get("config", {})))  # a setting added since: what it was
        if (recorded == asdict(cfg) and summary["dataset"] == dataset
                and summary.get("train_backend", "") == spec.train_backend):
            return summary  # finished before: keep its figures (and its training time)
    evaluate_fn = learning_curve_evaluator("maniskill", plan.curve_episodes) if spec.curve else None
    start = time.perf_counter()
    try:
        backend = {"backend": spec.train_backend} if spec.train_backend else {}
        extra = method.train(cfg, folder, dataset, resume=True, progress=progress,
                             evaluate_fn=evaluate_fn, **backend)
    finally:
        if evaluate_fn is not None:
            evaluate_fn.close()
    return _write_summary(spec, cfg, dataset, extra, time.perf_counter() - start, folder)


def _train_alone(spec: RunSpec, dataset: Optional[str], plan: ResultsPlan, folder: str, threads: int) -> dict:
    """``train_run`` in a worker process of ``_Collector.train_together`` with ``threads`` torch threads."""
    import torch

    torch.set_num_threads(threads)
    return train_run(spec, dataset, plan, folder, progress=False)


def _acts_in_a_simulator(spec: RunSpec) -> bool:
    """Whether ``spec`` is HAC online trained in a simulator: its actors fill the cores by themselves."""
    return spec.method == "hac_online" and spec.train_backend != "symbolic"


def _write_summary(spec: RunSpec, cfg, dataset: Optional[str], extra: dict, seconds: float, folder: str) -> dict:
    """A finished run's ``summary.json`` in ``folder`` (what ``train_run`` reuses): the method's
    returned figures ``extra``, the spec, the dataset, the config and the wall ``seconds``."""
    extra = dict(extra)
    extra.setdefault("history", [])
    if "seconds" in extra:  # the method's own training time (HAC: without its learning-curve episodes)
        extra["train_seconds"] = extra.pop("seconds")
    summary = {**extra, "name": spec.name, "method": spec.method, "variant": spec.variant, "dataset": dataset,
               "train_backend": spec.train_backend,
               "dataset_backend": spec.backend, "seconds": seconds, "config": asdict(cfg)}
    _write_json(os.path.join(folder, "summary.json"), summary)
    return summary


def _eval_key(plan: ResultsPlan, setting, training_seed: int = 0) -> dict:
    """What an evaluation at ``setting`` (an ``EvalSetting`` or its name) of a run of
    ``training_seed`` asks for: seeds, episodes, first seed (its own scenes), temperature, options."""
    setting = EvalSetting.parse(setting)
    seeds, episodes, base_seed = plan.eval_size(setting, training_seed)
    key = {"episodes": episodes, "seeds": seeds, "base_seed": base_seed}
    key.update({"temperature": setting.temperature} if setting.temperature else {})
    key.update(setting.options())
    return key


def _cached_bench(c: "_Collector") -> Optional[dict]:
    """The peer benchmark on the base dataset (a ``bench`` record); None without the peer."""
    from policies.experiments.model_bench import peer_version, run_model_bench

    key = {"bench": "model", "data": c.dataset_key("maniskill")}
    record = c.store.find("bench", "model_bench", key)
    if record is not None:
        return record["data"]["result"]
    if peer_version() is None or c.store.store_only:  # a speed measurement: nothing to rebuild a report without
        return None
    result = run_model_bench(c.dataset_path("maniskill"), progress=c.progress)
    return c.store.write("bench", "model_bench", key, {"result": result})["data"]["result"]


@dataclass
class _Collector:
    """Trains and evaluates runs for ``run_reproduce``, each piece served from its record in
    ``store`` (``policies.experiments.records``) when there is one, else run and recorded. Datasets
    are made only when a piece that needs one runs (``dataset_path``): a store that holds every
    record rebuilds the reports with no dataset, checkpoint or simulator."""

    plan: ResultsPlan
    runs_dir: str
    data_dir: str
    store: RecordStore
    progress: bool
    data_specs: dict = field(default_factory=dict)
    """Dataset name -> DataSpec of every dataset a piece may need (``add_data``)."""
    datasets: dict = field(default_factory=dict)
    """Dataset name -> its file on this machine, once made or found (``dataset_path``)."""
    trained: dict = field(default_factory=dict)
    evaluations: list = field(default_factory=list)
    train_records: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)
    side_by_side: set = field(default_factory=set)
    """Runs trained side by side in this session (``_side_by_side``): fresh, whatever ``--rerun`` says."""
    pending: list = field(default_factory=list)
    """What a store-only rebuild left out (``unless_missing``): {"section", "item", "missing"} each."""
    dry: bool = False
    """Plan only (``estimate_protocol``): each piece the store lacks is listed in ``planned`` and stood in
    for by a placeholder (no success, no curve), nothing is made."""
    planned: list = field(default_factory=list)
    """The pieces a dry collector would make: {"kind", "name", "group", "units", "section"} each (``cost_group``)."""
    section: str = ""
    """The section of the page being collected (``_run_sections``): each record counts towards the first
    section that reads it (``train_sections``, an evaluation's ``section``), each planned piece too."""
    train_sections: dict = field(default_factory=dict)
    """Run name -> the section that first read its train record."""
    reads: set = field(default_factory=set)
    """(section, run, backend, setting) of every evaluation a section read (``evaluate``)."""
    provenance: dict = field(default_factory=dict)
    """The evaluations per provenance class and the rows whose labels gained tags (``provenance.counts``,
    ``label_rows``), for the Records section."""
    remade: list = field(default_factory=list)
    """What a dry collector's planned pieces read that only a runs folder holds (a recorded dataset's
    file, a recorded run's checkpoint): the pieces a machine without that folder makes first, as
    ``planned`` lists them."""

    def _plan(self, kind: str, name: str, group: str, units: int) -> None:
        """A dry collector's note of a piece the store lacks, in the section being collected."""
        self.planned.append({"kind": kind, "name": name, "group": group, "units": units, "section": self.section})

    def _plan_remade_run(self, run: str) -> None:
        """A dry collector's note that a planned evaluation of recorded run ``run`` needs its checkpoint:
        retrained (and its dataset made) on a machine whose runs folder lacks it; once per run."""
        if run in {piece["name"] for piece in self.remade if piece["kind"] == "train"}:
            return
        if self.train_records[run]["key_sha256"] != PLANNED:
            summary, spec = self.trained[run], self.specs[run]
            self.remade.append({"kind": "train", "name": run, "section": self.section, "units": work_units(spec.method, summary["config"]),
                                "group": cost_group(spec.method, summary["config"], spec.train_backend)})
        if self.specs[run].dataset:
            self._plan_remade_dataset(self.specs[run].dataset)

    def _plan_remade_dataset(self, name: str) -> None:
        """A dry collector's note that a planned piece reads dataset ``name``: made again (its sources
        too) on a machine without its file where the store records it; once per dataset."""
        if name in {piece["name"] for piece in self.remade if piece["kind"] == "dataset"}:
            return
        spec = self.data_specs[name]
        if self.store.find("dataset", name, self.dataset_key(name)) is not None:
            self.remade.append({"kind": "dataset", "name": name, "group": dataset_cost_group(spec),
                                "units": dataset_units(spec, self.plan), "section": self.section})
        for member in ((spec.source,) if spec.source else ()) + tuple(spec.union):
            self._plan_remade_dataset(member)

    @contextlib.contextmanager
    def unless_missing(self, section: str, item: str):
        """Run the block; in a store-only rebuild a piece it needs that the store lacks ends it, and
        the item (a table row, a setting) is listed as pending instead of failing the whole report."""
        try:
            yield
        except MissingRecord as e:
            if not self.store.store_only:
                raise
            self.pending.append({"section": section, "item": item, "missing": e.piece or str(e)})

    def add_data(self, *specs: DataSpec) -> None:
        for spec in specs:
            self.data_specs[spec.name] = spec

    # ---- datasets
    def dataset_key(self, name: str) -> dict:
        """What dataset ``name`` is made of: its spec and the plan's demonstrations per task (a
        subset: its source's key too), not its bytes (another machine's physics gives other bytes:
        the SHA-256 is in the record's data)."""
        spec = self.data_specs[name]
        key = {"spec": spec.key(), "demo_episodes": self.plan.demo_episodes}
        if spec.source:
            key["source"] = self.dataset_key(spec.source)
        if spec.union:
            key["union"] = [self.dataset_key(member) for member in spec.union]
        return key

    def dataset_path(self, name: str) -> str:
        """The file of dataset ``name`` on this machine, collected and converted where missing;
        its record written (or replaced when the file holds other bytes than the record says)."""
        if name not in self.datasets:
            if self.store.store_only or not os.path.exists(os.path.join(self.data_dir, "datasets", f"{name}.h5")):
                self.store.require_missing("dataset", name)  # a store-only rebuild records nothing, not even a file here
            spec = self.data_specs[name]
            sources = {spec.source: self.dataset_path(spec.source)} if spec.source else None
            members = tuple(self.data_specs[member] for member in spec.union)
            path = ensure_dataset(spec, self.plan, self.data_dir, self.progress, sources, members)
            key, sha = self.dataset_key(name), file_sha256(path)
            record = self.store.find("dataset", name, key)
            if record is None or record["data"]["sha256"] != sha:  # another machine's physics: keep the earlier builds
                self.store.write("dataset", name, key, _with_earlier_builds(_dataset_contents(path, sha), record))
            self.datasets[name] = path
        return self.datasets[name]

    def dataset_summary(self, name: str) -> dict:
        """What dataset ``name`` was made with and what it holds, from its record (made if missing)."""
        spec = self.data_specs[name]
        record = self.store.find("dataset", name, self.dataset_key(name))
        if record is None and self.dry:
            self._plan("dataset", name, dataset_cost_group(spec), dataset_units(spec, self.plan))
            record = {"data": {"sha256": "", "episodes": 0, "macro_steps": 0, "expert_share": 0.0, "success_rate": 0.0}}
        if record is None:
            self.dataset_path(name)
            record = self.store.find("dataset", name, self.dataset_key(name))
        return {"path": self.datasets.get(name, os.path.join(self.data_dir, "datasets", f"{name}.h5")),
                "backend": spec.backend, "expert_fraction": spec.expert_fraction, "noise": spec.noise,
                "failure_rate": spec.failure_rate, "source": spec.source, "per_task": spec.per_task,
                "goals": spec.goals, **record["data"]}

    # ---- training
    def _train_key(self, spec: RunSpec) -> dict:
        return {"run": spec.name, "method": spec.method, "config": asdict(run_config(spec, self.plan)),
                "train_backend": spec.train_backend, "data": self.dataset_key(spec.dataset) if spec.dataset else None}

    def _folder(self, run: str) -> str:
        return os.path.join(self.runs_dir, "train", run)

    def _checkpoint_file(self, run: str) -> str:
        """Where trained run ``run``'s checkpoint lives on this machine (present or not)."""
        return os.path.join(self._folder(run), "ckpt.pt")

    def _run_training(self, spec: RunSpec) -> tuple[dict, str]:
        """Train ``spec`` (or take its finished run in the runs folder): (summary, checkpoint file)."""
        dataset = self.dataset_path(spec.dataset) if spec.dataset else None
        summary = train_run(spec, dataset, self.plan, self._folder(spec.name), self.progress)
        return summary, self._checkpoint_file(spec.name)

    def _find_train(self, spec: RunSpec) -> Optional[dict]:
        """The train record of ``spec``, None when the store holds none (or ``--rerun`` names it)."""
        method = get_method(spec.method)

        def same(recorded: dict, wanted: dict) -> bool:  # a setting added since reads as its default
            return {**recorded, "config": asdict(method.recorded_config(recorded["config"]))} == wanted

        return self.store.find("train", spec.name, self._train_key(spec), same)

    def train(self, spec: RunSpec) -> dict:
        """The training summary of ``spec``: from its record, else trained and recorded."""
        if spec.name in self.trained:
            return self.trained[spec.name]
        key, record = self._train_key(spec), self._find_train(spec)
        if record is None and self.dry:
            record = self._placeholder_train(spec, key)
        if record is None:
            self.store.require_missing("train", spec.name)
            if self.store.rerunning(spec.name) and spec.name not in self.side_by_side:  # from scratch: a finished
                # run would be resumed at its end (one just trained side by side for this rerun is kept)
                shutil.rmtree(self._folder(spec.name), ignore_errors=True)
            summary, checkpoint = self._run_training(spec)
            record = self.store.write("train", spec.name, key, {
                "summary": summary, "checkpoint_sha256": file_sha256(checkpoint), "weights_sha256": weights_sha256(checkpoint),
                "dataset_sha256": self.dataset_summary(spec.dataset)["sha256"] if spec.dataset else None})
        self.specs[spec.name], self.train_records[spec.name] = spec, record
        self.train_sections.setdefault(spec.name, self.section)
        self.trained[spec.name] = record["data"]["summary"]
        return self.trained[spec.name]

    def _placeholder_train(self, spec: RunSpec, key: dict) -> dict:
        """A dry collector's stand-in for the train record of ``spec`` (listed in ``planned``)."""
        cfg = asdict(run_config(spec, self.plan))
        self._plan("train", spec.name, cost_group(spec.method, cfg, spec.train_backend), work_units(spec.method, cfg))
        if spec.dataset:
            self._plan_remade_dataset(spec.dataset)
        summary = {"name": spec.name, "method": spec.method, "variant": spec.variant, "config": cfg, "history": [],
                   "steps": work_units(spec.method, cfg), "env_steps": cfg.get("env_steps", 0), "seconds": 0.0,
                   "train_backend": spec.train_backend, "dataset_backend": spec.backend, "dataset": None,
                   "control_steps": 0, "episodes": 0, "train_success_rate": 0.0}
        return {"key": key, "key_sha256": PLANNED, "data": {"summary": summary, "checkpoint_sha256": None}}

    def train_and_evaluate(self, specs: list[RunSpec], cells) -> list[dict]:
        """``train_together(specs)``, each run evaluated at ``cells`` as soon as its checkpoint is
        ready, not after the last seed's: a session that ends mid-row loses no finished run's
        evaluations (its checkpoint lives only in this machine's runs folder). ``cells``: (backend,
        setting) pairs (both tasks) or (backend, setting, tasks) triples, the same for every run, or
        a function of a run's name giving its own. A recorded run whose checkpoint this machine lacks
        is retrained after the others, side by side (``checkpoints_for``), likewise evaluated as each
        retraining ends. A store-only rebuild only reads the train records (the caller's evaluations
        then say what is missing)."""
        cells_of = cells if callable(cells) else (lambda run: cells)
        if self.store.store_only:
            return self.train_together(specs)

        def evaluate(spec: RunSpec) -> None:
            for backend, setting, *tasks in cells_of(spec.name):
                self.evaluate(spec.name, backend, setting, *tasks)

        retrained = {spec.name for spec in specs if not os.path.exists(self._checkpoint_file(spec.name))
                     and (spec.name in self.trained or self._find_train(spec) is not None)}  # by checkpoints_for
        summaries = self.train_together(specs, finished=lambda spec: spec.name in retrained or evaluate(spec))
        self.checkpoints_for([spec.name for spec in specs], cells, finished=evaluate)
        for spec in specs:
            evaluate(spec)
        return summaries

    def train_together(self, specs: list[RunSpec], finished: Optional[Callable[[RunSpec], object]] = None) -> list[dict]:
        """The training summaries of ``specs`` (in order): those with neither a record nor a finished
        run folder trained side by side, each a lone run in a process of its own with an equal share
        of the cores (``plan.train_processes`` at a time: 1.56x the throughput of one after the other
        for the fixed MTGC-DT on 2 cores, where batching the seeds as one model gave 0.9-1.4x:
        docs/mtgc_dt.md), then each recorded as ``train`` records it. HAC online trained in a
        simulator runs alone (its actors are simulator processes already); trained in the symbolic
        backend its actors cost next to nothing and its learner is one more small torch run.
        ``finished(spec)``: called as each run's record is read or written."""
        def recorded(spec: RunSpec) -> dict:
            summary = self.train(spec)
            if finished is not None:
                finished(spec)
            return summary

        left = [s for s in specs if s.name not in self.trained and not _acts_in_a_simulator(s)
                and self._find_train(s) is None and not os.path.exists(os.path.join(self._folder(s.name), "summary.json"))]
        if min(self.plan.train_processes, len(left)) >= 2 and not self.dry:
            self.store.require_missing("train", left[0].name)
            for s in left:
                if self.store.rerunning(s.name):  # from scratch, like train's rerun
                    shutil.rmtree(self._folder(s.name), ignore_errors=True)
        self._side_by_side(left, finished=recorded)  # each recorded as it finishes: a stop loses no finished run
        return [recorded(spec) for spec in specs]

    def _side_by_side(self, specs: list[RunSpec], finished: Optional[Callable[[RunSpec], object]] = None) -> None:
        """Train ``specs`` into their folders, ``plan.train_processes`` lone runs at a time with an equal
        share of the cores' torch threads (nothing with fewer than 2 processes or runs: ``train`` and
        ``checkpoint`` train one then), calling ``finished(spec)`` as each run ends, while the others
        go on."""
        processes = min(self.plan.train_processes, len(specs))
        if processes < 2 or self.dry:
            return
        datasets = {s.dataset: self.dataset_path(s.dataset) for s in specs if s.dataset}
        threads = max(1, (os.cpu_count() or 1) // processes)
        if self.progress:
            print(f"[reproduce] training {len(specs)} runs side by side, {processes} at a time, {threads} torch "
                  f"thread{'s' if threads > 1 else ''} each: {', '.join(s.name for s in specs)}", flush=True)
        with concurrent.futures.ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
            jobs = {pool.submit(_train_alone, s, datasets.get(s.dataset), self.plan, self._folder(s.name), threads): s
                    for s in specs}
            failures = []
            for job in concurrent.futures.as_completed(jobs):
                if job.exception() is not None:  # raised once the others have finished and been recorded
                    failures.append(job.exception())
                    continue
                spec = jobs[job]  # what its wall time was shared with (the compute estimate divides by it)
                self.side_by_side.add(spec.name)
                path = os.path.join(self._folder(spec.name), "summary.json")
                with open(path) as f:
                    summary = json.load(f)
                _write_json(path, {**summary, "side_by_side": processes})
                if finished is not None:
                    finished(spec)
        if failures:
            raise failures[0]

    def checkpoints_for(self, runs: list[str], settings: list[tuple],
                        finished: Optional[Callable[[RunSpec], object]] = None) -> None:
        """Retrain, side by side, the checkpoints of ``runs`` (recorded trained runs) that this machine
        lacks and that an evaluation at one of ``settings`` ((backend, setting) pairs, both tasks, or
        (backend, setting, tasks) triples; or a function of a run's name giving its own) not recorded
        yet needs; ``checkpoint`` would retrain them one at a time. ``finished(spec)``: called as each
        retraining ends."""
        settings_of = settings if callable(settings) else (lambda run: settings)

        def cells(run: str) -> list[tuple]:
            return [(entry[0], entry[1], task) for entry in settings_of(run)
                    for task in (entry[2] if len(entry) > 2 else TASK_ORDER)]

        missing = [run for run in runs if not os.path.exists(self._checkpoint_file(run))
                   and not _acts_in_a_simulator(self.specs[run])  # its actors fill the cores: retrained alone
                   and any(self.store.find("eval", *self._eval_name_key(run, backend, task, setting)) is None
                           for backend, setting, task in cells(run))]
        if missing and not self.dry:
            self.store.require_missing("checkpoint of the train", missing[0])
            self._side_by_side([self.specs[run] for run in missing], finished)

    def checkpoint(self, run: str) -> str:
        """The checkpoint file of trained run ``run`` on this machine, retrained alone (the same
        config, dataset spec and seed: statistically the same weights; bitwise only for a lone run
        retrained on the same machine, not for one first trained batched) when the runs folder
        does not hold it."""
        path = self._checkpoint_file(run)
        if not os.path.exists(path):
            self.store.require_missing("checkpoint of the train", run)
            self._run_training(self.specs[run])
        return path

    # ---- evaluation
    def evaluate(self, run: str, backend: str, setting, tasks: tuple = TASK_ORDER) -> list[dict]:
        """The reports of ``run`` in ``backend`` at ``setting`` (an ``EvalSetting`` or its name) on
        ``tasks`` (default both), each rebuilt from its record's per-episode outcomes (evaluated and
        recorded where missing)."""
        from policies.evaluation.metrics import summarize_runs

        setting = EvalSetting.parse(setting).name  # results and record names hold the name
        self.reads.add((self.section, run, backend, setting))  # which section reads which cell: provenance.label_rows
        reports = []
        for task in tasks:
            done = next((e for e in self.evaluations if (e["run"], e["backend"], e["task"], e["setting"]) ==
                         (run, backend, task, setting)), None)
            if done is None:
                record = self._eval_record(run, backend, task, setting)
                data = record["data"]
                report = summarize_runs(task, backend, episode_runs(data["episodes"]), data["seconds"]).to_dict()
                done = {"run": run, "backend": backend, "task": task, "setting": setting, "key": record["key"],
                        "report": report, "seconds": data["seconds"], "span": record_span(record, data["seconds"]),
                        "retrained": other_weights(data, self.train_records[run]["data"]), "section": self.section,
                        **{k: data[k] for k in ("checkpoint_sha256", "weights_sha256") if k in data}}  # provenance.check
                self.evaluations.append(done)
            reports.append(done["report"])
        return reports

    def _eval_name_key(self, run: str, backend: str, task: str, setting: str) -> tuple[str, dict]:
        """The record name and key of trained run ``run``'s evaluation on ``task`` in ``backend`` at ``setting``."""
        training_seed = self.trained[run]["config"].get("seed", 0)
        setting = EvalSetting.parse(setting).name
        key = {"run": run, "train": self.train_records[run]["key_sha256"], "backend": backend, "task": task,
               **_eval_key(self.plan, setting, training_seed)}
        return f"{run}__{backend}__{task}__{setting}", key

    def _eval_record(self, run: str, backend: str, task: str, setting: str) -> dict:
        from policies.evaluation.runner import evaluate_checkpoint

        name, key = self._eval_name_key(run, backend, task, setting)
        training_seed = self.trained[run]["config"].get("seed", 0)
        record = self.store.find("eval", name, key)
        if record is not None:
            return record
        seeds, episodes, base_seed = self.plan.eval_size(setting, training_seed)
        if self.dry:
            self._plan("eval", name, eval_cost_group(key), seeds * episodes)
            self._plan_remade_run(run)
            return {"key": key, "data": {"episodes": _failed_episodes(seeds, episodes), "seconds": 0.0,
                                         "checkpoint_sha256": None}}
        self.store.require_missing("eval", name)
        typed = EvalSetting.parse(setting)
        checkpoint = self.checkpoint(run)
        start = time.perf_counter()
        report = evaluate_checkpoint(checkpoint, task, backend, episodes=episodes, seeds=seeds, base_seed=base_seed,
                                     workers=self.plan.fan_out(seeds * episodes), progress=self.progress,
                                     temperature=typed.temperature, goals=typed.goals,
                                     controller_kwargs=typed.controller_kwargs(),
                                     skip_refused=typed.decoding == "skip_refused")
        return self.store.write("eval", name, key, {"episodes": episode_columns(report.runs),
                                                    "seconds": time.perf_counter() - start,
                                                    "checkpoint_sha256": file_sha256(checkpoint),
                                                    "weights_sha256": weights_sha256(checkpoint)})

    def planner(self, task: str, setting) -> dict:
        """The planner (BFS expert) in ManiSkill on ``setting``'s evaluation episodes of training
        seed 0 (run k, episode i: seed base + 1000 k + i), its report as a dict (recorded)."""
        from policies.core.expert import run_expert
        from policies.evaluation.runner import episode_seeds

        typed = EvalSetting.parse(setting)
        setting = typed.name
        count, episodes, base = self.plan.eval_size(typed)
        key = {"task": task, "backend": "maniskill", "seeds": count, "episodes": episodes, "base_seed": base,
               **typed.options()}
        name = f"planner__maniskill__{task}__{setting}"
        record = self.store.find("planner", name, key)
        if record is None and self.dry:
            self._plan("planner", name, "evaluate maniskill", count * episodes)
            return {"success_rate": 0.0, "mean_macro_steps": None, "episodes": count * episodes}
        if record is None:
            self.store.require_missing("planner", name)
            seeds = [s for run in episode_seeds(task, count, episodes, base, typed.goals) for s in run]
            report, episodes_run = run_expert(task, "maniskill", seeds=seeds, progress=self.progress,
                                              workers=self.plan.fan_out(len(seeds)), **typed.controller_kwargs())
            columns = {c: [getattr(e, c) for e in episodes_run]
                       for c in ("seed", "success", "macro_steps", "optimal_steps", "low_level_steps", "failure")}
            record = self.store.write("planner", name, key, {"report": report.to_dict(), "episodes": columns})
        return record["data"]["report"]


PLANNED = "planned"
"""The key hash of a dry collector's placeholder train record."""


def cost_group(method: str, config: dict, train_backend: str = "") -> str:
    """Which kind of training run a config is, for the compute estimate: runs of one group cost about
    the same per ``work_units`` (the object model's steps cost more; a learning curve adds its
    simulator episodes; HAC online's macro steps cost what its simulator does)."""
    if method == "hac_online":
        return f"train hac_online in {train_backend or 'maniskill'}"
    kind = "objects" if config.get("architecture") == "objects" else ""
    curve = " with a learning curve" if config.get("eval_every") else ""
    return f"train {method}{' ' + kind if kind else ''}{curve}"


def own_seconds(summary: dict) -> float:
    """A training run's wall seconds as its share of the cores: divided by the runs it trained side
    by side with (``side_by_side``; a batched seed's ``seconds`` is its share already)."""
    return summary.get("seconds", 0.0) / summary.get("side_by_side", 1)


def work_units(method: str, config: dict) -> int:
    """A training run's size: HAC online's environment macro steps, HAC offline's updates, else steps."""
    return int(config.get("env_steps" if method == "hac_online" else "updates" if method == "hac_offline" else "steps", 0))


def _failed_episodes(seeds: int, episodes: int) -> dict:
    """A dry collector's stand-in for an evaluation's per-episode columns: every episode failed."""
    n = seeds * episodes
    return {"run": [k for k in range(seeds) for _ in range(episodes)], "seed": [0] * n, "success": [False] * n,
            "macro_steps": [0] * n, "optimal_steps": [None] * n, "control_steps": [0] * n, "inapplicable_steps": [0] * n,
            "failure": ["step_limit"] * n}


def _with_earlier_builds(contents: dict, record: Optional[dict]) -> dict:
    """A dataset record's data for a new build (``contents``: ``_dataset_contents``), keeping in
    ``earlier`` the builds of ``record`` (the record it replaces, whose file held other bytes; None:
    the first build): each one's SHA-256, what it held, and the machine, date and commit that made it."""
    if record is None:
        return {**contents, "earlier": []}
    data, made = record["data"], record["provenance"]
    last = {**{k: v for k, v in data.items() if k != "earlier"},
            **{k: made[k] for k in ("cpu", "cores", "created", "commit")}}
    return {**contents, "earlier": data.get("earlier", []) + [last]}


def _dataset_contents(path: str, sha: str) -> dict:
    """A dataset record's data: what the file at ``path`` (SHA-256 ``sha``) holds."""
    from policies.data.dataset import load_dataset

    d = load_dataset(path)
    return {"sha256": sha, "episodes": len(d), "macro_steps": int(d.length.sum()),
            "expert_share": float((d.quality == 0).mean()), "success_rate": float(d.success.mean())}


def _run_headroom(c: _Collector, plan: ResultsPlan, seeded: dict) -> dict:
    """Every setting with headroom of ``plan`` (its dataset added to ``c``), keyed by setting."""
    headroom = {}
    failing = failure_trained_setting(plan)
    if failing is not None:
        c.add_data(failing.data, with_base(failing))
    for setting in headroom_settings(plan):
        c.add_data(setting.data)
        headroom[setting.key] = run_headroom_setting(c, plan, seeded, setting, failing)
    return headroom


def _deployment_setting(plan: ResultsPlan) -> Optional[Headroom]:
    """The failing-primitives setting the shipped default is chosen for (None: no deployment section)."""
    return setting_named(plan, plan.deployment)


def _run_deployment(c: _Collector, plan: ResultsPlan, seeded: dict) -> dict:
    """The deployment section (``seeded.run_deployment``), its dataset added to ``c``; {} without one."""
    setting = _deployment_setting(plan)
    if setting is None:
        return {}
    c.add_data(setting.data, with_base(setting))
    return run_deployment(c, plan, seeded, setting)


def _run_generalization(c: _Collector, plan: ResultsPlan, seeded: dict, robosuite: bool) -> dict:
    """The generalization section (its mixtures added to ``c``)."""
    c.add_data(*generalization_datasets(plan))
    return run_generalization(c, plan, seeded, robosuite)


def _collector(plan: ResultsPlan, runs_dir: str, records: str, rerun: tuple, progress: bool,
               store_only: bool = False) -> _Collector:
    """A collector over the record store ``records`` with the plan's datasets (nothing made yet)."""
    store = RecordStore(records, tuple(rerun), store_only)
    c = _Collector(plan, runs_dir, plan.data_dir or runs_dir, store, progress)
    c.add_data(DataSpec("maniskill", "maniskill"))
    return c


def _header(plan: ResultsPlan, c: _Collector, names: list[str], started: float, command: str) -> dict:
    """The keys every result JSON starts with: when, the command, this machine, the plan, the
    datasets ``names`` (from their records), the runs and evaluations, the records behind them."""
    return {"generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "command": command,
            "machine": machine_description(), "software": software_description(), "plan": asdict(plan),
            "datasets": _dataset_summaries(c, names), "runs": c.trained,
            "evaluations": c.evaluations, "records": _records_used(c), "seconds": time.perf_counter() - started,
            "runs_dir": c.runs_dir}


def _dataset_summaries(c: _Collector, names: list[str]) -> dict:
    """Dataset name -> ``dataset_summary`` for ``names`` (once each); a store-only rebuild leaves out
    those it holds no record of."""
    out = {}
    for name in dict.fromkeys(names):
        with c.unless_missing("datasets", name):
            out[name] = c.dataset_summary(name)
    return out


def other_weights(evaluated: dict, trained: dict) -> bool:
    """Whether an evaluation record's data ``evaluated`` ran other weights than its training
    record's ``trained`` holds: their weights' hashes differ, or (a record from before weights
    were hashed) their checkpoint files' do, which a checkpoint of the same weights whose config
    gained a field also does."""
    if "weights_sha256" in evaluated and "weights_sha256" in trained:
        return evaluated["weights_sha256"] != trained["weights_sha256"]
    return evaluated["checkpoint_sha256"] != trained["checkpoint_sha256"]


def record_span(record: dict, seconds: float) -> Optional[tuple[str, float, float]]:
    """When a record's piece ran: (its machine, start, end in POSIX seconds), from the time the record
    was written and the piece's ``seconds`` of wall time; None for a placeholder without provenance."""
    p = record.get("provenance")
    if not p:
        return None
    end = datetime.datetime.strptime(p["created"], CREATED_FORMAT).replace(tzinfo=datetime.timezone.utc).timestamp()
    return f"{p['cores']} cores, {p['cpu']}", end - seconds, end


def wall_seconds(spans: list) -> float:
    """The wall time the ``spans`` (``record_span``) cover on their machines: pieces that ran at the same
    time (side by side, or in two jobs) counted once."""
    total, by_machine = 0.0, {}
    for machine, start, end in spans:
        by_machine.setdefault(machine, []).append((start, end))
    for intervals in by_machine.values():
        covered_to = None
        for start, end in sorted(intervals):
            if covered_to is None or start > covered_to:
                total += end - start
                covered_to = end
            elif end > covered_to:
                total += end - covered_to
                covered_to = end
    return total


def _records_used(c: _Collector) -> dict:
    """Which machines and commits made the training runs and evaluations these results read, the
    compute they took (summed over pieces, and as the machines' wall time), and how many evaluations
    ran a checkpoint retrained since its record."""
    out: dict = {"store": c.store.root, "machines": {}, "commits": {}, "train_seconds": 0.0, "eval_seconds": 0.0,
                 "retrained": sum(e.get("retrained", False) for e in c.evaluations), "provenance": c.provenance}
    sections: dict = {}  # per section: its pieces' seconds and spans, each piece in the first section that read it

    def of(section: str) -> dict:
        return sections.setdefault(section or "other", {"train_seconds": 0.0, "eval_seconds": 0.0, "spans": []})

    for e in c.evaluations:
        of(e.get("section", ""))["eval_seconds"] += e["seconds"]
        of(e.get("section", ""))["spans"] += [e["span"]] if e.get("span") else []
    for name, record in c.train_records.items():
        if record["key_sha256"] == PLANNED:
            continue
        p = record["provenance"]
        machine = f"{p['cores']} cores, {p['cpu']}"
        out["machines"][machine] = out["machines"].get(machine, 0) + 1
        out["commits"][p["commit"]] = out["commits"].get(p["commit"], 0) + 1
        section = of(c.train_sections.get(name, ""))
        section["train_seconds"] += own_seconds(record["data"]["summary"])
        section["spans"].append(record_span(record, record["data"]["summary"].get("seconds", 0.0)))
    out["train_seconds"] = sum(s["train_seconds"] for s in sections.values())
    out["eval_seconds"] = sum(s["eval_seconds"] for s in sections.values())
    out["wall_seconds"] = wall_seconds([span for s in sections.values() for span in s["spans"]])
    out["sections"] = {name: {"train_seconds": s["train_seconds"], "eval_seconds": s["eval_seconds"],
                              "wall_seconds": wall_seconds(s.pop("spans"))} for name, s in sections.items()}
    return out


# ---- the whole run -------------------------------------------------------------------------------

def run_reproduce(
    out: str = "docs/RESULTS.md",
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    robosuite: bool = True,
    bench: bool = True,
    progress: bool = True,
    records: str = DEFAULT_ROOT,
    rerun: tuple = (),
    store_only: bool = False,
    quote_in: tuple = (),
) -> dict:
    """Every step of the package docstring (``experiments``), each piece served
    from the record store ``records`` where it holds one (``rerun``: name patterns to run again;
    ``store_only``: make nothing, list what the store lacks as pending); returns the collected
    figures (also in ``runs_dir/results.json``). ``quote_in``: Markdown files whose quoted result
    blocks (``blocks``) are rewritten from this run's."""
    plan = plan or ResultsPlan()
    started = time.perf_counter()
    os.makedirs(runs_dir, exist_ok=True)
    c = _collector(plan, runs_dir, records, rerun, progress, store_only)
    sections = _run_sections(c, plan, robosuite)
    tags = check_provenance(c.evaluations, c.train_records, c.store.root)  # fails in one line where they do not match
    c.provenance = {"counts": provenance_counts(c.evaluations, c.train_records), "rows": label_rows(sections, tags, c.reads)}
    bench_result = _cached_bench(c) if bench else None
    results = {**_header(plan, c, _protocol_datasets(plan), started, "dthrl reproduce"), "model_bench": bench_result,
               **sections, "pending": c.pending,
               "estimate": estimate_protocol(plan, records, robosuite) if c.pending or not store_only else None}
    _write_json(os.path.join(runs_dir, "results.json"), results)
    figures_dir = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    figures = {
        "seeded_curves": plot_seeded_curves(results, os.path.join(figures_dir, "seeded_curves.png")),
        "comparison": plot_comparison(results, os.path.join(figures_dir, "comparison.png")),
        "headroom": plot_headroom(results, os.path.join(figures_dir, "headroom.png")),
        "generalization": plot_generalization(results, os.path.join(figures_dir, "generalization.png")),
    }
    write_markdown(results, out, figures)
    for path in quote_in:
        rewrite_quotes(path, result_blocks(results))
    return results


def _run_sections(c: _Collector, plan: ResultsPlan, robosuite: bool) -> dict:
    """Every section of the protocol with ``c``, in the order of ``SECTIONS`` (the package
    docstring's), each piece counted towards the section collecting it (``c.section``)."""
    out: dict = {}
    collect = {  # section -> (its key in the results, what collects it); each after those it reads
        # 1-2. the main comparison: every contender tuned alike, trained with several seeds, fresh evaluation seeds
        "main comparison": ("seeded", lambda: run_seeded_comparison(c, plan, c.progress)),
        "learning curves": ("curves", lambda: run_seeded_curves(c, plan, out["seeded"])),
        "across simulators": ("cross_simulator", lambda: run_cross_simulator(c, plan, out["seeded"]) if robosuite else {}),
        # 3. the settings with headroom: the chosen candidates on each setting's data; 4. generalization
        "settings with headroom": ("headroom", lambda: _run_headroom(c, plan, out["seeded"])),
        "deployment": ("deployment", lambda: _run_deployment(c, plan, out["seeded"])),  # which configuration to ship
        "generalization": ("generalization", lambda: _run_generalization(c, plan, out["seeded"], robosuite)),
        "HAC online": ("seeded", lambda: run_hac_online(c, plan, out["seeded"])),  # its rows join the main comparison's
        "datasets": (None, None),  # the datasets' summaries, read after the sections
    }
    assert list(collect) == list(SECTIONS), "pipeline._run_sections and plan.SECTIONS name other sections"
    for section, (key, run) in collect.items():
        c.section = section
        if run is not None:
            out[key] = run()
    return out


def _setting_datasets(plan: ResultsPlan) -> list[str]:
    """The datasets of the settings with headroom and of the deployment section, each once."""
    deployment = _deployment_setting(plan)
    names = [h.data.name for h in headroom_settings(plan)]
    names += [deployment.data.name, with_base(deployment).name] if deployment is not None else []
    failing = failure_trained_setting(plan)
    names += [failing.data.name, with_base(failing).name] if failing is not None else []
    return list(dict.fromkeys(names))


def _protocol_datasets(plan: ResultsPlan) -> list[str]:
    return ["maniskill"] + _setting_datasets(plan) + [s.name for s in generalization_datasets(plan)]


def dataset_units(spec, plan: ResultsPlan) -> int:
    """The simulator episodes that make dataset ``spec`` (a ``DataSpec``): the plan's demonstrations
    per task and size, collected for both tasks; none for a subset or union cut from others' files."""
    return 0 if spec.source or spec.union else plan.demo_episodes * len(TASK_ORDER) * len(spec.sizes)


def dataset_cost_group(spec) -> str:
    """The kind of piece that makes dataset ``spec`` (a ``DataSpec``), as the compute estimate prices it:
    a subset or a union of other datasets is cut from their files and simulates nothing."""
    return "derive from recorded datasets" if spec.source or spec.union else f"collect {spec.backend}"


def eval_cost_group(key: dict) -> str:
    """The kind of an evaluation with record key ``key``, as the compute estimate prices it: per
    backend, and apart where the primitives read rendered cameras (about twice a state episode's
    cost in ManiSkill)."""
    cameras = key.get("perception", "state") != "state"
    return f"evaluate {key['backend']}" + (" with camera perception" if cameras else "")


def recorded_costs(store: RecordStore) -> dict[str, dict]:
    """Per kind of piece (``cost_group``; evaluations: ``eval_cost_group``): the seconds and work units its
    records took (training: the run's own share of the cores, ``side_by_side``), and their ratio."""
    totals: dict[str, list] = {}
    for record in store.records("train"):
        summary = record["data"]["summary"]
        method, cfg = summary.get("method", "mtgc_dt"), summary["config"]
        entry = totals.setdefault(cost_group(method, cfg, summary.get("train_backend", "")), [0.0, 0])
        entry[0] += own_seconds(summary)
        entry[1] += work_units(method, cfg)
    for record in store.records("eval"):
        entry = totals.setdefault(eval_cost_group(record["key"]), [0.0, 0])
        entry[0] += record["data"]["seconds"]
        entry[1] += len(record["data"]["episodes"]["success"])
    return {group: {"seconds": sec, "units": units, "seconds_per_unit": sec / units if units else None}
            for group, (sec, units) in sorted(totals.items())}


def estimate_protocol(plan: Optional[ResultsPlan] = None, records: str = DEFAULT_ROOT, robosuite: bool = True) -> dict:
    """What the protocol still needs beyond the store ``records``: its control flow run with a dry
    collector (each missing piece listed, nothing made), each piece priced at the recorded cost per
    unit of its kind on the store's machines (``eval_cost_group``; a demonstration episode at an
    evaluation episode's cost). Returns per kind its pieces, units and estimated seconds (None: no
    record of that kind yet), the total of the priced ones and the kinds left unpriced."""
    import tempfile

    plan = plan or ResultsPlan()
    with tempfile.TemporaryDirectory() as scratch:
        c = _collector(plan, scratch, records, (), False)
        c.dry = True
        _run_sections(c, plan, robosuite)
        _dataset_summaries(c, _protocol_datasets(plan))
    costs = recorded_costs(c.store)
    groups, sections = _priced(c.planned, costs)
    remade, _ = _priced(c.remade, costs)
    return {"groups": groups, "sections": sections, "seconds": sum(g["seconds"] or 0.0 for g in groups.values()),
            "unpriced": sorted(group for group, g in groups.items() if g["seconds"] is None and g["units"]),
            "remade": remade, "recorded": costs}


def _priced(pieces: list[dict], costs: dict) -> tuple[dict, dict]:
    """``pieces`` (a dry collector's ``planned`` or ``remade``) priced at the recorded ``costs`` per
    unit of their kind: per kind and per section, {"pieces", "units" and "names" (kinds only),
    "seconds" (a kind: None when not priced yet), "unpriced" (sections only)}."""
    groups: dict[str, dict] = {}
    sections: dict[str, dict] = {}
    for piece in pieces:
        priced = costs.get(piece["group"].replace("collect ", "evaluate "), {}).get("seconds_per_unit")
        seconds = 0.0 if not piece["units"] else None if priced is None else priced * piece["units"]
        group = groups.setdefault(piece["group"], {"pieces": 0, "units": 0, "seconds": 0.0, "names": []})
        group["pieces"] += 1
        group["names"].append(piece["name"])
        group["units"] += piece["units"]
        group["seconds"] = None if seconds is None or group["seconds"] is None else group["seconds"] + seconds
        section = sections.setdefault(piece["section"] or "other", {"pieces": 0, "seconds": 0.0, "unpriced": 0})
        section["pieces"] += 1
        section["seconds"] += seconds or 0.0
        section["unpriced"] += seconds is None
    return groups, sections


def run_cross_simulator(c: _Collector, plan: ResultsPlan, seeded: dict) -> dict:
    """The main comparison's ``goal_pel`` training seeds (ManiSkill data) evaluated greedy in
    robosuite on the same fresh scenes: per task ``summarize_task`` over training seeds, paired
    with their ManiSkill evaluation (the same checkpoints)."""
    names = seeded["runs"].get(OURS)
    if not names:
        return {}
    out: dict = {}
    with c.unless_missing("across simulators", OURS):
        c.checkpoints_for(names, [("robosuite", "seeded")])  # those this machine lacks, side by side
        reports = [c.evaluate(name, "robosuite", "seeded") for name in names]
        out = {"runs": names, "summary": summarize_contender(reports)}
    return out


def run_comparison(
    out: str,
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    contenders: Optional[list[str]] = None,
    progress: bool = True,
    command: str = "dthrl compare",
    hac_online: bool = False,
    records: str = DEFAULT_ROOT,
    rerun: tuple = (),
    store_only: bool = False,
) -> dict:
    """The main comparison (``seeded``) of ``contenders`` (None: all) and the settings with
    headroom ``plan.headroom``, nothing else of reproduce: the same recorded pieces (a later
    ``dthrl reproduce`` reuses them), its own report ``out`` (and its JSON beside it) with
    ``<name>_comparison.png`` and ``<name>_headroom.png`` in ``figures/`` beside it (``name``: the
    report's file name, lower case). ``hac_online``: also HAC online, as reproduce runs it (hours
    in ManiSkill; resumable)."""
    plan = plan or ResultsPlan()
    started = time.perf_counter()
    c = _collector(plan, runs_dir, records, rerun, progress, store_only=store_only)
    seeded = run_seeded_comparison(c, plan, progress, keys=contenders)
    curves = run_seeded_curves(c, plan, seeded)
    headroom = _run_headroom(c, plan, seeded)
    deployment = _run_deployment(c, plan, seeded)
    if hac_online:
        run_hac_online(c, plan, seeded)
    names = ["maniskill"] + _setting_datasets(plan)
    results = {**_header(plan, c, names, started, command), "seeded": seeded, "curves": curves, "headroom": headroom,
               "deployment": deployment}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    _write_json(os.path.splitext(out)[0] + ".json", results)
    folder = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    stem = os.path.splitext(os.path.basename(out))[0].lower()  # two reports in one folder keep their own figures
    figures = {"comparison": plot_comparison(results, os.path.join(folder, f"{stem}_comparison.png")),
               "seeded_curves": plot_seeded_curves(results, os.path.join(folder, f"{stem}_curves.png")),
               "headroom": plot_headroom(results, os.path.join(folder, f"{stem}_headroom.png"))}
    write_comparison_markdown(results, out, figures)
    return results


def run_generalization_report(
    out: str,
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    robosuite: bool = True,
    progress: bool = True,
    command: str = "dthrl generalize",
    records: str = DEFAULT_ROOT,
    rerun: tuple = (),
    store_only: bool = False,
) -> dict:
    """The generalization section of reproduce alone (``generalization``), with the main
    comparison's ``goal_pel`` (its tuning and seeds: recorded when reproduce or compare ran it) as
    the fixed-size row: the same recorded pieces, its own report ``out`` (its JSON beside it,
    ``<name>.png`` in ``figures/`` beside it)."""
    plan = plan or ResultsPlan()
    started = time.perf_counter()
    c = _collector(plan, runs_dir, records, rerun, progress, store_only=store_only)
    seeded = run_seeded_comparison(c, plan, progress, keys=[OURS])
    generalization = _run_generalization(c, plan, seeded, robosuite)
    # the fixed model on held-out goals: the setting with headroom's goal_pel (recorded where compare ran it)
    held_out = replace(plan, headroom=("held_out_goals",), headroom_contenders=(OURS,))
    headroom = _run_headroom(c, held_out, seeded) if plan.generalization_held_out else {}
    names = (["maniskill"] + [s.name for s in generalization_datasets(plan)]
             + [s.data.name for s in headroom_settings(held_out) if s.key in headroom])
    results = {**_header(plan, c, names, started, command), "seeded": seeded, "headroom": headroom,
               "generalization": generalization}
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    _write_json(os.path.splitext(out)[0] + ".json", results)
    folder = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    stem = os.path.splitext(os.path.basename(out))[0].lower()
    figure = plot_generalization(results, os.path.join(folder, f"{stem}.png"))
    write_generalization_markdown(results, out, figure)
    return results
