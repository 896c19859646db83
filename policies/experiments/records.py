"""The committed record store: one small JSON file per finished piece of the results protocol
(a dataset made, a training run, an evaluation, the planner's episodes, a benchmark), so that the
science outlives the ignored ``runs/`` folder and a fresh machine rebuilds every report from
the store alone.

Layout: ``<root>/<kind>/<name>__<key hash>.json`` (``root`` defaults to ``results/records``).
Every file is one object::

    {"schema": "dthrl.record/1", "kind": "eval", "name": "seeded_goal_pel_c0__maniskill__stack__seeded",
     "key": {...what was asked: method, config, dataset, seeds, setting...},
     "key_sha256": "<SHA-256 of the canonical key>",
     "data": {...what came out: per-episode outcomes, learning curve, SHA-256s, seconds...},
     "provenance": {"created", "machine", "cpu", "cores", "software": {package: version}, "commit"}}

A record is found by (kind, name) and its key (a kind may compare keys with its own rule: a config
recorded before a setting existed reads as its default). Every file is validated on read and a
malformed one is refused with one line naming it (``RecordError``). Writes are atomic (a temporary
file moved over the name), so a reader or a ``kill -9`` mid-write sees the old record or the new one;
distinct records are distinct files, so several writers never lose each other's. Checkpoints and
datasets stay out of the store: their SHA-256 is in the record.
"""

from __future__ import annotations

import datetime
import fnmatch
import glob
import hashlib
import json
import os
import platform
import re
import subprocess
import tempfile
from dataclasses import dataclass
from typing import Any, Callable, Optional

SCHEMA = "dthrl.record/1"
KINDS = ("dataset", "train", "eval", "planner", "bench")
DEFAULT_ROOT = "results/records"
_TOP_LEVEL = {"schema": str, "kind": str, "name": str, "key": dict, "key_sha256": str, "data": dict, "provenance": dict}
_PROVENANCE = {"created": str, "machine": str, "cpu": str, "cores": int, "software": dict, "commit": str}
EPISODE_COLUMNS = {"run": int, "seed": int, "success": bool, "macro_steps": int, "optimal_steps": (int, type(None)),
                   "control_steps": int, "inapplicable_steps": int, "failure": (str, type(None))}
"""An evaluation record's per-episode outcomes, one list per column (``data["episodes"]``): the
run (seed group) of the episode, its simulator seed, success, macro steps, the optimal plan's
length, control steps, macro steps that ran no control step, and why it failed (None on success:
``looping`` ended repeating an inapplicable macro-action, ``step_limit`` ran out of macro steps)."""
_DATA = {"dataset": {"sha256": str, "episodes": int},
         "train": {"summary": dict, "checkpoint_sha256": str},
         "eval": {"episodes": dict, "seconds": (int, float), "checkpoint_sha256": str},
         "planner": {"report": dict},
         "bench": {"result": dict}}
"""Per kind, the fields its ``data`` must hold (with their types)."""
_NAME = re.compile(r"^[A-Za-z0-9_.=+-]+$")


class RecordError(ValueError):
    """A record file that is not a valid record of this store (the message: one line, the file first)."""


class MissingRecord(LookupError, ValueError):
    """A piece a store-only store does not hold; ``piece``: which ("the eval record <name>")."""

    def __init__(self, message: str, piece: str = ""):
        super().__init__(message)
        self.piece = piece


def canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def key_sha256(key: dict) -> str:
    return hashlib.sha256(canonical(key).encode()).hexdigest()


def _check_types(where: str, obj: dict, fields: dict) -> None:
    for name, kind in fields.items():
        if name not in obj:
            raise RecordError(f"{where}: missing field {name!r}")
        value = obj[name]
        if isinstance(value, bool) and kind in (int, (int, float)):
            raise RecordError(f"{where}: field {name!r} is a boolean, expected a number")
        if not isinstance(value, kind):
            raise RecordError(f"{where}: field {name!r} has type {type(value).__name__}")


def validate(record: Any, path: str = "record") -> dict:
    """``record`` if valid, else ``RecordError`` naming ``path``: schema, kind, every field and type, the
    key hash, an evaluation's episode columns of one length and their types."""
    if not isinstance(record, dict):
        raise RecordError(f"{path}: not a record (a JSON object expected)")
    if record.get("schema") != SCHEMA:
        raise RecordError(f"{path}: not a {SCHEMA} record (schema {record.get('schema')!r})")
    _check_types(path, record, _TOP_LEVEL)
    if record["kind"] not in KINDS:
        raise RecordError(f"{path}: unknown kind {record['kind']!r}")
    if not _NAME.match(record["name"]):
        raise RecordError(f"{path}: name {record['name']!r} has characters a file name cannot carry")
    if record["key_sha256"] != key_sha256(record["key"]):
        raise RecordError(f"{path}: key_sha256 does not match its key (edited by hand?)")
    _check_types(f"{path}: provenance", record["provenance"], _PROVENANCE)
    _check_types(f"{path}: data", record["data"], _DATA[record["kind"]])
    if record["kind"] == "eval":
        columns = record["data"]["episodes"]
        _check_types(f"{path}: episodes", columns, {c: list for c in EPISODE_COLUMNS})
        lengths = {len(columns[c]) for c in EPISODE_COLUMNS}
        if len(lengths) != 1:
            raise RecordError(f"{path}: episode columns of different lengths {sorted(lengths)}")
        for column, kind in EPISODE_COLUMNS.items():
            bad = next((v for v in columns[column] if not isinstance(v, kind) or (kind is int and isinstance(v, bool))),
                       None)
            if bad is not None or (kind is bool and not all(isinstance(v, bool) for v in columns[column])):
                raise RecordError(f"{path}: episode column {column!r} holds {bad!r}")
    return record


# ---- provenance ------------------------------------------------------------------------------------

def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def software_description() -> str:
    """The versions of the simulators and torch, for the report's header."""
    versions = package_versions(("mani-skill", "robosuite", "mujoco", "torch"))
    return ", ".join(f"{package} {v}" if v != "not installed" else f"{package} (not installed)"
                     for package, v in versions.items()) + " (ManiSkill on physx_cpu)"


def machine_description() -> str:
    """CPU cores and model, GPU, OS and Python of this machine, for the report's header."""
    cpu = cpu_model()
    import torch

    gpu = f"GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else "no GPU"
    return (f"{os.cpu_count()} CPU cores ({cpu}), {gpu}, {platform.system()} {platform.machine()}, "
            f"Python {platform.python_version()}")


def package_versions(packages: tuple = ("mani-skill", "sapien", "robosuite", "mujoco", "torch", "numpy",
                                        "gymnasium")) -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for package in packages:
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "not installed"
    return out


def git_commit(folder: Optional[str] = None) -> str:
    """HEAD of the checkout holding ``folder``, ``+dirty`` with uncommitted changes to tracked files;
    'unknown' outside a checkout."""
    folder = folder or os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=folder, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=folder,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


_PROVENANCE_CACHE: dict = {}


CREATED_FORMAT = "%Y-%m-%dT%H:%M:%SZ"
"""How a record's ``created`` time (UTC) is written."""


def provenance() -> dict:
    """Who made a record: when, on which machine (CPU model, cores), with which packages and commit."""
    if not _PROVENANCE_CACHE:  # the same for every record of a process (git and importlib are slow)
        _PROVENANCE_CACHE.update(machine=f"{platform.system()} {platform.machine()}, Python {platform.python_version()}",
                                 cpu=cpu_model(), cores=os.cpu_count() or 1, software=package_versions(),
                                 commit=git_commit())
    created = datetime.datetime.now(datetime.timezone.utc).strftime(CREATED_FORMAT)
    return {"created": created, **_PROVENANCE_CACHE}


# ---- the store ---------------------------------------------------------------------------------------

def write_atomically(path: str, text: str) -> None:
    """``text`` to ``path`` through a uniquely named temporary file in the same folder, flushed, then moved."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=folder)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@dataclass
class RecordStore:
    """The records under ``root``; ``rerun``: name patterns whose records are not served (made again
    and replaced); ``store_only``: a missing piece raises ``MissingRecord`` instead of being made."""

    root: str = DEFAULT_ROOT
    rerun: tuple = ()
    store_only: bool = False

    def path(self, kind: str, name: str, key: dict) -> str:
        if kind not in KINDS:
            raise ValueError(f"unknown record kind {kind!r}; one of {', '.join(KINDS)}")
        if not _NAME.match(name):
            raise ValueError(f"record name {name!r}: use letters, digits and _.=+- only")
        return os.path.join(self.root, kind, f"{name}__{key_sha256(key)[:16]}.json")

    def read(self, path: str) -> dict:
        try:
            with open(path) as f:
                record = json.load(f)
        except json.JSONDecodeError as exc:
            raise RecordError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
        except UnicodeDecodeError:
            raise RecordError(f"{path}: not text") from None
        return validate(record, path)

    def records(self, kind: Optional[str] = None) -> list[dict]:
        """Every record (of ``kind``), validated; each with its file under ``"path"``."""
        kinds = [kind] if kind else list(KINDS)
        out = []
        for k in kinds:
            for path in sorted(glob.glob(os.path.join(self.root, k, "*.json"))):
                record = self.read(path)
                if record["kind"] != k:
                    raise RecordError(f"{path}: a {record['kind']} record in the {k} folder")
                out.append({**record, "path": path})
        return out

    def rerunning(self, name: str) -> bool:
        return any(fnmatch.fnmatchcase(name, pattern) for pattern in self.rerun)

    def find(self, kind: str, name: str, key: dict,
             same: Optional[Callable[[dict, dict], bool]] = None) -> Optional[dict]:
        """The record of ``kind`` named ``name`` whose key equals ``key`` (or ``same(recorded, key)``);
        None when there is none or ``--rerun`` names it."""
        if self.rerunning(name):
            return None
        key = json.loads(json.dumps(key))  # as a reader gets it back: tuples as lists
        exact = self.path(kind, name, key)
        if os.path.exists(exact):
            record = self.read(exact)
            if record["key"] == key and record["name"] == name:
                return record
        if same is None:
            return None
        for path in sorted(glob.glob(os.path.join(self.root, kind, f"{glob.escape(name)}__*.json"))):
            record = self.read(path)
            if record["name"] == name and same(record["key"], key):
                return record
        return None

    def require_missing(self, kind: str, name: str) -> None:
        """Call before making a missing piece: ``MissingRecord`` (one line) when the store may not make it."""
        if self.store_only:
            piece = f"the {kind} record {name}"
            raise MissingRecord(f"{piece} is not in {self.root} (--store-only): run without --store-only to make it, "
                                "or commit the record", piece)

    def write(self, kind: str, name: str, key: dict, data: dict) -> dict:
        """Write the record and return it."""
        record = {"schema": SCHEMA, "kind": kind, "name": name, "key": key, "key_sha256": key_sha256(key),
                  "data": data, "provenance": provenance()}
        record = json.loads(json.dumps(record))  # what a reader will get (tuples as lists, float keys as str)
        validate(record, f"{kind} record {name}")
        path = self.path(kind, name, key)
        write_atomically(path, json.dumps(record, indent=1, sort_keys=True) + "\n")
        return {**record, "path": path}

    def summary(self) -> dict:
        counts: dict = {"kinds": {}, "machines": {}, "commits": {},
                        "bytes": sum(os.path.getsize(p) for p in glob.glob(os.path.join(self.root, "*", "*.json")))}
        for record in self.records():
            p = record["provenance"]
            for table, value in (("kinds", record["kind"]), ("machines", f"{p['cores']} cores, {p['cpu']}"),
                                 ("commits", p["commit"][:12] + ("+dirty" if p["commit"].endswith("+dirty") else ""))):
                counts[table][value] = counts[table].get(value, 0) + 1
        return counts


# ---- per-episode outcomes ---------------------------------------------------------------------------

def episode_columns(runs) -> dict:
    """An evaluation's outcomes (per run, its ``EpisodeOutcome``s) as ``EPISODE_COLUMNS``."""
    columns: dict = {c: [] for c in EPISODE_COLUMNS}
    for k, run in enumerate(runs):
        for o in run:
            failure = None if o.success else ("looping" if o.ended_looping else "step_limit")
            for column, value in (("run", k), ("seed", o.seed), ("success", bool(o.success)),
                                  ("macro_steps", o.macro_steps), ("optimal_steps", o.optimal_steps),
                                  ("control_steps", o.control_steps), ("inapplicable_steps", o.inapplicable_steps),
                                  ("failure", failure)):
                columns[column].append(value)
    return columns


def episode_runs(columns: dict) -> list:
    """The inverse of ``episode_columns``: per run, its ``EpisodeOutcome``s in recorded order."""
    from policies.evaluation.metrics import EpisodeOutcome

    runs: list[list] = []
    for i, k in enumerate(columns["run"]):
        while len(runs) <= k:
            runs.append([])
        runs[k].append(EpisodeOutcome(columns["seed"][i], columns["success"][i], columns["macro_steps"][i],
                                      columns["optimal_steps"][i], columns["control_steps"][i],
                                      columns["inapplicable_steps"][i], columns["failure"][i] == "looping"))
    return runs
