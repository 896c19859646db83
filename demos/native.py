"""Native demo files: per-episode part files, atomic assembly, and reading any demo file back.

Collection writes every finished episode to its own small HDF5 file in ``OUT.parts/`` (written
to a temporary name and renamed, so a part is either complete or absent); assembling the native
file (``finalize``) reads the parts in episode order into ``OUT.tmp`` and renames it onto
``OUT``. A crash therefore loses at most the episodes in flight, and never leaves a half-written
output. Layouts: ``maniskill_dthrl.recording`` (ManiSkill ``.h5`` + ``.json``) and
``robosuite_dthrl.recording`` (robosuite/robomimic ``demo.hdf5``); both carry each episode's
macro-level annotation as a ``macro`` group (``demos.episodes``).
"""

from __future__ import annotations

import datetime
import json
import os
import re
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Optional, Sequence

import h5py
import numpy as np

from demos.episodes import RecordedEpisode, read_macro_group, write_macro_group
from policies.data.dataset import MacroEpisode, is_dataset, load_dataset, task_name

MANISKILL, ROBOSUITE, DATASET = "maniskill", "robosuite", "dataset"
NATIVE_SUFFIX = {MANISKILL: ".h5", ROBOSUITE: ".hdf5"}
VALID_EVERY = 10
"""Every 10th robosuite demo goes to the ``mask/valid`` filter key, the others to ``mask/train``."""
_COMPRESS_ABOVE = 4096  # elements; big per-step arrays are gzipped (transparent to h5py readers)


class DemoFileError(ValueError):
    """A demo file that is missing, unreadable or not what was expected (one-line message)."""


# ---- part files ----------------------------------------------------------------------------


def refuse_existing(out: str, overwrite: bool) -> None:
    """Every command that writes a file: an existing one is replaced only when asked to."""
    if os.path.exists(out) and not overwrite:
        raise DemoFileError(f"{out} exists; pass --overwrite to replace it")


def part_path(parts_dir: str, index: int) -> str:
    return os.path.join(parts_dir, f"ep_{index:06d}.h5")


def completed_parts(parts_dir: str) -> dict[int, str]:
    """Episode index -> part file of every complete part (leftover temporaries are removed)."""
    done = {}
    for name in os.listdir(parts_dir):
        path = os.path.join(parts_dir, name)
        if name.endswith(".tmp"):
            os.remove(path)
        elif m := re.fullmatch(r"ep_(\d+)\.h5", name):
            done[int(m.group(1))] = path
    return done


def write_tree(group: h5py.Group, tree: dict) -> None:
    for key, value in tree.items():
        if isinstance(value, dict):
            write_tree(group.create_group(key), value)
        else:
            value = np.asarray(value)
            compress = "gzip" if value.size > _COMPRESS_ABOVE else None
            group.create_dataset(key, data=value, compression=compress)


def write_part(parts_dir: str, rec: RecordedEpisode) -> None:
    """Store one finished episode as ``parts_dir/ep_<index>.h5`` (atomically)."""
    path = part_path(parts_dir, rec.index)
    with h5py.File(path + ".tmp", "w") as f:
        write_tree(f.create_group("native"), rec.native)
        f.attrs["native_meta"] = json.dumps(rec.native_meta)
        f.attrs["source"] = json.dumps(rec.source)
        write_macro_group(f, rec.macro)
    os.replace(path + ".tmp", path)


# ---- assembly ------------------------------------------------------------------------------


def json_path_of(h5_path: str) -> str:
    """ManiSkill's sibling JSON of a trajectory file (the replay tool's own rule)."""
    return h5_path.replace(".h5", ".json")


@dataclass
class _Item:
    """One episode to assemble: its native group (with or without ``macro`` inside), its macro
    group, its native metadata and where it came from."""

    native: h5py.Group
    macro: h5py.Group
    meta: dict
    source: Optional[dict]


def _items_from_parts(parts: Sequence[str]) -> Iterator[_Item]:
    for part in parts:
        with h5py.File(part, "r") as p:
            yield _Item(p["native"], p["macro"], json.loads(p.attrs["native_meta"]), json.loads(p.attrs["source"]) or None)


def finalize(backend: str, out: str, parts: Sequence[str], file_meta: dict[str, Any], collection: dict[str, Any]) -> None:
    """Assemble part files (in the given order) into the native file ``out``.

    Args:
        backend: "maniskill" or "robosuite" (which layout to write).
        file_meta: for ManiSkill ``{"env_info": ...}``; for robosuite the ``data`` attributes.
        collection: how the episodes were made (stored as the root attribute ``dthrl``).
    """
    _assemble(backend, out, _items_from_parts(parts), file_meta, collection)


def _assemble(backend: str, out: str, items: Iterable[_Item], file_meta: dict[str, Any], collection: dict[str, Any]) -> None:
    """Write ``items`` as the native file ``out`` via ``out.tmp`` and an atomic rename."""
    tmp = out + ".tmp"
    episodes_json, names, total = [], [], 0
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["dthrl"] = json.dumps({**collection, "backend": backend})
            data = f if backend == MANISKILL else f.create_group("data")
            for i, item in enumerate(items):
                name = f"traj_{i}" if backend == MANISKILL else f"demo_{i}"
                names.append(name)
                item.native.file.copy(item.native, data, name=name)
                grp = data[name]
                if "macro" not in grp:
                    item.macro.file.copy(item.macro, grp, name="macro")
                if item.source:
                    grp["macro"].attrs["source"] = json.dumps(item.source)
                total += int(grp["actions"].shape[0])
                macro_attrs = grp["macro"].attrs
                if backend == MANISKILL:
                    info = {k: _plain(macro_attrs[k]) for k in ("task", "quality", "optimal_plan_length")}
                    info["macro_steps"] = int(grp["macro/actions"].shape[0])
                    meta = {k: v for k, v in item.meta.items() if k not in ("episode_id", "info")}
                    episodes_json.append({"episode_id": i, **meta, "info": info})
                else:
                    grp.attrs["model_file"] = item.meta["model_file"]
                    grp.attrs["num_samples"] = int(item.meta["num_samples"])
                    grp.attrs["ep_meta"] = json.dumps(item.meta["ep_meta"])
            if not names:
                raise DemoFileError(f"{out}: no episodes to write")
            if backend == ROBOSUITE:
                now = datetime.datetime.now()
                for key, value in file_meta.items():
                    data.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
                data.attrs["total"] = total
                data.attrs["date"], data.attrs["time"] = now.strftime("%m-%d-%Y"), now.strftime("%H:%M:%S")
                mask = f.create_group("mask")
                encoded = np.array([n.encode() for n in names], dtype="S")
                valid = np.arange(len(names)) % VALID_EVERY == VALID_EVERY - 1
                mask["train"], mask["valid"] = encoded[~valid], encoded[valid]
        if backend == MANISKILL:
            doc = {
                "env_info": file_meta["env_info"],
                "source_type": "dthrl-collect",
                "source_desc": collection.get("description", ""),
                "episodes": episodes_json,
            }
            with open(json_path_of(tmp), "w") as fj:
                json.dump(doc, fj, indent=2)
            # the trajectory file first: a JSON next to no .h5 is never left behind
            os.replace(tmp, out)
            os.replace(json_path_of(tmp), json_path_of(out))
        else:
            os.replace(tmp, out)
    except BaseException:
        for leftover in (tmp, json_path_of(tmp)):
            if os.path.exists(leftover):
                os.remove(leftover)
        raise


def _plain(value):
    return value.item() if hasattr(value, "item") else value


def merge(paths: Sequence[str], out: str) -> int:
    """Concatenate native files of one format and one environment into ``out``; returns the
    episode count. (Training datasets merge through ``demos.convert.to_dataset``.)"""
    demos = [open_demo(p) for p in paths]
    formats = {d.format for d in demos}
    if len(formats) != 1 or DATASET in formats:
        raise DemoFileError("merge takes native files of one format (all ManiSkill or all robosuite); "
                            f"got {', '.join(sorted(formats))}")
    fmt = formats.pop()
    if not out.endswith(NATIVE_SUFFIX[fmt]):
        raise DemoFileError(f"{fmt} demo files end in {NATIVE_SUFFIX[fmt]}: got {out}")
    env_key = (lambda d: d.env_info["env_id"]) if fmt == MANISKILL else (lambda d: d.env_info["env"])
    envs = {env_key(d) for d in demos}
    if len(envs) != 1:
        raise DemoFileError(f"merge takes files of one environment; got {', '.join(sorted(envs))}")
    first = demos[0]
    file_meta = {"env_info": first.env_info} if fmt == MANISKILL else {
        k: (json.loads(v) if k in ("env_info", "env_args") else v)
        for k, v in first.env_info.items() if k not in ("total", "date", "time")
    }

    def items() -> Iterator[_Item]:
        for d in demos:
            episodes_json = None
            if fmt == MANISKILL:
                with open(json_path_of(d.path)) as fj:
                    episodes_json = json.load(fj)["episodes"]
            with _open(d.path) as f:
                for k, grp in enumerate(episode_groups(f, fmt)):
                    if fmt == MANISKILL:
                        meta = episodes_json[k]
                    else:
                        meta = {"model_file": grp.attrs["model_file"], "num_samples": grp.attrs["num_samples"],
                                "ep_meta": json.loads(grp.attrs["ep_meta"])}
                    yield _Item(grp, grp["macro"], meta, None)

    collection = {"kind": "merge", "sources": [os.path.basename(p) for p in paths],
                  "description": "merged from " + ", ".join(os.path.basename(p) for p in paths)}
    _assemble(fmt, out, items(), file_meta, collection)
    return sum(d.num_episodes for d in demos)


# ---- reading -------------------------------------------------------------------------------


@dataclass
class DemoFile:
    """What a demo file is, and access to its macro-level episodes.

    Attributes:
        path: the file.
        format: "maniskill", "robosuite" or "dataset".
        tasks: the tasks of its episodes.
        num_episodes: episode count.
        collection: the ``dthrl`` root attribute (how it was made), if any.
        env_info: ManiSkill's ``env_info`` or robosuite's ``data`` attributes.
    """

    path: str
    format: str
    tasks: list[str]
    num_episodes: int
    collection: dict
    env_info: dict

    def episodes(self) -> Iterator[MacroEpisode]:
        """The macro-level episodes, in file order."""
        if self.format == DATASET:
            yield from load_dataset(self.path).episodes()
            return
        with _open(self.path) as f:
            for grp in episode_groups(f, self.format):
                yield read_macro_group(grp["macro"])

    def sources(self) -> Iterator[Optional[dict]]:
        """Per episode, the ``source`` of a converted episode (None if recorded directly)."""
        with _open(self.path) as f:
            for grp in episode_groups(f, self.format):
                src = grp["macro"].attrs.get("source")
                yield json.loads(src) if src is not None else None


def _open(path: str) -> h5py.File:
    if not os.path.exists(path):
        raise DemoFileError(f"{path}: no such file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        first = str(exc).splitlines()[0]
        raise DemoFileError(f"{path}: not a readable HDF5 file (truncated or another format: {first})") from None


def _index_of(name: str) -> int:
    return int(name.rsplit("_", 1)[1])


def episode_groups(f: h5py.File, fmt: str) -> list[h5py.Group]:
    if fmt == MANISKILL:
        return [f[k] for k in sorted((k for k in f.keys() if k.startswith("traj_")), key=_index_of)]
    data = f["data"]
    return [data[k] for k in sorted((k for k in data.keys() if k.startswith("demo_")), key=_index_of)]


def open_demo(path: str) -> DemoFile:
    """Identify ``path`` (ManiSkill trajectory, robosuite demo.hdf5, training dataset) or raise
    :class:`DemoFileError` with a one-line reason."""
    with _open(path) as f:
        try:
            if is_dataset(f):
                fmt = DATASET
            elif any(k.startswith("traj_") for k in f.keys()):
                fmt = MANISKILL
            elif "data" in f and "env" in f["data"].attrs:
                fmt = ROBOSUITE
            else:
                raise DemoFileError(
                    f"{path}: not a demo file (expected a ManiSkill trajectory .h5, a robosuite demo.hdf5 "
                    "or a DT-HRL training dataset)"
                )
            collection = json.loads(f.attrs["dthrl"]) if "dthrl" in f.attrs else {}
            if fmt == DATASET:
                tasks = sorted({task_name(int(t)) for t in f["episodes/task_id"][:]})
                return DemoFile(path, fmt, tasks, int(f["episodes/length"].shape[0]), collection, {})
            groups = episode_groups(f, fmt)
            missing = [g.name for g in groups if "macro" not in g]
            if missing:
                raise DemoFileError(
                    f"{path}: {len(missing)} episode(s) lack the DT-HRL macro annotation (first: {missing[0]}); "
                    "record with `dthrl collect`"
                )
            tasks = sorted({str(g["macro"].attrs["task"]) for g in groups})
            if fmt == MANISKILL:
                jpath = json_path_of(path)
                if not os.path.exists(jpath):
                    raise DemoFileError(f"{path}: its ManiSkill metadata {jpath} is missing")
                try:
                    with open(jpath) as fj:
                        env_info = json.load(fj)["env_info"]
                except (ValueError, KeyError):
                    raise DemoFileError(f"{jpath}: not ManiSkill trajectory metadata (no env_info)") from None
            else:
                env_info = {k: _plain(v) for k, v in f["data"].attrs.items()}
            return DemoFile(path, fmt, tasks, len(groups), collection, env_info)
        except (KeyError, OSError) as exc:
            raise DemoFileError(f"{path}: damaged demo file ({str(exc).splitlines()[0]})") from None


def require_task(demo: DemoFile, task: Optional[str]) -> None:
    """Raise if ``task`` is given and the file holds episodes of another task."""
    if task is not None and demo.tasks != [task]:
        raise DemoFileError(f"{demo.path}: holds {'/'.join(demo.tasks)} episodes, not {task}")
