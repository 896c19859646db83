"""Provenance that matches (``experiments.provenance``): the page build fails, in one line naming
the records, where a row's evaluations ran weights other than its training record's and the row
is not labelled retrained, or where a cell mixes two checkpoint files. No simulator: the store is
written here, and ``dthrl reproduce --store-only`` rebuilds the page from it alone."""

import pytest

from experiments import provenance
from experiments.provenance import NOT_RECORDED, OTHER_WEIGHTS, SAME_FILE, SAME_WEIGHTS, ProvenanceError, classify

RECORDED = {"checkpoint_sha256": "f" * 64, "weights_sha256": "w" * 64}


def test_an_evaluation_is_classified_against_its_training_record():
    assert classify(dict(RECORDED), RECORDED) == SAME_FILE
    assert classify({"checkpoint_sha256": "g" * 64, "weights_sha256": "w" * 64}, RECORDED) == SAME_WEIGHTS
    assert classify({"checkpoint_sha256": "g" * 64, "weights_sha256": "v" * 64}, RECORDED) == OTHER_WEIGHTS
    assert classify({"checkpoint_sha256": "g" * 64}, RECORDED) == NOT_RECORDED  # an evaluation from before weight hashes
    assert classify({"checkpoint_sha256": "g" * 64, "weights_sha256": "w" * 64}, {"checkpoint_sha256": "f" * 64}) == NOT_RECORDED


def _plan():
    from experiments.plan import ResultsPlan

    return ResultsPlan(training_seeds=1, seeded_eval_seeds=1, seeded_eval_episodes=1, seeded_tune_episodes=1,
                       headroom=(), hac_online_rows=(), deployment=None, generalization_rows=("objects",),
                       generalization_seeds=1, curve_contenders=(), data_dir="unused")


def _ours_run() -> str:
    """The name of the main comparison's ``goal_pel`` run of seed 0 (its default candidate)."""
    from experiments.seeded import OURS, chosen_contenders, seeded_spec

    return seeded_spec(chosen_contenders([OURS])[0].candidates[0], 0).name


def _failed_episodes(seeds: int, episodes: int) -> dict:
    """An evaluation record's per-episode columns where every episode failed."""
    n = seeds * episodes
    return {"run": [k for k in range(seeds) for _ in range(episodes)], "seed": [0] * n, "success": [False] * n,
            "macro_steps": [0] * n, "optimal_steps": [None] * n, "control_steps": [0] * n, "inapplicable_steps": [0] * n,
            "failure": ["step_limit"] * n}


def _ours_store(root, evaluated=lambda name: dict(RECORDED)):
    """A record store holding the main comparison's ``goal_pel`` row alone, at ``_plan``'s size
    (both tuning candidates, seed 0's run and its evaluations), every training record holding
    ``RECORDED``; ``evaluated(record name)``: the checkpoint hashes an evaluation record holds."""
    from experiments.scheduler import collector
    from experiments.seeded import OURS, TUNE_BACKEND, chosen_contenders, seeded_spec

    plan = _plan()
    c = collector(plan, str(root / "runs"), str(root / "records"), (), False)
    candidates = chosen_contenders([OURS])[0].candidates
    summary = {"history": [], "seconds": 1.0, "steps": 1, "train_seconds": 1.0, "tokens_per_second": 1.0}
    for spec in candidates:
        config = c._train_key(spec)["config"]
        c.store.write("train", spec.name, c._train_key(spec), {
            "summary": {**summary, "name": spec.name, "method": spec.method, "variant": spec.variant, "config": config},
            **RECORDED, "dataset_sha256": "d" * 64})
        c.train(spec)
    cells = [(candidates[0].name, TUNE_BACKEND, "seeded_tune"), (candidates[1].name, TUNE_BACKEND, "seeded_tune")]
    run = seeded_spec(candidates[0], 0).name
    cells += [(run, "maniskill", "seeded"), (run, "maniskill", "seeded_sampled"), (run, TUNE_BACKEND, "seeded")]
    for name, backend, setting in cells:
        for task in ("stack", "sort"):
            record, key = c._eval_name_key(name, backend, task, setting)
            c.store.write("eval", record, key, {"episodes": _failed_episodes(key["seeds"], key["episodes"]),
                                                "seconds": 1.0, **evaluated(record)})
    return plan, str(root / "records"), run


def _rebuild(tmp_path, plan, records):
    from experiments import run_reproduce

    out = tmp_path / "RESULTS.md"
    run_reproduce(out=str(out), runs_dir=str(tmp_path / "out"), plan=plan, robosuite=False, bench=False, progress=False,
                  records=records, store_only=True)
    return out.read_text()


def test_a_store_whose_checkpoints_match_builds_the_page_without_tags(tmp_path):
    plan, records, _ = _ours_store(tmp_path)
    page = _rebuild(tmp_path, plan, records)
    assert "| MTGC-DT `goal_pel` (ours) |" in page and "[retrained" not in page and "carry a provenance tag" not in page
    assert ("Of the 10 evaluations read here, against their training records' checkpoints (`experiments.provenance`): "
            "10 ran the same file, 0 another file of the same weights, 0 other weights, 0 another file whose weights "
            "are not recorded.") in page


def test_the_declarations_hold_only_in_the_store_they_describe(tmp_path, monkeypatch):
    plan, records, run = _ours_store(tmp_path)
    monkeypatch.setattr(provenance, "RETRAINED", {run: "retrained once"})  # a stale label, but of another store
    assert "| MTGC-DT `goal_pel` (ours) |" in _rebuild(tmp_path, plan, records)


def test_an_evaluation_of_other_weights_fails_the_build_in_one_line_naming_the_records(tmp_path):
    retrained = {"checkpoint_sha256": "a" * 64, "weights_sha256": "b" * 64}
    plan, records, run = _ours_store(tmp_path, lambda name: retrained if name.endswith("sort__seeded") else dict(RECORDED))
    with pytest.raises(ProvenanceError) as failure:
        _rebuild(tmp_path, plan, records)
    message = str(failure.value)
    assert "\n" not in message and message.startswith("provenance: 2 evaluations ran weights other than")
    assert f"{records}/eval/{run}__maniskill__sort__seeded__" in message and f"train records: {run})" in message
    assert "not labelled retrained" in message


def test_a_row_labelled_retrained_builds_with_its_tag_on_the_page(tmp_path, monkeypatch):
    retrained = {"checkpoint_sha256": "a" * 64, "weights_sha256": "b" * 64}
    plan, records, run = _ours_store(tmp_path, lambda name: retrained if name.startswith(f"{_ours_run()}__") else dict(RECORDED))
    monkeypatch.setattr(provenance, "DECLARED_STORE", records)  # the declarations describe this store
    monkeypatch.setattr(provenance, "RETRAINED", {run: "retrained for the test"})
    page = _rebuild(tmp_path, plan, records)
    assert "| MTGC-DT `goal_pel` (ours) [retrained] |" in page
    assert "- **retrained**: some of its evaluations ran a checkpoint retrained" in page and f"`{run}`" in page


def test_a_label_the_records_no_longer_need_fails_the_build(tmp_path, monkeypatch):
    plan, records, run = _ours_store(tmp_path)
    monkeypatch.setattr(provenance, "DECLARED_STORE", records)  # the declarations describe this store
    monkeypatch.setattr(provenance, "RETRAINED", {run: "retrained once"})
    with pytest.raises(ProvenanceError, match=f"labels the records no longer need .*: {run}$"):
        _rebuild(tmp_path, plan, records)


def test_a_cell_mixing_two_checkpoint_files_fails_the_build(tmp_path, monkeypatch):
    later = {"checkpoint_sha256": "c" * 64}  # a later file, from before weights were hashed: weights not recorded
    plan, records, run = _ours_store(tmp_path, lambda name: later if name.endswith("__sort__seeded_sampled") else dict(RECORDED))
    monkeypatch.setattr(provenance, "DECLARED_STORE", records)  # the declarations describe this store
    with pytest.raises(ProvenanceError) as failure:
        _rebuild(tmp_path, plan, records)
    assert str(failure.value) == (f"provenance: cells mixing two checkpoint files: {run} maniskill seeded_sampled "
                                  "(experiments.provenance.FILES_MIXED)")
    monkeypatch.setattr(provenance, "FILES_MIXED", {run: "sort re-evaluated"})
    page = _rebuild(tmp_path, plan, records)  # declared: the row says so, and that its weights are not recorded
    assert "| MTGC-DT `goal_pel` (ours) [files mixed, weights not recorded] |" in page


def test_the_remake_command_reruns_exactly_the_retrained_runs_and_their_evaluations():
    import fnmatch
    import os
    import shlex

    from policies.cli import build_parser
    from policies.experiments.records import DEFAULT_ROOT, RecordStore

    argv = shlex.split(provenance.REMAKE_COMMAND)[1:]
    patterns = build_parser(argv).parse_args(argv).rerun
    store = RecordStore(DEFAULT_ROOT)
    if not os.path.isdir(os.path.join(DEFAULT_ROOT, "train")):
        pytest.skip("no committed record store here")
    named = {(r["kind"], r["name"]) for kind in ("train", "eval") for r in store.records(kind)
             if any(fnmatch.fnmatchcase(r["name"], p) for p in patterns)}
    assert {name for kind, name in named if kind == "train"} == set(provenance.RETRAINED)
    evaluated = {name for kind, name in named if kind == "eval"}
    assert evaluated and {name.split("__")[0] for name in evaluated} == set(provenance.RETRAINED)
