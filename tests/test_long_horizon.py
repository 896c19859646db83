"""experiments/long_horizon.py: issue 51's study as one declaration. Its contenders are the ones
frozen on tuning scenes, its rows give every contender the same seeds and scenes, its test scenes are
not the tuning scenes, a store holding one of its records serves it, its pending estimate is the
price scripts/price_long_horizon_study.py prints, and the page's section is what the store gives."""

import json
import os
import re
import shutil
from collections import defaultdict
from dataclasses import replace

import pytest
from conftest import load_script

from experiments import long_horizon as lh
from experiments import long_horizon_results as lhr
from experiments.long_horizon_making import StudyMaker
from policies.experiments.records import RecordStore
from policies.methods.checkpoint import load_checkpoint, weights_sha256

ROOT = os.path.join(os.path.dirname(__file__), "..")
FREEZE = os.path.join(ROOT, "docs", "records", "long_horizon_freeze")
OFFLINE = {c: frozen for c, frozen in lh.FROZEN.items() if c not in lh.ONLINE}
"""The contenders of design.json's freeze (HAC online: hac_online_design.json's)."""


@pytest.fixture(scope="module")
def plan():
    """The plan that fits (the section's), and its price lines with their pieces."""
    costs = lh.read_costs(lh.RECORDS)
    _, study = lh.cut_plan(lh.STUDY, costs, lh.TARGET_HOURS * lh.CORES)
    return study, lh.priced_lines(study, costs)


@pytest.fixture(scope="module")
def empty(tmp_path_factory):
    return lhr.study_rows(RecordStore(str(tmp_path_factory.mktemp("store")), store_only=True))


def test_the_contenders_are_the_frozen_ones():
    """Each declared contender trains with freeze.sh's flags for its key, the rule and the budget the
    freeze chose from its records (scripts/long_horizon_freeze_table.py's rule), the set encoder of
    design.json."""
    design = json.load(open(os.path.join(FREEZE, "design.json")))
    script = open(os.path.join(FREEZE, "freeze.sh")).read()
    shared = re.search(r'^SHARED="([^"]+)"', script, re.M).group(1)
    flags = dict(re.findall(r'^\s+\[(\w+)\]="([^"]+)"', script, re.M))
    table = load_script("long_horizon_freeze_table")
    cells, sizes = table.load_cells(), [4, 6, 8, 10]
    rule, _ = table.decoding_decision(cells, sizes)
    assert rule == "mask"
    assert set(lh.FROZEN) == {"mtgc_dt", "memoryless_twin", "bc_step_filtered", "cql", "hac_online"}
    for contender, (key, declared) in OFFLINE.items():
        assert key in design["contenders"]
        budget = table.pick({b: table.score(cells, (key, rule, b), sizes) for b in table.BUDGETS}, table.BUDGETS)
        expected = f"{flags[key]} {shared} --action-mask --steps {budget[1:]}"
        assert sorted(declared.split()) == sorted(expected.split()), contender
        encoder = design["shared_architecture"]["set_encoder"]
        assert f"--embed-dim {encoder['embed_dim']}" in declared and f"--set-layers {encoder['set_layers']}" in declared


def test_hac_online_is_frozen_by_its_records():
    """HAC online trains in ManiSkill with hac_online_freeze.sh's flags (the symbolic backend swapped
    for ManiSkill), the study's ManiSkill budget, and the updates per step its tuning records choose
    by hac_online_design.json's rule: the higher mean success over N = 4, 6, 8, 10, within 1 point
    tied and the tie to 1 update per step."""
    from experiments.plan import ResultsPlan

    design = json.load(open(os.path.join(FREEZE, "hac_online_design.json")))["hac_online"]
    script = open(os.path.join(FREEZE, "hac_online_freeze.sh")).read()
    shared, hac = (re.search(rf'^{name}="([^"]+)"', script, re.M).group(1) for name in ("SHARED", "HAC"))
    sizes = design["evaluation"]["num_cubes"]
    score = {ups: 100 * sum(json.load(open(os.path.join(FREEZE, f"hac_online_mask_ups{ups}_s0_n{n}_greedy.json")))
                            ["success_rate_mean"] for n in sizes) / len(sizes) for ups in (1, 2)}
    chosen = 1 if score[1] >= score[2] - 1 else 2
    key, declared = lh.FROZEN["hac_online"]
    expected = f"{hac.replace('--backend symbolic', '--backend maniskill')} {shared} --updates-per-step {chosen}"
    assert key == "hac_online" and sorted(declared.split()) == sorted(expected.split())
    assert f"--env-steps {ResultsPlan().hac_maniskill_env_steps}" in declared
    assert shared == re.search(r'^SHARED="([^"]+)"', open(os.path.join(FREEZE, "freeze.sh")).read(), re.M).group(1) \
        + " --action-mask"  # the others' set encoder and decoding rule
    assert lh.frozen_updates_per_step() == chosen  # what the price charges per macro step
    assert lh.train_piece(lh.STUDY[0], "hac_online", 0).key["data"] is None  # it acts: no dataset


def test_every_contender_gets_the_same_seeds_and_scenes(plan):
    study, lines = plan
    evaluations = defaultdict(dict)  # (setting, N) -> contender -> {training seeds}
    scenes = defaultdict(set)
    for s in study:
        for c in s.learners + lh.PLANNERS:
            for seed in range(s.runs_of(c)):
                for n in s.sizes_of(c):
                    piece = lh.eval_piece(s, c, seed, n)
                    evaluations[s.name, n].setdefault(c, set()).add(seed)
                    scenes[s.name, n].add(tuple(lh.scene_seeds(piece)))
    assert all(len(found) == 1 for found in scenes.values())  # one set of scenes per (N, setting)
    assert {len(next(iter(found))) for found in scenes.values()} == {lh.SCENES}
    primary = study[0]
    assert primary.primary and primary.options == (("state", "camera"),)
    for n in lh.ZERO_SHOT:  # the primary comparisons: the frozen four on seeds 0-9 at N = 8 and 10
        for c in OFFLINE:
            assert evaluations[primary.name, n][c] == set(range(lh.SEEDS))
    for n in lh.TEST_SIZES:  # in distribution and zero-shot: ours and its twin at every test size
        assert evaluations[primary.name, n]["mtgc_dt"] == evaluations[primary.name, n]["memoryless_twin"]
    trained = {p.name for line in lines for p in line["pieces"] if p.kind == "train"}
    assert {f"long_horizon_camera_{c}_s{seed}" for c in OFFLINE for seed in range(lh.SEEDS)} <= trained
    assert {f"long_horizon_camera_hac_online_s{seed}" for seed in range(primary.hac_seeds)} <= trained


def test_the_rows_count_what_the_price_counts(plan, empty):
    study, lines = plan
    expected = set()
    for s in study:
        expected |= {("dataset", lh.dataset_piece(s).name)} if s.own_data else set()
        expected |= {("train", lh.train_piece(s, c, seed).name) for c in s.learners for seed in range(s.runs_of(c))}
        expected |= {(lh.eval_piece(s, c, seed, n).kind, lh.eval_piece(s, c, seed, n).name)
                     for c in s.learners + lh.PLANNERS for seed in range(s.runs_of(c)) for n in s.sizes_of(c)}
    assert {tuple(name.split("/")) for name in empty["pending"]} == expected
    assert not empty["recorded"]
    price = load_script("price_long_horizon_study").report()
    assert empty["pending_cpu_hours"] == pytest.approx(price["plan_cpu_hours"])
    assert [(line["setting"], line["piece"]) for line in empty["lines"]] == [
        (line["setting"], line["piece"]) for line in price["plan_lines"]]
    assert [line["pending_cpu_hours"] for line in empty["lines"]] == pytest.approx(
        [line["cpu_hours"] for line in price["plan_lines"]])


def test_test_scenes_are_not_tuning_scenes(plan):
    design = json.load(open(os.path.join(FREEZE, "design.json")))
    first, episodes = re.search(r"--seed (\d+) --seeds 1 --episodes (\d+)", design["evaluation"]["seeds"]).groups()
    assert lh.TUNING_SEEDS == range(int(first), int(first) + int(episodes))
    study, lines = plan
    tested = {seed for line in lines for p in line["pieces"] if p.kind in ("eval", "planner") for seed in lh.scene_seeds(p)}
    assert len(tested) == lh.SCENES
    assert not tested & set(lh.TUNING_SEEDS)
    assert not tested & set(range(lh.DEMO_SEED, lh.DEMO_SEED + lh.DEMO_EPISODES))


def test_a_store_holding_one_piece_serves_it(tmp_path, empty):
    """One dataset record in the store: the section serves it (1 of 1 on its line), the pending list
    and estimate lose exactly it; a record of the same name under another key is not it."""
    store = RecordStore(str(tmp_path), store_only=True)
    piece = lh.dataset_piece(lh.STUDY[0])
    store.write("dataset", piece.name, {**piece.key, "episodes": 10}, {"sha256": "0" * 64, "episodes": 10})
    assert lhr.study_rows(store)["recorded"] == []
    store.write("dataset", piece.name, piece.key, {"sha256": "0" * 64, "episodes": lh.DEMO_EPISODES})
    served = lhr.study_rows(store)
    assert served["recorded"] == [f"dataset/{piece.name}"]
    assert set(empty["pending"]) - set(served["pending"]) == {f"dataset/{piece.name}"}
    line = next(line for line in served["lines"] if line["setting"] == lh.STUDY[0].name and "demonstrations" in line["piece"])
    assert (line["recorded"], line["records"], line["pending_cpu_hours"]) == (1, 1, 0.0)
    before = next(line for line in empty["lines"] if line["setting"] == lh.STUDY[0].name and "demonstrations" in line["piece"])
    assert served["pending_cpu_hours"] == pytest.approx(empty["pending_cpu_hours"] - before["pending_cpu_hours"])


def test_the_section_is_declared_and_on_the_page():
    """``--sections long-horizon`` names it; RESULTS.md's section is what the committed store gives."""
    from experiments.pipeline import SECTION_DECLARATIONS, section_named
    from policies.experiments.records import DEFAULT_ROOT

    assert section_named("long-horizon") == "long horizon"
    section = next(s for s in SECTION_DECLARATIONS if s.name == "long horizon")
    assert (section.key, section.render) == ("long_horizon", lhr.long_horizon_section)
    rendered = lhr.long_horizon_section({"long_horizon": lhr.study_rows(RecordStore(os.path.join(ROOT, DEFAULT_ROOT)))})
    page = open(os.path.join(ROOT, "docs", "RESULTS.md")).read()
    assert rendered[1] == "## Long-horizon study (issue 51)"
    assert "\n".join(rendered[1:]) in page


# ---- making the pieces (tiny symbolic studies; the real one runs in ManiSkill) --------------------

TINY = replace(lh.STUDY[0], sizes=(3, 4), seeds=1, hac_seeds=1, learners=tuple(lh.FROZEN), backend="symbolic",
               scenes=3, demo_episodes=8, train_flags="--steps 2",
               hac_train_flags="--backend symbolic --env-steps 3 --learning-starts 1")
"""The primary setting shrunk: 8 symbolic demonstrations, 2 updates per offline contender, HAC online 3
symbolic macro steps (2 updates), 3 test scenes at N = 3, 4."""
FAILING = replace(TINY, learners=("mtgc_dt",), sizes=(3,), slug="failing", scenes=4,
                  options=(("state", "camera"), ("failure_rate", 0.5)))


def _maker(tmp_path, store_only=False):
    from experiments.plan import ResultsPlan

    store = RecordStore(str(tmp_path / "store"), store_only=store_only)
    return StudyMaker(store, ResultsPlan(), str(tmp_path / "data"), str(tmp_path / "runs"))


def _refuse(*_, **__):
    raise AssertionError("made again: the store's record was not served")


def test_an_eval_piece_is_what_dthrl_eval_reports_and_is_served(tmp_path, monkeypatch, capsys):
    """The eval piece of a checkpoint at N, the setting and the declared scenes: recorded under its
    declared name and key, its report the `dthrl eval --task rearrange --json` of the same command
    (the failure keys included), its episodes summing to it; the second call serves the record."""
    from experiments import long_horizon_making as making
    from policies.cli import main

    maker = _maker(tmp_path)
    record = maker.evaluation(FAILING, "mtgc_dt", 0, 3)
    piece = lh.eval_piece(FAILING, "mtgc_dt", 0, 3)
    assert (record["kind"], record["name"], record["key"]) == (piece.kind, piece.name, piece.key)
    data = record["data"]
    checkpoint = maker.kept_checkpoint(FAILING, "mtgc_dt", 0)
    assert data["command"][:4] == ["dthrl", "eval", "--checkpoint", "CHECKPOINT"]
    assert "--failure-rate" in data["command"] and "--seed" in data["command"]
    capsys.readouterr()
    assert main([*data["command"][1:3], checkpoint, *data["command"][4:], "--json", "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out)
    timing = "episodes_per_second"
    assert {k: v for k, v in printed.items() if k != timing} == {k: v for k, v in data["report"].items() if k != timing}
    assert data["report"]["injected_failures"] > 0  # a failure rate of 0.5 over every grasp and placement
    for column in ("failed_primitives", "injected_failures", "disturbed_steps"):  # summed in the report
        assert sum(data["episodes"][column]) == data["report"][column]
    assert data["episodes"]["seed"] == list(lh.scene_seeds(piece))
    monkeypatch.setattr(making, "evaluate_study_piece", _refuse)
    served = maker.evaluation(FAILING, "mtgc_dt", 0, 3)
    assert (served["key_sha256"], served["data"]) == (record["key_sha256"], data)


def _flag_values(flags: str) -> dict:
    """`--name value` / `--name` / `--no-name` tokens -> {field: value as typed, or True / False}."""
    tokens, values = flags.split(), {}
    for i, token in enumerate(tokens):
        if not token.startswith("--"):
            continue
        given = tokens[i + 1] if i + 1 < len(tokens) and not tokens[i + 1].startswith("--") else None
        name = token[2:].replace("-", "_")
        if given is None and name.startswith("no_"):
            values[name[3:]] = False
        else:
            values[name] = True if given is None else given
    return values


def test_the_training_pieces_train_the_frozen_flags_and_are_served(tmp_path, monkeypatch):
    """Each frozen contender's training piece runs FROZEN's flags (the tiny budget appended, the
    declared seed), recorded under its declared key; its config is what those flags parse to; the
    second call serves the record and the checkpoint."""
    from experiments import long_horizon_making as making

    maker = _maker(tmp_path)
    for contender, (_, flags) in lh.FROZEN.items():
        checkpoint = maker.checkpoint(TINY, contender, 0)
        piece = lh.train_piece(TINY, contender, 0)
        record = maker.store.find("train", piece.name, piece.key)
        assert record is not None and os.path.exists(checkpoint)
        summary = record["data"]["summary"]
        tiny = TINY.hac_train_flags if contender in lh.ONLINE else TINY.train_flags
        data = "--out " if contender in lh.ONLINE else "--dataset "  # HAC online acts: it reads no dataset
        assert " ".join(summary["command"]).startswith(f"dthrl train {flags} {tiny} --seed 0 {data}")
        expected = {**_flag_values(flags), **_flag_values(tiny), "seed": "0"}
        expected.pop("method")
        assert summary.get("backend", "symbolic") == expected.pop("backend", "symbolic")
        for name, value in expected.items():
            got = summary["config"][name]
            assert got == (value if isinstance(value, bool) else type(got)(value)), (contender, name)
        assert summary["method"] == _flag_values(flags)["method"]
        assert record["data"]["weights_sha256"]
        assert lh.train_piece(lh.STUDY[0], contender, 0).key["flags"] == flags  # the study itself: FROZEN's alone
        kept = load_checkpoint(checkpoint)  # the weights the record names, without the resume states
        assert "resume" not in kept and weights_sha256(checkpoint) == record["data"]["weights_sha256"]
    shutil.rmtree(maker.runs_dir)  # a fresh machine: the record and the kept weights are what is committed
    monkeypatch.setattr(making, "train_study_piece", _refuse)
    for contender in lh.FROZEN:
        maker.checkpoint(TINY, contender, 0)


def test_runs_train_side_by_side_in_processes_of_their_own(tmp_path):
    """Two runs in two worker processes: each recorded as trained side by side, its weights kept."""
    maker = _maker(tmp_path)
    runs = [(TINY, "mtgc_dt", 1), (TINY, "memoryless_twin", 1)]
    maker.train(runs)
    for setting, contender, seed in runs:
        piece = lh.train_piece(setting, contender, seed)
        record = maker.store.find("train", piece.name, piece.key)
        assert record["data"]["summary"]["side_by_side"] == 2
        assert weights_sha256(maker.kept_checkpoint(setting, contender, seed)) == record["data"]["weights_sha256"]


def test_the_dataset_piece_collects_the_sizes_with_the_setting_mix(tmp_path, monkeypatch):
    """Symbolic: one collection over N = 3..6, recorded under the declared key and served after. A
    simulator: one native file per size, seeds in blocks, the setting's noise and failures, then one
    conversion of the four files."""
    from demos import convert, rearrange
    from experiments.long_horizon_making import collect_study_dataset
    from policies.data.dataset import load_dataset

    maker = _maker(tmp_path)
    path = maker.dataset(TINY)
    assert path == str(tmp_path / "datasets" / f"{lh.dataset_piece(TINY).name}.h5")  # beside the store, committed
    piece = lh.dataset_piece(TINY)
    record = maker.store.find("dataset", piece.name, piece.key)
    dataset = load_dataset(path)
    assert record["data"]["episodes"] == len(dataset) == TINY.demo_episodes
    assert sorted({int(n) for n in dataset.num_cubes}) == list(lh.TRAINING_SIZES)
    collected, converted = [], []
    def collect(spec, out, **_):
        collected.append((spec, out))
        open(out, "w").close()

    monkeypatch.setattr(rearrange, "collect_rearrange", collect)
    monkeypatch.setattr(convert, "to_dataset", lambda demos, out, **_: converted.append((demos, out)))
    noisy = replace(lh.STUDY[1], demo_episodes=8)
    natives = tmp_path / "data" / "demos" / "long_horizon"
    collect_study_dataset(lh.dataset_piece(noisy).key, str(tmp_path / "data" / "datasets" / "noisy.h5"), False, 1)
    assert all(os.path.dirname(out) == str(natives) for _, out in collected)
    assert [(s.num_cubes, s.seed, s.episodes, s.backend, s.state, s.perception) for s, _ in collected] == [
        (n, 2 * k, 2, "maniskill", "camera", "camera_noise_high") for k, n in reversed(list(enumerate(lh.TRAINING_SIZES)))]
    assert converted == [([out for _, out in reversed(collected)], str(tmp_path / "data" / "datasets" / "noisy.h5"))]
    os.remove(collected[2][1])  # a size that did not finish: collected again, the others kept
    collect_study_dataset(lh.dataset_piece(noisy).key, str(tmp_path / "results" / "datasets" / "noisy.h5"), False, 1,
                          demo_dir=str(natives))  # the maker's call: the dataset beside the store, the natives not
    assert [s.num_cubes for s, _ in collected[4:]] == [lh.TRAINING_SIZES[1]] and len(converted) == 2


def test_a_planner_piece_is_what_dthrl_expert_reports(tmp_path, monkeypatch, capsys):
    """The planner reading the camera with injected failures: its record is `dthrl expert --task
    rearrange --json` of its command on the declared scenes; served on the second call."""
    from experiments import long_horizon_making as making
    from policies.cli import main

    maker = _maker(tmp_path)
    record = maker.planner(FAILING, "planner_camera", 3)
    piece = lh.eval_piece(FAILING, "planner_camera", 0, 3)
    assert (record["kind"], record["name"], record["key"]) == ("planner", piece.name, piece.key)
    data = record["data"]
    capsys.readouterr()
    assert main([*data["command"][1:], "--json", "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert {k: printed[k] for k in data["report"] if k != "episodes_per_second"} == {
        k: v for k, v in data["report"].items() if k != "episodes_per_second"}
    assert data["episodes"]["seed"] == list(lh.scene_seeds(piece))
    assert sum(data["episodes"]["injected_failures"]) > 0
    monkeypatch.setattr(making, "run_study_planner", _refuse)
    assert maker.planner(FAILING, "planner_camera", 3)["data"] == data


def test_reproduce_makes_the_study_only_when_named_and_resumes(tmp_path, monkeypatch):
    """`--sections long-horizon` (not store-only) makes the plan that fits; a full or store-only
    rebuild makes nothing. A run stopped mid-study keeps every piece finished before, and the next
    run makes only the rest (no finished run trained again)."""
    from experiments import long_horizon_making as making
    from experiments.pipeline import SectionRun
    from experiments.plan import ResultsPlan
    from experiments.scheduler import collector

    asked = []
    monkeypatch.setattr(StudyMaker, "make", lambda self, study: asked.append(study))
    for store_only, named in ((False, ()), (True, ("long horizon",)), (False, ("long horizon",))):
        c = collector(ResultsPlan(), str(tmp_path / "runs"), str(tmp_path / f"store{store_only}"), (), False, store_only)
        making.section_rows(SectionRun(c, c.plan, False, None, named=named))
    _, fits = lh.cut_plan(lh.STUDY, lh.read_costs(lh.RECORDS), lh.TARGET_HOURS * lh.CORES)
    assert asked == [fits]
    from experiments import pipeline

    named = []
    monkeypatch.setattr(pipeline, "run_seeded_comparison", lambda *a: {})
    monkeypatch.setattr(pipeline, "section_rows", lambda r: named.append(r.named) or {})
    pipeline._run_sections(c, c.plan, False, ("long horizon",))
    assert named == [("long horizon",)]  # what `dthrl reproduce --sections long-horizon` passes
    monkeypatch.undo()

    evaluate, trained = making.evaluate_study_piece, []
    train, evaluated = making.train_study_piece, []

    def stops_at_the_second(*args):
        if evaluated:
            raise KeyboardInterrupt
        evaluated.append(args[1]["run"])
        return evaluate(*args)

    monkeypatch.setattr(making, "train_study_piece", lambda *a: trained.append(a[2]) or train(*a))
    monkeypatch.setattr(making, "evaluate_study_piece", stops_at_the_second)
    study = (replace(TINY, sizes=(3, 8)),)
    maker = _maker(tmp_path)
    maker.plan.train_processes = 1  # in this process, where the test sees each run start
    with pytest.raises(KeyboardInterrupt):
        maker.make(study)
    kept = {(r["kind"], r["name"]) for r in maker.store.records()}
    runs = [lh.train_piece(study[0], c, 0).name for c in lh.FROZEN if c not in lh.ONLINE]
    # the planners at the primary comparisons' size (8) first, then every offline run before their
    # evaluations (size 8 first); HAC online (acting for hours) only after those
    assert [os.path.basename(folder) for folder in trained] == runs
    assert kept == {("dataset", lh.dataset_piece(study[0]).name), *(("train", name) for name in runs),
                    *(("planner", lh.eval_piece(study[0], c, 0, 8).name) for c in lh.PLANNERS),
                    ("eval", lh.eval_piece(study[0], "mtgc_dt", 0, 8).name)}
    monkeypatch.setattr(making, "evaluate_study_piece", evaluate)
    monkeypatch.setattr(making, "collect_study_dataset", _refuse)
    trained.clear()
    shutil.rmtree(maker.runs_dir)  # resumed on a fresh machine: the kept weights, nothing trained again
    maker.make(study)
    assert [os.path.basename(folder) for folder in trained] == [lh.train_piece(study[0], c, 0).name for c in lh.ONLINE]
    made = {(r["kind"], r["name"]) for r in maker.store.records()}
    expected = {(p.kind, p.name) for p in [lh.dataset_piece(study[0])] + [
        lh.train_piece(study[0], c, 0) for c in lh.FROZEN] + [
        lh.eval_piece(study[0], c, 0, n) for c in (*lh.FROZEN, *lh.PLANNERS) for n in (3, 8)]}
    assert made == expected


def test_simulator_evaluations_run_the_full_waits_the_demonstrations_were_recorded_with():
    """A ManiSkill eval or planner key says `early_stop: False` and its command passes --no-early-stop
    (a symbolic key has no waits and neither); `dthrl`'s own parser turns it into the controller option."""
    from experiments.long_horizon_making import dthrl_args, study_eval_argv

    primary = lh.eval_piece(lh.STUDY[0], "mtgc_dt", 0, 8).key
    planner = lh.eval_piece(lh.STUDY[0], "planner_camera", 0, 8).key
    assert primary["early_stop"] is False and planner["early_stop"] is False
    argv = study_eval_argv("ckpt.pt", primary)
    assert "--no-early-stop" in argv and dthrl_args(argv).early_stop is False
    tiny = lh.eval_piece(TINY, "mtgc_dt", 0, 3).key
    assert "early_stop" not in tiny and "--no-early-stop" not in study_eval_argv("ckpt.pt", tiny)
