"""One checkpoint format for every method, loaded as data only.

A checkpoint is a ``torch.save``d dict of tensors and plain data (dicts, lists, strings, numbers),
read back with ``torch.load(weights_only=True)``, so a file from elsewhere cannot run code:

- ``format``: ``"dthrl-checkpoint"``; ``format_version``: ``FORMAT_VERSION``;
- ``kind``: the method's registry name (``policies.methods.registry``), e.g. ``"mtgc_dt"``;
- ``config``: the method's config dataclass as a plain dict;
- ``model``: the network's ``state_dict``;
- ``dataset_sha256``: SHA-256 of the training dataset file (None for online training);
- ``meta``: plain data of the method's own (step, learning-curve history, model shape, ...);
- ``resume`` (training checkpoints only): optimiser, scheduler and random-generator states.

No machine paths are stored. Files written before this format (``train_config`` / ``bc_config`` /
``hac_config`` headers) are read and upgraded in memory.
"""

from __future__ import annotations

import hashlib
import os
from typing import Any, Iterator, Optional

import torch

from policies.checkpoints import NotWeightsOnlyError, load_weights_only
from policies.data.dataset import file_sha256  # noqa: F401  (re-exported: methods record their dataset's hash)

FORMAT = "dthrl-checkpoint"
FORMAT_VERSION = 1


def make_checkpoint(kind: str, config: dict, model: dict, dataset_sha256: Optional[str], meta: Optional[dict] = None,
                    resume: Optional[dict] = None) -> dict:
    """The checkpoint dict of one method's network (see the module docstring)."""
    ckpt = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "config": dict(config), "model": model,
            "dataset_sha256": dataset_sha256, "meta": dict(meta or {})}
    if resume is not None:
        ckpt["resume"] = resume
    return ckpt


def save_checkpoint(path: str, ckpt: dict) -> None:
    """Write ``ckpt`` atomically (a crash leaves the previous file intact)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    torch.save(ckpt, tmp)
    os.replace(tmp, path)


def read_weights_only(path: str, device: str = "cpu", what: str = "checkpoint") -> Any:
    """``torch.load(path, weights_only=True)``; ValueError (one line) for a missing file, a file
    that is no torch file, or one whose pickle would run code or build other objects (refused
    before anything in it runs)."""
    if not os.path.exists(path):
        raise ValueError(f"{path}: no such {what}")
    try:
        return load_weights_only(path, device)
    except NotWeightsOnlyError as exc:
        name = f" (it asks for {exc.global_name})" if exc.global_name else " (unreadable as one)"
        raise ValueError(f"{path}: refused: not a weights-only file{name}; "
                         f"only tensors and plain data are loaded") from None
    except (RuntimeError, EOFError, OSError, KeyError) as exc:
        raise ValueError(f"{path}: not a {what} ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None


def load_checkpoint(path: str, device: str = "cpu") -> dict:
    """The checkpoint dict of ``path`` in the current format (older headers upgraded)."""
    ckpt = read_weights_only(path, device)
    if not isinstance(ckpt, dict) or "model" not in ckpt:
        raise ValueError(f"{path}: not a checkpoint")
    if ckpt.get("format") == FORMAT:
        if ckpt.get("format_version", 0) > FORMAT_VERSION:
            raise ValueError(f"{path}: checkpoint format {ckpt['format_version']} is newer than this "
                             f"installation reads ({FORMAT_VERSION}); upgrade dthrl")
        return ckpt
    return _upgrade(ckpt, path)


def weights_sha256(path: str) -> str:
    """SHA-256 of checkpoint ``path``'s network weights alone: every tensor of its ``model`` (name,
    dtype, shape and bytes, in name order). Two files of the same weights give the same hash
    whatever else they store (a config that gained fields, meta), unlike the file's own SHA-256."""
    digest = hashlib.sha256()
    for name, value in _leaves(load_checkpoint(path)["model"]):
        digest.update(name.encode())
        if isinstance(value, torch.Tensor):
            value = value.detach().cpu().contiguous()
            digest.update(f"{value.dtype}{tuple(value.shape)}".encode())
            digest.update(value.reshape(-1).view(torch.uint8).numpy().tobytes())
        else:
            digest.update(repr(value).encode())
    return digest.hexdigest()


def _leaves(tree: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted name, value) of every leaf of nested dicts ``tree``, in name order."""
    if isinstance(tree, dict):
        for key in sorted(tree, key=str):
            yield from _leaves(tree[key], f"{prefix}.{key}" if prefix else str(key))
    else:
        yield prefix, tree


def _upgrade(old: dict, path: str) -> dict:
    """A checkpoint of the headers before ``FORMAT`` (one per method) in the current format."""
    known = {"model", "dataset", "dataset_sha256", "kind", "mode", "train_config", "bc_config", "hac_config",
             "optimizer", "scheduler", "numpy_rng", "torch_rng"}
    meta = {k: v for k, v in old.items() if k not in known}
    if old.get("kind") == "bc":
        kind, config = "bc", old["bc_config"]
    elif old.get("kind") == "hac":
        kind, config = f"hac_{old.get('mode', 'offline')}", old["hac_config"]
    elif "model_config" in old:
        kind, config = "mtgc_dt", old.get("train_config", {})
    else:
        raise ValueError(f"{path}: not a checkpoint of a known method")
    resume = ({k: old[k] for k in ("optimizer", "scheduler", "numpy_rng", "torch_rng")}
              if all(k in old for k in ("optimizer", "scheduler", "numpy_rng", "torch_rng")) else None)
    return make_checkpoint(kind, config, old["model"], old.get("dataset_sha256"), meta, resume)


def export_checkpoint(src: str, dst: str, skip_refused: Optional[bool] = None) -> None:
    """Copy a checkpoint without its ``resume`` states (a third of the size of an MTGC-DT one):
    enough to evaluate, not to resume. Writes the current format. ``skip_refused``: whether the
    copy's policy acts with ``SkipRefused``'s rule wherever it is loaded (``decoding``; None: as
    ``src`` does); the weights, and so ``weights_sha256``, are unchanged."""
    ckpt = load_checkpoint(src)
    ckpt.pop("resume", None)
    if skip_refused is not None:
        ckpt.pop("decoding", None)
        if skip_refused:
            ckpt["decoding"] = {"skip_refused": True}
    save_checkpoint(dst, ckpt)
