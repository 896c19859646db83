"""The one scheduler of ``dthrl reproduce``: every piece a section asks for (a dataset, a training run,
an evaluation, the planner) is served from its record in the store or made (``experiments.making``)
and recorded. A store-only rebuild makes nothing: a missing piece is listed in ``missing`` and ends
the row that asked for it (pending on the page); the compute still needed is those pieces priced at
the recorded costs (``experiments.costs.estimate``)."""

from __future__ import annotations

import contextlib
import os
import shutil
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

from experiments.costs import cost_group, dataset_cost_group, dataset_units, eval_cost_group, record_span, work_units
from experiments.making import (
    dataset_contents,
    ensure_dataset,
    evaluate_cell,
    run_planner,
    train_run,
    train_side_by_side,
    trained_record_data,
    with_earlier_builds,
)
from experiments.plan import TASK_ORDER, DataSpec, ResultsPlan, RunSpec, acts_in_a_simulator, run_config
from experiments.settings import EvalSetting
from policies.experiments.records import MissingRecord, RecordStore, episode_runs
from policies.methods import get_method
from policies.methods.checkpoint import file_sha256


@dataclass
class ReadingStore(RecordStore):
    """A record store that remembers which records it served (``served``), so a rebuild can say
    which records of the store it never read."""

    served: set = field(default_factory=set)

    def find(self, kind: str, name: str, key: dict, same=None) -> Optional[dict]:
        record = super().find(kind, name, key, same)
        if record is not None:
            self.served.add((kind, record["name"], record["key_sha256"]))
        return record


def eval_key(plan: ResultsPlan, setting, training_seed: int = 0) -> dict:
    """What an evaluation at ``setting`` of a run of ``training_seed`` asks for (its record key's tail)."""
    setting = EvalSetting.parse(setting)
    seeds, episodes, base_seed = plan.eval_size(setting, training_seed)
    key = {"episodes": episodes, "seeds": seeds, "base_seed": base_seed}
    key.update({"temperature": setting.temperature} if setting.temperature else {})
    key.update(setting.options())
    return key


def other_weights(evaluated: dict, trained: dict) -> bool:
    """Whether an evaluation record ran other weights than its training record holds (by the weights'
    hashes, or for records from before weights were hashed, the checkpoint files')."""
    if "weights_sha256" in evaluated and "weights_sha256" in trained:
        return evaluated["weights_sha256"] != trained["weights_sha256"]
    return evaluated["checkpoint_sha256"] != trained["checkpoint_sha256"]


def _cells(settings) -> Callable[[str], list[tuple]]:
    """A run's name -> its (backend, setting, task) cells, from (backend, setting[, tasks]) entries or a
    function of a run's name giving them."""
    settings_of = settings if callable(settings) else (lambda run: settings)
    return lambda run: [(entry[0], entry[1], task) for entry in settings_of(run)
                        for task in (entry[2] if len(entry) > 2 else TASK_ORDER)]


@dataclass
class Collector:
    """Trains and evaluates runs for ``run_reproduce``, each piece served from its record in
    ``store``, else made and recorded (store-only: listed in ``missing``). A dataset is made only when a
    piece that needs one is made, so a full store rebuilds the page with no simulator."""

    plan: ResultsPlan
    runs_dir: str
    data_dir: str
    store: ReadingStore
    progress: bool
    data_specs: dict = field(default_factory=dict)
    """Dataset name -> DataSpec of every dataset a piece may need (``add_data``)."""
    datasets: dict = field(default_factory=dict)
    """Dataset name -> its file here, once made or found."""
    trained: dict = field(default_factory=dict)
    evaluations: list = field(default_factory=list)
    train_records: dict = field(default_factory=dict)
    specs: dict = field(default_factory=dict)
    side_by_side: set = field(default_factory=set)
    """Runs trained side by side in this session (``_side_by_side``): fresh, whatever ``--rerun`` says."""
    pending: list = field(default_factory=list)
    """The rows and settings a store-only rebuild left out: {"section", "item", "missing"} each."""
    missing: list = field(default_factory=list)
    """The pieces the store lacked, once each: {"kind", "name", "group", "units", "section"}."""
    remade: list = field(default_factory=list)
    """What the missing pieces read that only a runs folder holds (a dataset file, a checkpoint)."""
    section: str = ""
    """The section being collected: each record counts towards the first section that reads it."""
    train_sections: dict = field(default_factory=dict)
    reads: set = field(default_factory=set)
    """(section, run, backend, setting) of every evaluation a section read (``provenance.label_rows``)."""
    provenance: dict = field(default_factory=dict)

    def _lacks(self, kind: str, name: str, group: str, units: int, stop: bool = True) -> None:
        """The store lacks piece ``name``: listed once in ``missing``; with ``stop`` a store-only
        rebuild ends here (``MissingRecord``)."""
        self._note(self.missing, kind, name, group, units)
        if stop:
            self.store.require_missing(kind, name)

    def _note(self, pieces: list, kind: str, name: str, group: str, units: int) -> None:
        if not any(p["kind"] == kind and p["name"] == name for p in pieces):
            pieces.append({"kind": kind, "name": name, "group": group, "units": units, "section": self.section})

    def _note_remade_dataset(self, name: str) -> None:
        """A missing piece reads dataset ``name``: a machine without its file makes it (and its sources) first."""
        if any(p["kind"] == "dataset" and p["name"] == name for p in self.remade):
            return
        spec = self.data_specs[name]
        if self.store.find("dataset", name, self.dataset_key(name)) is not None:
            self._note(self.remade, "dataset", name, dataset_cost_group(spec), dataset_units(spec, self.plan))
        for member in ((spec.source,) if spec.source else ()) + tuple(spec.union):
            self._note_remade_dataset(member)

    def _note_remade_run(self, spec: RunSpec, record: dict) -> None:
        """A missing evaluation needs recorded run ``spec``'s checkpoint: retrained where the runs folder lacks it."""
        summary = record["data"]["summary"]
        self._note(self.remade, "train", spec.name, cost_group(spec.method, summary["config"], spec.train_backend),
                   work_units(spec.method, summary["config"]))
        if spec.dataset:
            self._note_remade_dataset(spec.dataset)

    @contextlib.contextmanager
    def unless_missing(self, section: str, item: str):
        """Run the block; in a store-only rebuild a piece the store lacks ends it and ``item`` is listed
        as pending instead of failing the whole report."""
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
        """What dataset ``name`` is made of (spec, demonstrations per task, its sources'), not its bytes:
        another machine's physics gives other bytes (the SHA-256 is in the record's data)."""
        spec = self.data_specs[name]
        key = {"spec": spec.key(), "demo_episodes": self.plan.demo_episodes}
        if spec.source:
            key["source"] = self.dataset_key(spec.source)
        if spec.union:
            key["union"] = [self.dataset_key(member) for member in spec.union]
        return key

    def dataset_path(self, name: str) -> str:
        """The file of dataset ``name`` here, made where missing; its record written, or replaced (the
        earlier builds kept) when the file holds other bytes."""
        if name not in self.datasets:
            spec = self.data_specs[name]
            if self.store.store_only or not os.path.exists(os.path.join(self.data_dir, "datasets", f"{name}.h5")):
                self._lacks("dataset", name, dataset_cost_group(spec), dataset_units(spec, self.plan))
            sources = {spec.source: self.dataset_path(spec.source)} if spec.source else None
            members = tuple(self.data_specs[member] for member in spec.union)
            path = ensure_dataset(spec, self.plan, self.data_dir, self.progress, sources, members)
            key, sha = self.dataset_key(name), file_sha256(path)
            record = self.store.find("dataset", name, key)
            if record is None or record["data"]["sha256"] != sha:  # another machine's physics: keep the earlier builds
                self.store.write("dataset", name, key, with_earlier_builds(dataset_contents(path, sha), record))
            self.datasets[name] = path
        return self.datasets[name]

    def dataset_summary(self, name: str) -> dict:
        """What dataset ``name`` was made with and holds, from its record (made if missing)."""
        spec = self.data_specs[name]
        record = self.store.find("dataset", name, self.dataset_key(name))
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
        return os.path.join(self._folder(run), "ckpt.pt")

    def _run_training(self, spec: RunSpec) -> tuple[dict, str]:
        dataset = self.dataset_path(spec.dataset) if spec.dataset else None
        summary = train_run(spec, dataset, self.plan, self._folder(spec.name), self.progress)
        return summary, self._checkpoint_file(spec.name)

    def _find_train(self, spec: RunSpec) -> Optional[dict]:
        """The train record of ``spec``; None when the store holds none (or ``--rerun`` names it)."""
        method = get_method(spec.method)

        def same(recorded: dict, wanted: dict) -> bool:  # a setting added since reads as its default
            return {**recorded, "config": asdict(method.recorded_config(recorded["config"]))} == wanted

        return self.store.find("train", spec.name, self._train_key(spec), same)

    def _lacks_train(self, spec: RunSpec, stop: bool = True) -> None:
        cfg = asdict(run_config(spec, self.plan))
        if self.store.store_only and spec.dataset:
            self._note_remade_dataset(spec.dataset)
        self._lacks("train", spec.name, cost_group(spec.method, cfg, spec.train_backend), work_units(spec.method, cfg), stop)

    def train(self, spec: RunSpec) -> dict:
        """The training summary of ``spec``: from its record, else trained and recorded."""
        if spec.name in self.trained:
            return self.trained[spec.name]
        key, record = self._train_key(spec), self._find_train(spec)
        if record is None:
            self._lacks_train(spec)
            if self.store.rerunning(spec.name) and spec.name not in self.side_by_side:  # from scratch: a finished
                # run would be resumed at its end (one just trained side by side for this rerun is kept)
                shutil.rmtree(self._folder(spec.name), ignore_errors=True)
            summary, checkpoint = self._run_training(spec)
            dataset_sha = self.dataset_summary(spec.dataset)["sha256"] if spec.dataset else None
            record = self.store.write("train", spec.name, key, trained_record_data(summary, checkpoint, dataset_sha))
        self.specs[spec.name], self.train_records[spec.name] = spec, record
        self.train_sections.setdefault(spec.name, self.section)
        self.trained[spec.name] = record["data"]["summary"]
        return self.trained[spec.name]

    def train_and_evaluate(self, specs: list[RunSpec], cells) -> list[dict]:
        """``train_together(specs)``, each run evaluated at ``cells`` (see ``_cells``) as soon as its
        checkpoint is ready, so a session that ends mid-row loses no finished run's evaluations; a recorded
        run whose checkpoint this machine lacks is retrained side by side after the others. Store-only: every
        missing piece is listed, the first ends the request."""
        cells_of = cells if callable(cells) else (lambda run: cells)
        if self.store.store_only:
            for spec in specs:
                record = self.train_records.get(spec.name) or self._find_train(spec)
                if record is not None:
                    self._list_missing_evaluations(spec, record, _cells(cells)(spec.name))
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
        """The training summaries of ``specs``: those neither recorded nor finished in their folder are
        trained side by side, each recorded as it ends (``finished(spec)`` then). HAC online in a simulator
        trains alone (its actors fill the cores). Store-only: every missing run listed, the first ends it."""
        def recorded(spec: RunSpec) -> dict:
            summary = self.train(spec)
            if finished is not None:
                finished(spec)
            return summary

        lacking = [s for s in specs if s.name not in self.trained and self._find_train(s) is None]
        if self.store.store_only:
            for spec in lacking:
                self._lacks_train(spec, stop=False)
            return [recorded(spec) for spec in specs]
        left = [s for s in lacking if not acts_in_a_simulator(s)
                and not os.path.exists(os.path.join(self._folder(s.name), "summary.json"))]
        if min(self.plan.train_processes, len(left)) >= 2:
            for s in left:
                if self.store.rerunning(s.name):  # from scratch, like train's rerun
                    shutil.rmtree(self._folder(s.name), ignore_errors=True)
        self._side_by_side(left, finished=recorded)  # each recorded as it finishes: a stop loses no finished run
        return [recorded(spec) for spec in specs]

    def _side_by_side(self, specs: list[RunSpec], finished: Optional[Callable[[RunSpec], object]] = None) -> None:
        """Train ``specs`` side by side (nothing with fewer than 2 processes or runs: ``train`` trains one then)."""
        if min(self.plan.train_processes, len(specs)) < 2:
            return
        datasets = {s.dataset: self.dataset_path(s.dataset) for s in specs if s.dataset}

        def done(spec: RunSpec) -> None:
            self.side_by_side.add(spec.name)
            if finished is not None:
                finished(spec)

        train_side_by_side(specs, datasets, self.plan, self._folder, self.progress, done)

    def checkpoints_for(self, runs: list[str], settings: list[tuple],
                        finished: Optional[Callable[[RunSpec], object]] = None) -> None:
        """Retrain side by side the checkpoints of recorded ``runs`` this machine lacks that an unrecorded
        evaluation at ``settings`` (see ``_cells``) needs; store-only: nothing."""
        if self.store.store_only:
            return
        cells = _cells(settings)
        missing = [run for run in runs if not os.path.exists(self._checkpoint_file(run))
                   and not acts_in_a_simulator(self.specs[run])  # its actors fill the cores: retrained alone
                   and any(self.store.find("eval", *self._eval_name_key(run, backend, task, setting)) is None
                           for backend, setting, task in cells(run))]
        if missing:
            self._side_by_side([self.specs[run] for run in missing], finished)

    def checkpoint(self, run: str) -> str:
        """The checkpoint of trained run ``run`` here, retrained alone where missing (the same config,
        data and seed: statistically the same weights, bitwise only on the same machine)."""
        path = self._checkpoint_file(run)
        if not os.path.exists(path):
            self.store.require_missing("checkpoint of the train", run)
            self._run_training(self.specs[run])
        return path

    # ---- evaluation
    def evaluate(self, run: str, backend: str, setting, tasks: tuple = TASK_ORDER) -> list[dict]:
        """The reports of ``run`` in ``backend`` at ``setting`` on ``tasks``, each rebuilt from its record's
        per-episode outcomes (evaluated and recorded where missing)."""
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

    def _eval_name_key(self, run: str, backend: str, task: str, setting: str,
                       trained: Optional[dict] = None) -> tuple[str, dict]:
        """The record name and key of ``run``'s evaluation (``trained``: its train record, default the one read)."""
        summary = trained["data"]["summary"] if trained is not None else self.trained[run]
        trained = trained or self.train_records[run]
        training_seed = summary["config"].get("seed", 0)
        setting = EvalSetting.parse(setting).name
        key = {"run": run, "train": trained["key_sha256"], "backend": backend, "task": task,
               **eval_key(self.plan, setting, training_seed)}
        return f"{run}__{backend}__{task}__{setting}", key

    def _lacks_evaluation(self, spec: RunSpec, trained: dict, name: str, key: dict, stop: bool = True) -> None:
        if self.store.store_only:
            self._note_remade_run(spec, trained)
        self._lacks("eval", name, eval_cost_group(key), key["seeds"] * key["episodes"], stop)

    def _list_missing_evaluations(self, spec: RunSpec, trained: dict, cells: list[tuple]) -> None:
        """List in ``missing`` the evaluations at ``cells`` of recorded run ``spec`` the store lacks."""
        for backend, setting, task in cells:
            name, key = self._eval_name_key(spec.name, backend, task, setting, trained)
            if self.store.find("eval", name, key) is None:
                self._lacks_evaluation(spec, trained, name, key, stop=False)

    def _eval_record(self, run: str, backend: str, task: str, setting: str) -> dict:
        name, key = self._eval_name_key(run, backend, task, setting)
        record = self.store.find("eval", name, key)
        if record is not None:
            return record
        self._lacks_evaluation(self.specs[run], self.train_records[run], name, key)
        training_seed = self.trained[run]["config"].get("seed", 0)
        data = evaluate_cell(self.checkpoint(run), task, backend, EvalSetting.parse(setting), self.plan,
                             self.plan.eval_size(setting, training_seed), self.progress)
        return self.store.write("eval", name, key, data)

    def planner(self, task: str, setting) -> dict:
        """The planner (BFS expert) in ManiSkill on ``setting``'s episodes of training seed 0 (recorded)."""
        typed = EvalSetting.parse(setting)
        count, episodes, base = size = self.plan.eval_size(typed)
        key = {"task": task, "backend": "maniskill", "seeds": count, "episodes": episodes, "base_seed": base,
               **typed.options()}
        name = f"planner__maniskill__{task}__{typed.name}"
        record = self.store.find("planner", name, key)
        if record is None:
            self._lacks("planner", name, "evaluate maniskill", count * episodes)
            record = self.store.write("planner", name, key, run_planner(task, typed, self.plan, size, self.progress))
        return record["data"]["report"]


def collector(plan: ResultsPlan, runs_dir: str, records: str, rerun: tuple, progress: bool,
              store_only: bool = False) -> Collector:
    """A collector over the record store ``records`` with the plan's base dataset."""
    store = ReadingStore(records, tuple(rerun), store_only)
    c = Collector(plan, runs_dir, plan.data_dir or runs_dir, store, progress)
    c.add_data(DataSpec("maniskill", "maniskill"))
    return c
