"""Checkpoints are data: one header for every method, loaded with ``weights_only=True``; a file
whose pickle would run code is refused (one line, exit status 2) and the code does not run."""

import os

import pytest
import torch

from policies.methods.checkpoint import (
    FORMAT,
    FORMAT_VERSION,
    export_checkpoint,
    load_checkpoint,
    make_checkpoint,
    save_checkpoint,
    weights_sha256,
)


class _CreatesFile:
    """Unpickling this creates ``path``: a stand-in for any code a crafted pickle would run."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.fixture
def crafted(tmp_path):
    marker = tmp_path / "code_ran"
    path = tmp_path / "crafted.pt"
    torch.save(make_checkpoint("mtgc_dt", {"steps": _CreatesFile(str(marker))}, {}, None), path)
    return str(path), marker


def test_a_crafted_checkpoint_is_refused_and_runs_nothing(crafted, capsys):
    from policies.cli import main

    path, marker = crafted
    with pytest.raises(ValueError, match=r"refused: not a weights-only file \(it asks for io.open\)"):
        load_checkpoint(path)
    for argv in (["eval", "--checkpoint", path, "--task", "stack", "--episodes", "1", "--seeds", "1", "--no-progress"],
                 ["export", "checkpoint", path, "--out", path + ".small"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "refused" in err, err
    assert not marker.exists() and not os.path.exists(path + ".small")
    # the file is a real exploit: an unsafe load does run its code (so the test above can fail)
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_one_header_for_every_method_and_older_headers_upgraded(tmp_path):
    state = {"w": torch.ones(2)}
    old = {"bc": {"kind": "bc", "model": state, "bc_config": {"hidden": 8}, "dataset": "/home/someone/d.h5",
                  "dataset_sha256": "ab" * 32, "step": 3},
           "hac_online": {"kind": "hac", "mode": "online", "model": state, "hac_config": {"hidden": 8}, "updates": 4},
           "mtgc_dt": {"model": state, "model_config": {"variant": "goal"}, "train_config": {"steps": 5}, "step": 5}}
    for kind, payload in old.items():
        torch.save(payload, tmp_path / f"{kind}.pt")
        ckpt = load_checkpoint(str(tmp_path / f"{kind}.pt"))
        assert (ckpt["format"], ckpt["format_version"], ckpt["kind"]) == (FORMAT, FORMAT_VERSION, kind)
        assert set(ckpt) >= {"config", "model", "dataset_sha256", "meta"} and torch.equal(ckpt["model"]["w"], state["w"])
        assert "dataset" not in ckpt["meta"]  # the machine path of the old header is dropped
    export_checkpoint(str(tmp_path / "bc.pt"), str(tmp_path / "bc_new.pt"))
    raw = torch.load(tmp_path / "bc_new.pt", weights_only=True)
    assert raw["kind"] == "bc" and raw["config"] == {"hidden": 8} and raw["meta"] == {"step": 3}

    save_checkpoint(str(tmp_path / "future.pt"), {**make_checkpoint("bc", {}, state, None), "format_version": 99})
    with pytest.raises(ValueError, match="newer"):
        load_checkpoint(str(tmp_path / "future.pt"))
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not a weights-only file"):
        load_checkpoint(str(tmp_path / "text.pt"))
    with pytest.raises(ValueError, match="no such checkpoint"):
        load_checkpoint(str(tmp_path / "missing.pt"))


def test_training_checkpoints_hold_no_machine_paths(tiny_macro_dataset, tmp_path):
    from policies.methods.bc import BCConfig, train_bc

    train_bc(BCConfig(hidden=8, steps=2), str(tmp_path / "bc"), tiny_macro_dataset, progress=False)
    ckpt = load_checkpoint(str(tmp_path / "bc" / "ckpt.pt"))
    strings = [v for v in (*ckpt["config"].values(), *ckpt["meta"].values()) if isinstance(v, str)]
    assert ckpt["kind"] == "bc" and not any(str(tmp_path) in s or s.startswith("/") for s in strings)


def test_the_weights_hash_reads_the_weights_and_nothing_else_of_the_file(tmp_path):
    from experiments.scheduler import other_weights
    from policies.data.dataset import file_sha256

    weights = {"encoder": {"w": torch.arange(6.0).reshape(2, 3), "step": torch.tensor(3)}, "head.b": torch.zeros(2)}
    paths = [str(tmp_path / f"{name}.pt") for name in ("first", "config_grew", "other_weights")]
    save_checkpoint(paths[0], make_checkpoint("mtgc_dt", {"steps": 5}, weights, None, meta={"step": 5}))
    save_checkpoint(paths[1], make_checkpoint("mtgc_dt", {"steps": 5, "heights": "absolute"}, weights, None))
    nudged = {**weights, "head.b": torch.tensor([0.0, 1e-7])}
    save_checkpoint(paths[2], make_checkpoint("mtgc_dt", {"steps": 5}, nudged, None, meta={"step": 5}))
    files, hashes = [file_sha256(p) for p in paths], [weights_sha256(p) for p in paths]
    assert files[0] != files[1] and hashes[0] == hashes[1]  # a config that gained a field: the same weights
    assert hashes[0] != hashes[2]  # one weight moved by 1e-7
    trained = {"checkpoint_sha256": files[0], "weights_sha256": hashes[0]}
    assert not other_weights({"checkpoint_sha256": files[1], "weights_sha256": hashes[1]}, trained)
    assert other_weights({"checkpoint_sha256": files[2], "weights_sha256": hashes[2]}, trained)
    assert other_weights({"checkpoint_sha256": files[1]}, {"checkpoint_sha256": files[0]})  # older records: the files
