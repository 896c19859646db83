"""The reproduce pipeline (``dthrl reproduce``) wired end to end at a tiny size, and the peer benchmark."""

import contextlib
import json
import types

import pytest


class _FakeCollector:
    """A reproduce collector that makes nothing, for the section tests: every piece present, every
    checkpoint on this machine, the planner always successful; a test overrides what it watches."""

    store = types.SimpleNamespace(store_only=False)

    def unless_missing(self, section, item):
        return contextlib.nullcontext()

    def checkpoints_for(self, runs, settings):
        pass

    def train_and_evaluate(self, specs, cells):  # its evaluations are served again from the collector's cache
        return self.train_together(specs)

    def planner(self, task, setting):
        return {"success_rate": 1.0}


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from demos.collect import CollectionSpec, collect
    from demos.convert import to_dataset

    folder = tmp_path_factory.mktemp("results_data")
    demo = str(folder / "stack.h5")
    collect(CollectionSpec("stack", episodes=2, expert_fraction=0.5, suboptimal_fraction=0.5, seed=3), out=demo, progress=False)
    data = str(folder / "data.h5")
    to_dataset([demo], data)
    return data


def _tiny_plan(tmp_path):
    import experiments as results

    return results.ResultsPlan(steps=4, eval_every=4, curve_episodes=1, bc_steps=4, hac_updates=4, hac_env_steps=4,
                               hac_maniskill_env_steps=None, hac_curve_points=1, hac_online_seeds=2, demo_episodes=2,
                               hac_actors=1,
                               data_dir=str(tmp_path / "data"), workers=1, train_processes=1, embed_dim=8, training_seeds=2,
                               seeded_eval_seeds=1, seeded_eval_episodes=1, seeded_tune_episodes=2, headroom_seeds=1,
                               headroom=("held_out_goals", "failures30"), headroom_contenders=None,
                               curve_contenders=("goal_pel", "bc_relabel", "hac_offline"), deployment_contenders=("goal_pel",),
                               generalization_seeds=1,
                               generalization_rows=("objects",))


@pytest.mark.sim
@pytest.mark.slow
def test_reproduce_collects_trains_tunes_and_writes_every_table_and_figure(tmp_path, monkeypatch):
    from dataclasses import replace

    import h5py

    import experiments as results
    from demos import collect as collect_module
    from experiments import settings
    from policies.evaluation import runner as evaluate
    from policies.methods import registry

    plan = _tiny_plan(tmp_path)
    out = tmp_path / "docs" / "RESULTS.md"
    records = str(tmp_path / "records")
    r = results.run_reproduce(out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan, robosuite=False, bench=False,
                              progress=False, records=records)
    # the data: the base mix and one dataset per setting that needs its own, demonstrations in the native format
    assert sorted(r["datasets"]) == ["maniskill", "maniskill_failures30", "maniskill_n34", "maniskill_n34_seen_goals",
                                     "maniskill_seen_goals", "maniskill_with_failures30"]
    assert (tmp_path / "data" / "demos" / "robustness" / "sort_maniskill_failures30.h5").exists()
    assert r["pending"] == [] and r["cross_simulator"] == {}  # everything made; no robosuite here
    assert r["estimate"]["groups"] == {} and r["estimate"]["seconds"] == 0  # nothing left to make
    # compute per section: every piece in exactly one (the first that read it), in the page's sections
    per_section = r["records"]["sections"]
    assert set(per_section) <= set(results.plan.SECTIONS) and {"main comparison", "HAC online"} <= set(per_section)
    assert sum(s["train_seconds"] for s in per_section.values()) == pytest.approx(r["records"]["train_seconds"])
    assert sum(s["eval_seconds"] for s in per_section.values()) == pytest.approx(r["records"]["eval_seconds"])
    assert all(0 < s["wall_seconds"] <= s["train_seconds"] + s["eval_seconds"] + 1e-6 for s in per_section.values())
    assert "| main comparison |" in out.read_text()
    # the main comparison: every contender's two candidates scored on the tuning seeds (symbolic backend), the
    # chosen one trained with 2 seeds and evaluated in ManiSkill on the fresh seeds; the planner on the same episodes
    seeded = r["seeded"]
    contenders = results.contenders()
    online_rows = ["hac_online_symbolic", "hac_online_demos_symbolic", "hac_online", "hac_online_demos"]
    assert list(seeded["summary"]) == [c.key for c in contenders] + online_rows  # the last rows
    tuned = {(e["run"], e["task"], e["backend"]) for e in r["evaluations"]
             if e["setting"] == "seeded_tune" and not e["run"].startswith("gen_")}  # the generalization's: below
    online_candidates = ["tune_hac_online_c0", "tune_hac_online_c1"]
    shipped = set(r["deployment"]["runs"][r["deployment"]["chosen"]])  # the shipped seed is chosen on tuning episodes too
    assert {x for x in tuned if x[0] not in shipped} == {
        (name, t, "symbolic") for name in [s.name for c in contenders for s in c.candidates] + online_candidates
        for t in ("stack", "sort") if name not in shipped}
    assert {(run, t, "symbolic") for run in shipped for t in ("stack", "sort")} <= tuned
    assert all(e["key"]["base_seed"] == settings.TUNE_BASE_SEED and e["key"]["episodes"] == 2
               for e in r["evaluations"] if e["setting"] == "seeded_tune")
    for c in contenders:
        chosen = seeded["chosen"][c.key]
        assert chosen in [s.name for s in c.candidates] and seeded["runs"][c.key] == [chosen, f"{chosen}_s1"]
        assert r["runs"][f"{chosen}_s1"]["config"]["seed"] == 1 and r["runs"][chosen]["config"]["seed"] == 0
        for seed, run in enumerate(seeded["runs"][c.key]):  # each training seed on scenes of its own
            assert {e["key"]["base_seed"] for e in r["evaluations"] if e["run"] == run and e["setting"] == "seeded"} == {
                settings.FRESH_BASE_SEED + settings.SCENE_OFFSET * seed}
        assert seeded["summary"][c.key]["both"]["success"]["seeds"] == 2
        assert seeded["sampled"][c.key]["both"]["success"]["seeds"] == 2
        assert seeded["symbolic"][c.key]["both"]["success"]["seeds"] == 2  # the same checkpoints in the symbolic backend
    assert {e["key"].get("temperature") for e in r["evaluations"] if e["setting"] == "seeded_sampled"} == {1.0}
    assert r["runs"]["seeded_bc_c1"]["config"]["steps"] == 1  # a third of 4 steps, rounded
    assert r["runs"]["seeded_filtered_bc_c1"]["config"]["filter_fraction"] == 0.25
    assert r["runs"]["seeded_mlp_pel_data_c0"]["config"]["pel_distance"] == "data"
    assert r["runs"]["seeded_hac_offline_detour_c0"]["config"]["reward"] == "detour"
    assert set(seeded["planner"]) == {"stack", "sort"} and seeded["planner"]["stack"]["episodes"] == 1
    assert seeded["paired"]["against"] != "goal_pel"
    # the settings with headroom: every contender's chosen candidate on the setting's data and evaluation
    assert list(r["headroom"]) == ["held_out_goals", "failures30"]
    held, failing = r["headroom"]["held_out_goals"], r["headroom"]["failures30"]
    assert r["datasets"]["maniskill_seen_goals"]["goals"] == "seen" and r["datasets"]["maniskill_failures30"]["failure_rate"] == 0.3
    assert json.loads(h5py.File(tmp_path / "data" / "demos" / "robustness" / "stack_maniskill_failures30.h5")
                      .attrs["dthrl"])["failure_rate"] == 0.3
    for key, h in (("held_out_goals", held), ("failures30", failing)):
        free = [f"{k}_{rule}" for rule in plan.failure_rules for k in plan.failure_aware] if key == "failures30" else []
        skip = [f"{k}_{plan.deployment_rule}_skip_refused" for k in plan.skip_refused_contenders] if free else []
        assert list(h["summary"]) == [c.key for c in contenders] + free + skip  # the rule's rows: the same runs
        assert all(h["runs"][row] == h["runs"][row[:-len("_skip_refused")]] for row in skip)
        for c in contenders:
            chosen = seeded["chosen"][c.key]
            assert h["runs"][c.key] == [f"{key}_{chosen}"]  # the main tuning's choice, not retuned
            run = r["runs"][h["runs"][c.key][0]]
            assert run["dataset"].endswith(f"{h['dataset']}.h5") and run["config"] == r["runs"][chosen]["config"]
        for row in free:  # the same choice, with the failure-aware detour
            run = r["runs"][h["runs"][row][0]]
            contender, rule = row.rsplit("_", 1)
            chosen = r["runs"][seeded["chosen"][contender]]["config"]
            assert run["config"] == {**chosen, "pel_failures": rule} and chosen["pel_failures"] == "charge"
    ours = [k for k in failing["summary"] if k.startswith("goal_pel") and k != "goal_pel"]
    assert sorted(failing["paired_rows"]) == sorted(ours) and "goal_pel_norm_intended" in ours
    for paired in failing["paired_rows"].values():  # each of our rows against the best of the others, never one of ours
        assert not paired["against"].startswith("goal_pel")
    # the deployment section: goal_pel trained without failures and on the failing data with the intended rule,
    # both evaluated with and without failures; the rule picks among those not below goal_pel without failures
    deployment = r["deployment"]
    rows = ["goal_pel", "failures30_goal_pel_intended", "with_failures30_goal_pel_intended"]
    assert list(deployment["clean"]) == list(deployment["failing"]) == rows + deployment["skip_refused"]
    assert [key[:-len("_skip_refused")] for key in deployment["skip_refused"]] in ([r] for r in rows)  # the chosen, with the rule
    assert deployment["runs"]["failures30_goal_pel_intended"] == failing["runs"]["goal_pel_intended"]
    assert deployment["runs"]["goal_pel"] == seeded["runs"]["goal_pel"]
    union = r["runs"][deployment["runs"]["with_failures30_goal_pel_intended"][0]]  # the base data and the failing data
    assert union["dataset"].endswith("maniskill_with_failures30.h5") and union["config"]["pel_failures"] == "intended"
    assert r["datasets"]["maniskill_with_failures30"]["episodes"] == (r["datasets"]["maniskill"]["episodes"]
                                                                      + r["datasets"]["maniskill_failures30"]["episodes"])
    assert deployment["paired"]["goal_pel"]["difference"]["mean"] == 0 and "goal_pel" in deployment["as_good"]
    assert deployment["chosen"] in deployment["as_good"]
    for run in (run for row in rows for run in deployment["runs"][row]):
        assert {e["setting"] for e in r["evaluations"] if e["run"] == run} >= {"seeded", "seeded_failures30"}
    # the shipped seed: chosen on the tuning episodes in the symbolic backend, with and without failures
    shipped = deployment["shipped"]
    assert shipped["run"] == deployment["runs"][deployment["chosen"]][shipped["seed"]]
    tuning = "seeded_tune_failures30" + ("_skip_refused" if shipped["skip_refused"] else "")
    assert shipped["skip_refused"] == (deployment["chosen"] in deployment["skip_refused"])
    tuned = [e for e in r["evaluations"] if e["run"] == shipped["run"] and e["setting"] == tuning]
    assert {(e["backend"], e["key"]["base_seed"], e["key"]["failure_rate"]) for e in tuned} == {
        ("symbolic", settings.TUNE_BASE_SEED, 0.3)}
    held_seeds = [e["report"] for e in r["evaluations"] if e["setting"] == "seeded_held_out"]
    assert held_seeds and all(e["key"]["goals"] == "held_out" for e in r["evaluations"] if e["setting"] == "seeded_held_out")
    assert all(e["key"]["failure_rate"] == 0.3 for e in r["evaluations"] if e["setting"] == "seeded_failures30")
    # the learning curves: one per training seed of each chosen candidate, its own run, a band over seeds
    assert list(r["curves"]) == ["goal_pel", "bc_relabel", "hac_offline"]
    for key, curve in r["curves"].items():
        chosen = seeded["chosen"][key]
        assert curve["runs"] == [f"{chosen}_curve", f"{chosen}_s1_curve"] and curve["seeds"] == 2
        assert curve["steps"] and len(curve["stack"]) == len(curve["sort"]) == len(curve["both"]) == len(curve["steps"])
        assert {k: v for k, v in r["runs"][curve["runs"][1]]["config"].items() if k != "eval_every"} == {
            k: v for k, v in r["runs"][f"{chosen}_s1"]["config"].items() if k != "eval_every"}
    assert r["curves"]["hac_offline"]["steps"][-1] == 4 and r["curves"]["bc_relabel"]["steps"] == [4]
    tuned_online = [r["runs"][f"tune_hac_online_c{i}"] for i in (0, 1)]  # HAC online's candidates, on the symbolic backend
    assert [t["train_backend"] for t in tuned_online] == ["symbolic", "symbolic"]
    assert [t["config"]["updates_per_step"] for t in tuned_online] == [2, 4]
    assert seeded["runs"]["hac_online"] == ["maniskill_hac_online", "maniskill_hac_online_s1"]  # 2 seeds, each a curve
    for seed, name in enumerate(seeded["runs"]["hac_online"]):
        online = r["runs"][name]
        assert online["env_steps"] == 4 and [h["step"] for h in online["history"]] == [4]
        assert online["config"]["seed"] == seed and online["train_backend"] == ""  # ManiSkill
        assert {e["key"]["base_seed"] for e in r["evaluations"] if e["run"] == name and e["setting"] == "seeded"} == {
            settings.FRESH_BASE_SEED + settings.SCENE_OFFSET * seed}
    assert r["runs"]["maniskill_hac_online"]["control_steps"] > 0  # in ManiSkill (4 steps: seed 1 may try only inapplicable ones)
    for table in ("summary", "sampled", "symbolic"):
        assert seeded[table]["hac_online"]["both"]["success"]["seeds"] == 2
    assert seeded["online_curves"]["hac_online"]["seeds"] == 2 and seeded["online_curves"]["hac_online"]["steps"] == [4]
    demos = r["runs"]["maniskill_hac_online_demos"]  # the same choice with the dataset in its buffer
    assert demos["config"]["demos"] and demos["dataset"].endswith("maniskill.h5")
    assert {k: v for k, v in demos["config"].items() if k != "demos"} == {
        k: v for k, v in r["runs"]["maniskill_hac_online"]["config"].items() if k != "demos"}
    symbolic = [r["runs"][name] for name in seeded["runs"]["hac_online_symbolic"]]  # its best case, training_seeds of it
    assert [t["train_backend"] for t in symbolic] == ["symbolic"] * plan.training_seeds
    assert seeded["summary"]["hac_online_symbolic"]["both"]["success"]["seeds"] == plan.training_seeds  # in ManiSkill
    assert {e["setting"] for e in r["evaluations"]} <= {"seeded", "seeded_sampled", "seeded_tune", "seeded_held_out",
                                                        "seeded_failures30", "seeded_n4", "seeded_n5", "seeded_n6",
                                                        "seeded_tune_failures30", "seeded_tune_n4", "seeded_tune_n5",
                                                        "seeded_tune_n6", "seeded_skip_refused", "seeded_failures30_skip_refused",
                                                        "seeded_tune_skip_refused", "seeded_tune_failures30_skip_refused"}
    # the generalization section: the object model on the 3- and 4-cube mix, evaluated at every size
    assert json.loads(h5py.File(tmp_path / "data" / "demos" / "n4" / "sort_maniskill_n4.h5").attrs["dthrl"])["num_cubes"] == 4
    assert r["datasets"]["maniskill_n34"]["episodes"] == 8  # 2 per task and size
    assert len(r["datasets"]["maniskill_n34"]["sha256"]) == 64
    g = r["generalization"]
    assert list(g["rows"]) == ["objects", "fixed"] and g["rows"]["objects"]["runs"] == ["gen_objects"]
    assert r["runs"]["gen_objects"]["config"]["architecture"] == "objects"
    assert r["runs"]["gen_objects"]["dataset"].endswith("maniskill_n34.h5")
    assert {task: list(cells) for task, cells in g["rows"]["objects"]["cells"].items()} == {
        "stack": ["3", "4", "5", "6"], "sort": ["3", "4", "5"]}
    assert g["rows"]["fixed"]["runs"] == seeded["runs"]["goal_pel"] and list(g["rows"]["fixed"]["cells"]["stack"]) == ["3"]
    # the object checkpoint to ship: chosen on the tuning episodes (symbolic) at every size, never the reported scenes
    assert g["shipped"]["row"] == "objects" and g["shipped"]["run"] == "gen_objects"
    assert {(e["task"], e["setting"]) for e in r["evaluations"] if e["run"] == "gen_objects" and e["backend"] == "symbolic"} == {
        ("stack", "seeded_tune"), ("stack", "seeded_tune_n4"), ("stack", "seeded_tune_n5"), ("stack", "seeded_tune_n6"),
        ("sort", "seeded_tune"), ("sort", "seeded_tune_n4"), ("sort", "seeded_tune_n5")}
    six = [e for e in r["evaluations"] if e["run"] == "gen_objects" and e["setting"] == "seeded_n6"]
    assert [(e["task"], e["key"]["num_cubes"], e["report"]["episodes"]) for e in six] == [("stack", 6, 1)]
    assert g["planner"]["stack"]["6"]["success_rate"] == 1.0 and g["planner"]["sort"]["5"]["episodes"] == 1
    assert r["datasets"]["maniskill_n34_seen_goals"]["episodes"] < 8  # some 3-cube goals held out, every 4-cube one kept
    assert g["held_out"]["runs"] == ["gen_objects_seen_goals"]
    assert {e["key"]["goals"] for e in r["evaluations"] if e["run"] == "gen_objects_seen_goals"} == {"held_out"}
    text = out.read_text()
    assert "## Zero-shot to more cubes (ManiSkill, trained on N = 3 and 4)" in text
    assert "| object-centric MTGC-DT `goal_pel` (ours) | 1 |" in text and "| fixed-size MTGC-DT" in text
    assert "Held-out goals (N = 3):" in text and "the fixed-size `goal_pel` in the held-out setting" in text
    for line in ("| MTGC-DT `goal_pel` (ours) | oracle distance", "| HAC offline | symbolic model (preconditions",
                 "| BC | none |",
                 "| MLP + relabelling + PEL, data distance | data distance", "| step-filtered BC | oracle",
                 "| planner (upper bound) |", "| `seeded_filtered_bc_c1` |", "| HAC online | symbolic model",
                 "| HAC online, demonstrations in its replay buffer | symbolic model",
                 "| `tune_hac_online_c1` |", "| HAC online | 1 |",
                 "Paired by training seed", "sampled at temperature 1",
                 "## Failure reasons", "| MTGC-DT `goal_pel` (ours) | 4 |", "not installed", "### Held-out goals",
                 "### Stochastic primitives (30%)",
                 "Paired by training seed: MTGC-DT `goal_pel` (ours), failed primitives free minus",
                 "Paired by training seed: MTGC-DT `goal_pel`, lengths in cube edges, failed primitives charged as intended minus",
                 "## The shipped default: with and without failing primitives",
                 "| MTGC-DT `goal_pel` (ours), trained without failures", "### The symbolic backend against ManiSkill",
                 "### Learning curves over training seeds", "| BC + hindsight relabelling | 4 (1) |"):
        assert line in text, line
    assert "Generated" in text and "UTC" not in text and "Not yet in the record store" not in text  # no clock: the store's page
    for figure in ("comparison", "headroom", "seeded_curves", "generalization"):
        assert f"figures/{figure}.png" in text
        assert (tmp_path / "docs" / "figures" / f"{figure}.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "runs" / "results.json").read_text())
    assert saved["seeded"] == json.loads(json.dumps(r["seeded"]))
    first_text = out.read_text()

    # every piece left a record: datasets, training runs, evaluations, the planner
    from policies.experiments.records import RecordStore

    store = RecordStore(records)
    kinds = store.summary()["kinds"]
    assert kinds["train"] == len(r["runs"]) and kinds["eval"] == len(r["evaluations"]) and kinds["dataset"] == 6
    assert kinds["planner"] >= 2 and store.summary()["bytes"] < 2_000_000
    record = store.records("eval")[0]
    assert set(record["provenance"]) >= {"cpu", "cores", "software", "commit"}
    assert len(record["data"]["episodes"]["success"]) == record["key"]["seeds"] * record["key"]["episodes"]
    assert r["records"]["retrained"] == 0 and sum(r["records"]["machines"].values()) == len(r["runs"])

    # a fresh machine (no runs folder, no datasets, no checkpoints) collects, trains and evaluates nothing again ...
    import shutil

    shutil.rmtree(tmp_path / "runs")
    shutil.rmtree(tmp_path / "data")

    def refuse(*args, **kwargs):
        raise AssertionError("should have been cached")

    for name in registry.method_names():  # every method's training, through the registry
        monkeypatch.setitem(registry._METHODS, name, replace(registry.get_method(name), train=refuse))
    for module, name in ((evaluate, "evaluate_checkpoint"), (collect_module, "collect")):
        monkeypatch.setattr(module, name, refuse)
    again = results.run_reproduce(out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan, robosuite=False,
                                  bench=False, progress=False, records=records)
    assert [e["report"] for e in again["evaluations"]] == [e["report"] for e in r["evaluations"]]
    assert json.loads(json.dumps(again["seeded"])) == json.loads(json.dumps(r["seeded"]))
    assert again["datasets"]["maniskill"]["sha256"] == r["datasets"]["maniskill"]["sha256"]
    assert out.read_text() == first_text  # RESULTS.md rebuilt from the store alone, to the byte
    # --sections and --contenders: the same pieces from the same cache (nothing trained or evaluated), a page of its own
    plan.headroom = ("held_out_goals",)
    part = tmp_path / "runs" / "PART.md"
    some = {"out": str(part), "runs_dir": str(tmp_path / "runs"), "robosuite": False, "bench": False, "progress": False,
            "records": records}
    compared = results.run_reproduce(plan=plan, sections=("settings with headroom",), contenders=["goal_pel", "bc"], **some)
    assert list(compared["seeded"]["summary"]) == ["goal_pel", "bc"] and list(compared["headroom"]) == ["held_out_goals"]
    assert compared["seeded"]["summary"]["bc"] == r["seeded"]["summary"]["bc"]
    assert compared["generalization"] == {} and compared["deployment"] == {}  # the sections left out
    text = part.read_text()
    assert "| BC | none |" in text and "### Held-out goals" in text
    alone = results.run_reproduce(plan=plan, sections=("generalization",), contenders=["goal_pel"], **some)
    assert alone["generalization"] == json.loads(json.dumps(r["generalization"])) and alone["headroom"] == {}
    assert "| planner (upper bound) |" in part.read_text()
    # ... and its held-out row alone: no zero-shot rows, no sizes, nothing new to run
    held = results.run_reproduce(plan=replace(plan, generalization_zero_shot=False), sections=("generalization",),
                                 contenders=["goal_pel"], **some)
    assert list(held["generalization"]["rows"]) == ["fixed"] and "planner" not in held["generalization"]
    assert held["generalization"]["held_out"] == alone["generalization"]["held_out"]
    assert "Held-out goals (N = 3): object-centric MTGC-DT `goal_pel` (ours) trained on" in part.read_text()
    with pytest.raises(ValueError, match="unknown contenders"):
        results.run_reproduce(plan=plan, contenders=["gpt"], **some)
    # ... but other evaluation settings are not served from the store: --store-only leaves those rows out and
    # lists each with its first missing piece
    plan.seeded_eval_seeds = 2
    partial = results.run_reproduce(out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan, robosuite=False,
                                    bench=False, progress=False, records=records, store_only=True)
    missing = f"the eval record {r['seeded']['chosen']['bc']}__maniskill__stack__seeded"
    assert {"section": "main comparison", "item": "bc", "missing": missing} in partial["pending"]
    kept = {c.key: r["seeded"]["chosen"][c.key] for c in contenders}  # every tuning is kept; HAC online's rows are pending
    assert partial["seeded"]["summary"] == {} and partial["seeded"]["chosen"] == kept
    assert f"| main comparison | bc | {missing} |" in out.read_text()
    groups = partial["estimate"]["groups"]  # what is left: evaluations of 2 episodes each, priced at the recorded cost
    assert not any(g.startswith("train") for g in groups) and groups["evaluate maniskill"]["units"] % 2 == 0
    assert groups["evaluate maniskill"]["seconds"] > 0 and "### Compute still needed" in out.read_text()
    recorded = (partial["records"]["train_seconds"] + partial["records"]["eval_seconds"]) / 3600
    needed = partial["estimate"]["seconds"] / 3600
    assert (f"The whole protocol, then: {recorded:.1f} h recorded + {needed:.1f} h still needed = "
            f"{recorded + needed:.1f} h") in out.read_text()
    # a fresh clone lacks the runs folder: the checkpoints of the evaluations listed as missing retrained (a row
    # stops at its first missing evaluation: at least its first seed's), their dataset collected first
    remade = partial["estimate"]["remade"]
    first_missing = {p["missing"].split()[-1].split("__")[0] for p in partial["pending"]
                     if p["section"] == "main comparison" and p["missing"].startswith("the eval record")}
    assert set(kept.values()) <= first_missing  # each contender's row, pending at its first seed
    assert remade["collect maniskill"]["units"] >= remade["collect maniskill"]["pieces"] * plan.demo_episodes * 2
    assert "maniskill" in remade["collect maniskill"]["names"] and not first_missing - set(
        name for kind, g in remade.items() if kind.startswith("train") for name in g["names"])
    assert "A machine without it, a fresh clone, first makes" in out.read_text()
    with pytest.raises(AssertionError, match="cached"):
        results.run_reproduce(out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan, robosuite=False, bench=False,
                              progress=False, records=records)


@pytest.mark.sim
def test_reproduce_refuses_demonstrations_recorded_with_other_settings(tmp_path):
    import experiments as results
    from demos.collect import CollectionSpec, collect

    plan = _tiny_plan(tmp_path)
    spec = results.DataSpec("maniskill", "maniskill")
    path = results.demo_path(spec, "stack", plan.data_dir)
    collect(CollectionSpec("stack", episodes=1, seed=0), out=path, progress=False)  # 1 episode, the plan wants 2
    with pytest.raises(ValueError, match=r"other settings \(episodes\)"):
        results.ensure_dataset(spec, plan, plan.data_dir, progress=False)


@pytest.mark.sim  # tiny_dataset is collected in ManiSkill
def test_a_finished_training_run_is_not_repeated(tiny_dataset, tmp_path, monkeypatch):
    from dataclasses import replace

    import experiments as results
    from policies.methods import registry

    plan = results.ResultsPlan(steps=2, eval_every=2, curve_episodes=1, embed_dim=8)
    spec = results.RunSpec("maniskill_goal", "maniskill", variant="goal")
    first = results.train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False)
    assert first["steps"] == 2
    monkeypatch.setitem(registry._METHODS, "mtgc_dt", replace(registry.get_method("mtgc_dt"),
                        train=lambda *a, **k: (_ for _ in ()).throw(AssertionError("retrained"))))
    assert results.train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False) == first
    summary_path = tmp_path / "run" / "summary.json"  # a run recorded before a setting existed had its default
    older = json.loads(summary_path.read_text())
    del older["config"]["seed"]
    summary_path.write_text(json.dumps(older))
    assert results.train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False)["steps"] == 2
    plan.steps = 3  # longer training continues the run
    with pytest.raises(AssertionError, match="retrained"):
        results.train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False)


@pytest.mark.sim  # tiny_dataset is collected in ManiSkill
def test_training_runs_side_by_side_are_each_the_lone_run(tiny_dataset, tmp_path):
    from experiments import making, scheduler
    from experiments.plan import ResultsPlan, RunSpec
    from policies.methods.checkpoint import file_sha256

    specs = [RunSpec(name, "maniskill", overrides=(("seed", seed),)) for seed, name in enumerate(("a", "b"))]
    summaries = {}
    for processes in (2, 1):  # two worker processes at 1 torch thread each, then one after the other here
        plan = ResultsPlan(steps=3, embed_dim=8, train_processes=processes)
        c = scheduler.collector(plan, str(tmp_path / f"runs{processes}"), str(tmp_path / f"records{processes}"), (), False)
        c.datasets["maniskill"] = tiny_dataset
        c.store.write("dataset", "maniskill", c.dataset_key("maniskill"),
                      making.dataset_contents(tiny_dataset, file_sha256(tiny_dataset)))
        summaries[processes] = c.train_together(specs)
        assert c.store.summary()["kinds"]["train"] == 2 and [s["name"] for s in summaries[processes]] == ["a", "b"]
    for side_by_side, alone in zip(summaries[2], summaries[1]):
        assert side_by_side["config"] == alone["config"]
        assert side_by_side["final_loss"] == pytest.approx(alone["final_loss"], rel=1e-4)
    assert summaries[2][0]["final_loss"] != summaries[2][1]["final_loss"]  # each its own seed
    # --rerun of a run trained side by side: trained once, there, not deleted and trained again alone after
    c = scheduler.collector(ResultsPlan(steps=3, embed_dim=8, train_processes=2), str(tmp_path / "runs_rerun"),
                            str(tmp_path / "records_rerun"), ("a",), False)
    c.datasets["maniskill"] = tiny_dataset
    c.store.write("dataset", "maniskill", c.dataset_key("maniskill"),
                  making.dataset_contents(tiny_dataset, file_sha256(tiny_dataset)))
    assert [s.get("side_by_side") for s in c.train_together(specs)] == [2, 2]


def test_runs_side_by_side_are_each_their_lone_run_and_one_failing_stops_none_of_them(tmp_path):
    """HAC online in the symbolic backend: its actors are symbolic processes (next to free), so
    runs share the cores like any training, each in a worker process (with actor processes of its
    own where it has several actors); the same seed gives the same run side by side as alone. Each
    run is recorded as it finishes, and a failing neighbour (a negative learning rate: the optimiser
    refuses it in its worker) is raised only after the others were recorded. In a simulator HAC
    online stays alone. The one test here that starts a pool of training workers (and actor
    processes inside one of them, as the pipeline's symbolic tuning does): the others train in this
    process. Two seeds with one actor each (no actor processes: each start loads torch, seconds)
    show that each run keeps its seed and is its lone run; a third run, with two actors, that actor
    processes start inside a worker (that two actors give the same run each time: test_bc_and_hac)."""
    from experiments import scheduler
    from experiments.plan import ResultsPlan, RunSpec, acts_in_a_simulator

    def hac(name, **overrides):
        return RunSpec(name, "", "hac_online", overrides=tuple(overrides.items()), train_backend="symbolic")

    specs = [hac("h0", seed=0), hac("h1", seed=1), hac("two_actors", seed=0, actors=2)]
    summaries = {}
    for processes in (2, 1):
        plan = ResultsPlan(hac_env_steps=40, hac_actors=1, train_processes=processes, embed_dim=8)
        c = scheduler.collector(plan, str(tmp_path / f"runs{processes}"), str(tmp_path / f"records{processes}"), (), False)
        if processes == 2:
            with pytest.raises(ValueError, match="learning rate"):
                c.train_together([hac("fails", lr=-1.0), *specs])
            assert "fails" not in c.trained
            summaries[processes] = [c.trained[s.name] for s in specs]
            assert c.store.summary()["kinds"]["train"] == 3
        else:
            summaries[processes] = c.train_together(specs[:2])
            assert c.store.summary()["kinds"]["train"] == 2
    assert [s.get("side_by_side") for s in summaries[2]] == [2, 2, 2]
    two_actors = summaries[2][2]
    assert two_actors["config"]["actors"] == 2 and two_actors["env_steps"] == 40 and two_actors["updates"] > 0
    for side_by_side, alone in zip(summaries[2], summaries[1]):
        assert side_by_side["config"] == alone["config"] and side_by_side["env_steps"] == alone["env_steps"] == 40
        assert side_by_side["episodes"] == alone["episodes"] and side_by_side["control_steps"] == alone["control_steps"]
        assert side_by_side["final_loss"] == pytest.approx(alone["final_loss"], rel=1e-4)
    # each its own seed (one actor: both seeds take the same control steps here, not the same losses)
    assert summaries[2][0]["final_loss"] != pytest.approx(summaries[2][1]["final_loss"], rel=1e-3)
    assert acts_in_a_simulator(RunSpec("m", "", "hac_online"))  # ManiSkill-trained: alone
    assert not acts_in_a_simulator(specs[0])


@pytest.mark.sim  # tiny_dataset
def test_model_bench_needs_the_peer_and_says_how_to_install_it(tiny_dataset, monkeypatch):
    from policies.experiments import model_bench

    monkeypatch.setattr(model_bench, "peer_version", lambda: None)
    with pytest.raises(ValueError, match=r"pip install -e '.\[peer\]'"):
        model_bench.run_model_bench(tiny_dataset)


@pytest.mark.sim  # tiny_dataset
def test_model_bench_against_the_peer(tiny_dataset):
    pytest.importorskip("transformers")
    from policies.experiments.model_bench import BenchSettings, format_model_bench, run_model_bench

    r = run_model_bench(tiny_dataset, BenchSettings(embed_dim=16, heads=2, layers=1, batch_size=4, train_steps=3,
                                                   warmup=1, context=2, decisions=5), progress=False)
    assert set(r["models"]) == {"ours_rtg", "ours_goal_pel", "peer", "peer_gpt2_dropout"}
    for m in r["models"].values():
        assert m["train"]["tokens_per_second"] > 0 and m["latency"]["median_ms"] > 0 and m["throughput_vs_peer"] > 0
    assert r["models"]["peer"]["throughput_vs_peer"] == 1.0
    # ours computes fewer positions for the same episodes (packed rows), the peer pads every row
    assert r["models"]["ours_rtg"]["positions_per_batch"] < r["models"]["peer"]["positions_per_batch"]
    assert "peer" in format_model_bench(r)


@pytest.mark.sim
def test_eval_writes_videos_of_the_evaluated_episodes(tmp_path, capsys):
    import imageio.v2 as imageio

    from policies.cli import main

    assert main(["eval", "--task", "stack", "--episodes", "1", "--seeds", "1", "--json", "--no-progress",
                 "--video", str(tmp_path), "--video-episodes", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    videos = sorted(tmp_path.glob("*.mp4"))
    outcome = "success" if report["success_rate_mean"] else "failure"
    assert [v.name for v in videos] == [f"stack_maniskill_seed100000_{outcome}.mp4"]
    reader = imageio.get_reader(str(videos[0]))
    frames = reader.count_frames()
    assert frames > 20 and reader.get_data(0).shape == (512, 512, 3)


def test_generalization_report_says_which_targets_are_met(tmp_path):
    """The zero-shot targets per row of ours: success and ratio must both hold, at six cubes every
    training seed too; a trained size is worse than the fixed model only when its interval lies below
    that mean; the checkpoint to ship is named with its tuning scores."""
    from experiments.report import generalization_section

    def cell(success, ratio, low=None, high=None, worst=None):
        return {"success": {"mean": success, "low": success if low is None else low,
                            "high": success if high is None else high, "seeds": 5}, "optimal_ratio": ratio,
                "per_seed_success": [success if worst is None else worst] + [success] * 4}

    stack = {"3": cell(1.0, 1.0), "4": cell(0.7, 1.0, 0.6, 0.8), "5": cell(0.95, 1.1), "6": cell(0.92, 1.1, worst=0.7)}
    sort = {"3": cell(1.0, 1.0), "4": cell(1.0, 1.0), "5": cell(0.85, 1.0)}
    relative = {"3": cell(1.0, 1.0), "4": cell(1.0, 1.0), "5": cell(0.96, 1.0), "6": cell(0.93, 1.2)}
    planner = {t: {str(n): {"success_rate": 1.0} for n in range(3, 7)} for t in ("stack", "sort")}
    results = {"plan": {"seeded_eval_seeds": 5, "seeded_eval_episodes": 4}, "datasets": {},
               "generalization": {"dataset": "maniskill_n34", "trained_sizes": [3, 4],
                                  "sizes": {"stack": [3, 4, 5, 6], "sort": [3, 4, 5]}, "cross_simulator_size": 5,
                                  "rows": {"objects": {"label": "ours", "runs": ["a"] * 5,
                                                       "cells": {"stack": stack, "sort": sort}},
                                           "objects_relative": {"label": "relative", "runs": ["r"] * 5,
                                                                "cells": {"stack": relative, "sort": sort}},
                                           "fixed": {"label": "fixed", "runs": ["b"] * 5,
                                                     "cells": {"stack": {"3": cell(0.99, 1.0)}, "sort": {"3": cell(0.9, 1.0)}}}},
                                  "shipped": {"row": "objects_relative", "seed": 2, "run": "gen_objects_relative_s2",
                                              "tuning_scores": {"objects": [5.0] * 5, "objects_relative": [6.5, 6.0, 6.9,
                                                                                                           6.9, 6.0]},
                                              "out_of": 7},
                                  "planner": planner, "training": {}}}
    text = "\n".join(generalization_section(results, str(tmp_path / "R.md"), {}))
    ours = next(line for line in text.splitlines() if line.startswith("- ours: "))
    relative_line = next(line for line in text.splitlines() if line.startswith("- relative: "))
    assert "stack N = 5 95.0 [95.0, 95.0] % (target ≥ 95 %), ratio 1.10: **met**" in ours
    assert ("stack N = 6 92.0 [92.0, 92.0] % (target ≥ 90 %), worst seed 70 % (target ≥ 80 %), ratio 1.10: "
            "**not met**") in ours  # the mean is enough, one seed is not
    assert "sort N = 5 85.0 [85.0, 85.0] % (target ≥ 90 %), ratio 1.00: **not met**" in ours
    assert "stack N = 4 (trained) against the fixed model's 99.0 [99.0, 99.0] % at N = 3: **worse**" in ours
    assert "sort N = 4 (trained) against the fixed model's 90.0 [90.0, 90.0] % at N = 3: **not worse**" in ours
    assert "worst seed 93 % (target ≥ 80 %), ratio 1.20: **not met**" in relative_line  # the ratio fails it
    assert "stack N = 5 96.0 [96.0, 96.0] % (target ≥ 95 %), ratio 1.00: **met**" in relative_line
    assert not any(line.startswith("- fixed: ") for line in text.splitlines())
    assert "| fixed | 5 | 99.0 [99.0, 99.0] | n/a | n/a | n/a | 90.0 [90.0, 90.0] | n/a | n/a |" in text
    assert ("training seed 2 of relative (`gen_objects_relative_s2`), the row with the best mean and then its best seed "
            "on the tuning episodes (symbolic backend, every size, out of 7: ours: 5.00 / 5.00 / 5.00 / 5.00 / 5.00; "
            "relative: 6.50 / 6.00 / 6.90 / 6.90 / 6.00)") in text


def test_seeded_curves_figure_has_panels_only_for_curves_it_holds(tmp_path):
    """HAC online's curve alone is one panel (no empty training-step panels beside it); with the
    offline contenders' curves it is one per task plus HAC online's."""
    from matplotlib.image import imread

    from experiments.figures import plot_seeded_curves

    point = {"mean": 0.5, "low": 0.4, "high": 0.6}
    online = {"hac_online": {"seeds": 1, "steps": [10, 20], "stack": [point] * 2, "sort": [point] * 2}}
    results = {"curves": {}, "seeded": {"labels": {"hac_online": "HAC online"}, "online_curves": online}}
    alone = imread(plot_seeded_curves(results, str(tmp_path / "alone.png")))
    results["curves"] = {"goal_pel": {"seeds": 1, "steps": [1, 2], "stack": [point] * 2, "sort": [point] * 2}}
    both = imread(plot_seeded_curves(results, str(tmp_path / "both.png")))
    assert alone.shape[0] == both.shape[0]
    assert abs(both.shape[1] / alone.shape[1] - 3) < 0.05
    assert plot_seeded_curves({"curves": {}, "seeded": {"online_curves": {}}}, str(tmp_path / "none.png")) is None


def test_agreement_lines_up_shared_cells_and_marks_those_that_differ(tmp_path, capsys):
    """Two result files (two machines, say): the cells both hold, side by side; a pair that differs by
    the stated test (the exact two-sample permutation test, level 0.05, independent seeds) is apart; the command refuses
    files with nothing shared."""
    from experiments.agreement import compare_results
    from policies.cli import main
    from policies.evaluation.stats import differ, seed_interval

    def cell(per_seed):
        return {"success": seed_interval(per_seed).to_dict(), "per_seed_success": per_seed}

    def results(stack6, sort5, main_stack):
        task = {"stack": cell(main_stack), "sort": cell([1.0] * 5)}
        return {"machine": "test", "seeded": {"summary": {"goal_pel": task}},
                "generalization": {"cross_simulator_size": 5, "rows": {"objects": {"cells": {
                    "stack": {"6": cell(stack6)}, "sort": {"5": cell(sort5)}}}}}}

    a = results([0.0, 0.95, 0.95, 0.9, 0.95], [1.0] * 5, [1.0] * 5)  # one failing seed: a wide interval
    b = results([0.9, 0.95, 0.9, 0.95, 0.9], [0.5, 0.45, 0.55, 0.5, 0.5], [1.0, 0.95, 1.0, 1.0, 1.0])
    rows = {r["key"]: r for r in compare_results(a, b)}
    assert len(rows) == 4
    assert not rows[("generalization", "objects", "stack", "N=6")]["apart"]
    assert rows[("generalization", "objects", "sort", "N=5")]["apart"]
    assert not rows[("main", "goal_pel", "stack", "")]["apart"]
    assert abs(rows[("generalization", "objects", "stack", "N=6")]["difference"] - 0.17) < 1e-9
    # the test itself: 4 runs a side fully apart differ (p = 2 / 70), 3 cannot (2 / 20); paired differences that all
    # favour one side differ from 6 seeds on (2 / 64), never at 5 (2 / 32), and a noisy one does not
    assert differ([0.5, 0.6, 0.55, 0.5], [0.8, 0.85, 0.9, 0.8], paired=False)
    assert not differ([0.5, 0.6, 0.55], [0.8, 0.85, 0.9], paired=False)
    assert differ([0.5, 0.6, 0.7, 0.5, 0.6, 0.7], [0.6, 0.7, 0.8, 0.6, 0.7, 0.8], paired=True)
    assert not differ([0.5, 0.6, 0.7, 0.5, 0.6], [0.6, 0.7, 0.8, 0.6, 0.7], paired=True)
    assert not differ([0.5, 0.9, 0.1], [0.6, 0.4, 0.5], paired=True) and not differ([0.5], [0.9], paired=False)
    for name, r in (("a.json", a), ("b.json", b)):
        (tmp_path / name).write_text(json.dumps(r))
    out = tmp_path / "AGREE.md"
    assert main(["agreement", str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--out", str(out)]) == 0
    text = out.read_text()
    assert "Apart: 1 of 4." in text
    line = next(x for x in text.splitlines() if x.startswith("| generalization | objects | sort | N=5 |"))
    assert "| 100.0 [100.0, 100.0] | 50.0 [" in line and line.endswith("] * | -50.0 |")
    (tmp_path / "empty.json").write_text("{}")
    with pytest.raises(SystemExit, match="no success interval in common"):
        main(["agreement", str(tmp_path / "a.json"), str(tmp_path / "empty.json")])


def test_the_shipped_default_is_the_best_with_failures_among_rows_not_below_the_reference_without_them():
    from experiments.seeded import choose_default

    def summary(per_seed):
        return {"both": {"per_seed_success": per_seed, "success": {"mean": sum(per_seed) / len(per_seed)}}}

    reference = summary([1.0, 0.98, 1.0, 0.96, 1.0])
    clean = {"goal_pel": reference, "level": summary([1.0, 0.96, 1.0, 0.98, 1.0]),
             "worse": summary([0.80, 0.82, 0.78, 0.84, 0.80])}
    failing = {"goal_pel": summary([0.4] * 5), "level": summary([0.9] * 5), "worse": summary([0.95] * 5)}
    chosen = choose_default(reference, clean, failing)
    assert chosen["as_good"] == ["goal_pel", "level"] and chosen["chosen"] == "level"  # "worse" is best with failures
    assert chosen["paired"]["worse"]["difference"]["high"] < 0
    assert choose_default(None, clean, failing)["chosen"] is None


def test_failing_primitives_and_the_deployment_give_the_skip_refused_rule_a_row_of_its_own():
    """In a failing-primitives setting the ``skip_refused_contenders``' rows with the deployment rule
    are evaluated again with ``SkipRefused``'s rule (their own runs, nothing retrained); the
    deployment's chosen row with the rule is one more candidate, shipped with the rule when the same
    test prefers it, its seed chosen on the tuning episodes with the rule."""
    from experiments.plan import ResultsPlan, setting_named
    from experiments.seeded import run_deployment, run_headroom_setting, summarize_contender

    plan = ResultsPlan(headroom=("failures30",), headroom_contenders=("goal_pel",), headroom_seeds=2,
                       failure_aware=("goal_pel_norm",), failure_rules=("intended",),
                       skip_refused_contenders=("goal_pel_norm",), deployment_contenders=("goal_pel_norm",))
    setting = setting_named(plan, "failures30")
    keys = ("goal_pel", "goal_pel_norm")
    seeded = {"chosen": {k: f"seeded_{k}_c0" for k in keys}, "runs": {k: [f"seeded_{k}_c0", f"seeded_{k}_c0_s1"] for k in keys},
              "labels": {"goal_pel": "ours"}}
    trained, evaluated = [], []

    def rate(name, setting):  # with failures: 60 %, 80 % trained for them too, 10 points more with the rule
        if "failures30" not in setting:
            return 0.99
        return 0.6 + (0.2 if name.startswith("with_") else 0.0) + (0.1 if setting.endswith("_skip_refused") else 0.0)

    class Collector(_FakeCollector):
        def train_together(self, specs):
            trained.append([s.name for s in specs])

        def evaluate(self, name, backend, setting):
            evaluated.append((name, backend, setting))
            return [{"success_rate_mean": rate(name, setting), "normalized_score": 40.0, "optimal_ratio": 1.0,
                     "episodes": 50}] * 2

    out = run_headroom_setting(Collector(), plan, seeded, setting)
    assert list(out["summary"]) == ["goal_pel", "goal_pel_norm_intended", "goal_pel_norm_intended_skip_refused"]
    assert out["runs"]["goal_pel_norm_intended_skip_refused"] == out["runs"]["goal_pel_norm_intended"]
    assert len(trained) == 2  # the rule's row trains nothing of its own
    assert ("failures30_seeded_goal_pel_norm_c0_intended_s1", "maniskill", "seeded_failures30_skip_refused") in evaluated

    seeded["summary"] = {"goal_pel": summarize_contender([[{"success_rate_mean": 0.99, "normalized_score": 40.0,
                                                            "optimal_ratio": 1.0, "episodes": 50}] * 2] * 2)}
    evaluated.clear()
    d = run_deployment(Collector(), plan, seeded, setting)
    with_rule = "with_failures30_goal_pel_norm_intended_skip_refused"
    assert d["skip_refused"] == [with_rule] and d["chosen"] == with_rule  # as good without failures, better with them
    assert d["runs"][with_rule] == d["runs"]["with_failures30_goal_pel_norm_intended"]
    assert d["shipped"]["skip_refused"] and d["shipped"]["run"] == "with_failures30_seeded_goal_pel_norm_c0_intended"
    tuned = {s for _, backend, s in evaluated if backend == "symbolic"}
    assert tuned == {"seeded_tune_skip_refused", "seeded_tune_failures30_skip_refused"}


def test_a_dataset_rebuilt_with_other_bytes_keeps_its_earlier_builds_in_its_record(tmp_path):
    from experiments.making import with_earlier_builds
    from policies.experiments.records import RecordStore

    store = RecordStore(str(tmp_path / "records"))
    key = {"spec": {"name": "maniskill"}}
    first = store.write("dataset", "maniskill", key, with_earlier_builds({"sha256": "a" * 64, "episodes": 400}, None))
    assert first["data"]["earlier"] == []
    second = store.write("dataset", "maniskill", key, with_earlier_builds({"sha256": "b" * 64, "episodes": 400}, first))
    third = store.write("dataset", "maniskill", key, with_earlier_builds({"sha256": "c" * 64, "episodes": 400}, second))
    assert store.find("dataset", "maniskill", key)["data"]["sha256"] == "c" * 64  # the file here now
    earlier = third["data"]["earlier"]
    assert [e["sha256"] for e in earlier] == ["a" * 64, "b" * 64]  # oldest first, none lost
    assert earlier[0]["cpu"] == first["provenance"]["cpu"] and earlier[0]["created"] == first["provenance"]["created"]


def test_a_dataset_spec_without_a_union_keeps_the_key_of_the_committed_records():
    import glob

    from experiments.plan import DataSpec, ResultsPlan, headroom_settings, with_base

    committed = {}
    for path in glob.glob("results/records/dataset/*.json"):
        with open(path) as f:
            record = json.load(f)
        if "spec" in record["key"]:  # the protocol's datasets (the long-horizon study's declare their own keys)
            committed[record["name"]] = record["key"]["spec"]
    specs = [DataSpec("maniskill", "maniskill")] + [h.data for h in headroom_settings(ResultsPlan())]
    for spec in specs:
        if spec.name in committed:
            assert json.loads(json.dumps(spec.key())) == committed[spec.name], spec.name  # as a reader gets it
    assert "maniskill" in committed and "union" not in DataSpec("maniskill", "maniskill").key()
    failing = next(h for h in headroom_settings(ResultsPlan()) if h.key == "failures30")
    assert with_base(failing).key()["union"] == ("maniskill", "maniskill_failures30")
    with pytest.raises(ValueError, match="a union takes its members' mixes"):
        DataSpec("bad", "maniskill", failure_rate=0.1, union=("maniskill",))


def test_the_object_checkpoint_to_ship_is_chosen_on_tuning_episodes_row_first():
    """The row with the best mean over its seeds wins even when another row holds the best single
    seed; then that row's best seed, ties to the earlier one; only tuning settings are read."""
    from experiments.generalization import shipped_choice

    per_cell = {"a0": 0.9, "a1": 0.9, "b0": 1.0, "b1": 0.5, "c0": 0.9, "c1": 0.9}
    asked = set()

    class Collector:
        def evaluate(self, run, backend, setting, tasks):
            asked.add((backend, setting))
            return [{"success_rate_mean": per_cell[run]} for _ in tasks]

    choice = shipped_choice(Collector(), {"b": ["b0", "b1"], "a": ["a0", "a1"], "c": ["c0", "c1"]})
    assert (choice["row"], choice["seed"], choice["run"]) == ("a", 0, "a0")  # b's mean 0.75 < a's 0.9; a before c
    assert choice["tuning_scores"]["b"] == [7.0, 3.5] and choice["out_of"] == 7  # 4 stacking sizes + 3 sorting
    assert asked == {("symbolic", "seeded_tune"), *{("symbolic", f"seeded_tune_n{n}") for n in (4, 5, 6)}}


def test_noisy_perception_settings_evaluate_the_main_runs_without_training():
    """The noisy-perception settings train nothing: each contender's main-comparison runs are
    evaluated with the primitives reading targets through the sensor (controller kwarg
    ``perception``), on each training seed's own fresh scenes, the planner alongside."""
    from experiments.plan import ResultsPlan, headroom_settings
    from experiments.scheduler import eval_key
    from experiments.seeded import chosen_candidates, run_headroom_setting
    from experiments.settings import EvalSetting

    plan = ResultsPlan(headroom=("perception_low", "perception_high"), headroom_contenders=("goal_pel",))
    settings = {s.key: s for s in headroom_settings(plan)}
    assert list(settings) == ["perception_low", "perception_high"] and not any(s.retrain for s in settings.values())
    assert "5 mm depth noise, 10% dropped pixels, 10 mm calibration error" in settings["perception_high"].what
    high = EvalSetting.parse("seeded_perception_high")
    assert (high.goals, high.controller_kwargs()) == (None, {"perception": "camera_noise_high"})
    fresh = eval_key(plan, "seeded", training_seed=3)
    assert eval_key(plan, "seeded_perception_low", training_seed=3) == {**fresh, "perception": "camera_noise_low"}

    seeded = {"chosen": {"goal_pel": "seeded_goal_pel_c0"}, "runs": {"goal_pel": ["run_s0", "run_s1"]}}
    assert [c.key for c, _ in chosen_candidates(seeded, ("goal_pel",))] == ["goal_pel"]
    asked = []

    class Collector(_FakeCollector):
        def train_together(self, specs):
            raise AssertionError("nothing is trained in an evaluation-only setting")

        def checkpoints_for(self, runs, settings):  # a fresh machine's missing checkpoints, side by side, once
            asked.append(("checkpoints", tuple(runs), tuple(settings)))

        def evaluate(self, name, backend, setting):
            asked.append((name, backend, setting))
            return [{"success_rate_mean": 0.5, "normalized_score": 40.0, "optimal_ratio": 1.1, "episodes": 50}] * 2

        def planner(self, task, setting):
            asked.append(("planner", task, setting))
            return {"success_rate": 1.0}

    out = run_headroom_setting(Collector(), plan, seeded, settings["perception_high"])
    assert out["runs"]["goal_pel"] == ["run_s0", "run_s1"]
    assert asked == [("checkpoints", ("run_s0", "run_s1"), (("maniskill", "seeded_perception_high"),)),
                     ("run_s0", "maniskill", "seeded_perception_high"), ("run_s1", "maniskill", "seeded_perception_high"),
                     ("planner", "stack", "seeded_perception_high"), ("planner", "sort", "seeded_perception_high")]


def test_noisy_perception_also_runs_the_contenders_trained_for_failing_primitives():
    """Given the failing-primitives setting, an evaluation-only setting also trains the
    failure-trained rows (the base data joined with the failing data, the deployment rule: the
    shipped default's own runs for ``goal_pel_norm``) and evaluates them beside the main runs;
    our rows are paired only against the others' rows."""
    from experiments.plan import ResultsPlan, headroom_settings, setting_named
    from experiments.seeded import chosen_candidates, failure_trained_spec, run_headroom_setting

    plan = ResultsPlan(headroom=("perception_high",), headroom_contenders=("goal_pel", "mlp_pel"), headroom_seeds=2,
                       failure_trained_contenders=("goal_pel_norm", "mlp_pel"), skip_refused_contenders=("mlp_pel",))
    setting, failing = headroom_settings(plan)[0], setting_named(plan, plan.failure_trained)
    assert failing.key == "failures30" and failing.data.failure_rate == 0.3
    keys = ("goal_pel", "goal_pel_norm", "mlp_pel")
    seeded = {"chosen": {k: f"seeded_{k}_c0" for k in keys}, "runs": {k: [f"{k}_s0", f"{k}_s1"] for k in keys}}
    trained, evaluated = [], []
    success = {"goal_pel": 0.5, "mlp_pel": 0.6, "with_failures30_seeded_mlp_pel": 0.7}

    class Collector(_FakeCollector):
        def train_together(self, specs):
            trained.append(specs)

        def checkpoints_for(self, runs, settings):  # the main runs are asked for only where they are evaluated
            assert not set(runs) & {n for k in keys for n in seeded["runs"][k]} or settings == [("maniskill", setting.evaluation.name)]

        def evaluate(self, name, backend, setting):
            evaluated.append((name, setting))
            rate = next((v for k, v in success.items() if name.startswith(k)), 0.9)
            if setting.endswith("_skip_refused"):
                rate = 0.95
            return [{"success_rate_mean": rate, "normalized_score": 40.0, "optimal_ratio": 1.1, "episodes": 50}] * 2

    out = run_headroom_setting(Collector(), plan, seeded, setting, failing)
    rows = ["goal_pel_norm_with_failures30_intended", "mlp_pel_with_failures30_intended"]
    skip = "mlp_pel_with_failures30_intended_skip_refused"  # the same runs, acting with SkipRefused's rule
    assert list(out["summary"]) == ["goal_pel", "mlp_pel"] + rows + [skip]
    assert out["runs"][skip] == out["runs"][rows[1]] and out["labels"][skip].endswith(", refused actions skipped")
    assert [s for name, s in evaluated if name in out["runs"][skip]] == (["seeded_perception_high"] * 2
                                                                         + ["seeded_perception_high_skip_refused"] * 2)
    deployment_run = failure_trained_spec(failing, chosen_candidates(seeded, ("goal_pel_norm",))[0][1], "intended")
    assert deployment_run.name == "with_failures30_seeded_goal_pel_norm_c0_intended"  # the deployment section's runs
    assert deployment_run.dataset == "maniskill_with_failures30" and ("pel_failures", "intended") in deployment_run.overrides
    assert [[s.name for s in specs] for specs in trained] == [
        ["with_failures30_seeded_goal_pel_norm_c0_intended", "with_failures30_seeded_goal_pel_norm_c0_intended_s1"],
        ["with_failures30_seeded_mlp_pel_c0_intended", "with_failures30_seeded_mlp_pel_c0_intended_s1"]]
    assert out["runs"][rows[0]] == [s.name for s in trained[0]]
    assert "trained on `maniskill` + `maniskill_failures30`" in out["labels"][rows[0]]
    assert out["paired"]["against"] == skip  # the best of theirs, trained for failures too, with the rule
    assert out["paired_rows"][rows[0]]["against"] == skip


def test_a_generalization_row_stands_in_a_rebuild_whose_robosuite_cells_are_missing():
    """The cross-simulator cells are pending on their own: a store-only rebuild that lacks them
    still reports the row's ManiSkill cells and the checkpoint to ship."""
    from experiments.generalization import run_generalization
    from experiments.plan import ResultsPlan
    from policies.experiments.records import MissingRecord

    plan = ResultsPlan(generalization_rows=("objects",), generalization_seeds=2, generalization_held_out=False)
    report = {"success_rate_mean": 1.0, "normalized_score": 100.0, "optimal_ratio": 1.0, "episodes": 50,
              "per_run_success": [1.0] * 10}

    class Collector(_FakeCollector):
        store = types.SimpleNamespace(store_only=True)
        pending: list = []

        @contextlib.contextmanager
        def unless_missing(self, section, item):
            try:
                yield
            except MissingRecord as e:
                self.pending.append((section, item, e.piece))

        def train_together(self, specs):
            return [{"steps": 3000, "train_seconds": 600.0, "tokens_per_second": 4e4} for _ in specs]

        def evaluate(self, name, backend, setting, tasks):
            if backend == "robosuite":
                raise MissingRecord("no record", piece=f"the eval record {name}__robosuite")
            return [dict(report) for _ in tasks]

    collector = Collector()
    out = run_generalization(collector, plan, {}, robosuite=True)
    assert list(out["rows"]) == ["objects"] and "robosuite" not in out["rows"]["objects"]
    assert out["rows"]["objects"]["runs"] == ["gen_objects", "gen_objects_s1"]
    assert collector.pending == [("generalization", "objects in robosuite", "the eval record gen_objects__robosuite")]
    assert out["shipped"]["run"] == "gen_objects" and "planner" in out


def test_a_generalization_row_can_evaluate_another_rows_runs_with_refused_actions_skipped():
    """``objects_no_previous_action_skip_refused`` trains nothing of its own: the runs of
    ``objects_no_previous_action``, trained once, evaluated at every size with the skip rule's
    settings (their own records); chosen to ship, its file carries the rule."""
    from experiments.generalization import run_generalization
    from experiments.plan import ResultsPlan
    from experiments.scheduler import eval_key
    from experiments.settings import EvalSetting

    rows = ("objects_no_previous_action", "objects_no_previous_action_skip_refused")
    plan = ResultsPlan(generalization_rows=rows, generalization_seeds=2, generalization_held_out=False)
    assert eval_key(plan, "seeded_n6_skip_refused", 2) == {**eval_key(plan, "seeded_n6", 2), "skip_refused": True}
    assert EvalSetting.parse("seeded_tune_skip_refused").options() == {"skip_refused": True}
    trained, evaluated, asked = [], [], []

    class Collector(_FakeCollector):
        def train_together(self, specs):
            trained.append([s.name for s in specs])
            return [{"steps": 3000, "train_seconds": 600.0, "tokens_per_second": 4e4} for _ in specs]

        def train_and_evaluate(self, specs, cells):  # every run at the cells of each row that reads it
            asked.append(cells("gen_objects_no_previous_action"))
            return super().train_and_evaluate(specs, cells)

        def evaluate(self, name, backend, setting, tasks):
            evaluated.append((name, backend, setting, tasks))
            success = 1.0 if setting.endswith("skip_refused") else 0.5
            return [{"success_rate_mean": success, "normalized_score": 100.0, "optimal_ratio": 1.0, "episodes": 50,
                     "per_run_success": [success] * 10} for _ in tasks]

    out = run_generalization(Collector(), plan, {}, robosuite=False)
    runs = ["gen_objects_no_previous_action", "gen_objects_no_previous_action_s1"]
    assert trained[0] == runs  # once, though two rows read these runs
    [cells] = asked
    assert ("maniskill", "seeded_n6", ("stack",)) in cells and ("maniskill", "seeded_n6_skip_refused", ("stack",)) in cells
    assert ("symbolic", "seeded_tune_n6_skip_refused", ("stack",)) in cells  # the checkpoint to ship's scores
    assert not any(backend == "robosuite" for backend, *_ in cells) and len(cells) == len(set(cells))
    assert {("gen_objects_no_previous_action", *cell) for cell in cells} <= set(evaluated)  # the section reads them all
    assert out["rows"][rows[1]]["runs"] == out["rows"][rows[0]]["runs"] == runs
    assert out["rows"][rows[1]]["cells"]["stack"]["6"]["success"]["mean"] == 1.0
    assert out["rows"][rows[0]]["cells"]["stack"]["6"]["success"]["mean"] == 0.5
    assert ("gen_objects_no_previous_action_s1", "maniskill", "seeded_n6_skip_refused", ("stack",)) in evaluated
    assert rows[1] not in out["training"] and set(out["shipped"]["tuning_scores"]) == set(rows)
    assert ("gen_objects_no_previous_action", "symbolic", "seeded_tune_n6_skip_refused", ("stack",)) in evaluated
    assert out["shipped"]["row"] == rows[1] and out["shipped"]["skip_refused"]  # its file ships with the rule


def test_evaluations_reading_cameras_are_priced_apart():
    """A camera-perception episode costs about twice a state one in ManiSkill: the estimate keeps
    them apart, so the state evaluations still needed are not priced at the cameras' cost."""
    from experiments.costs import eval_cost_group

    assert eval_cost_group({"backend": "maniskill", "task": "stack"}) == "evaluate maniskill"
    assert eval_cost_group({"backend": "maniskill", "perception": "state"}) == "evaluate maniskill"
    assert eval_cost_group({"backend": "maniskill", "perception": "camera_noise_high"}) == \
        "evaluate maniskill with camera perception"
    assert eval_cost_group({"backend": "robosuite"}) == "evaluate robosuite"


def test_a_methods_training_is_one_declaration_that_sizes_and_prices_its_runs():
    """Each method's budget, unit and cost group come from its ``plan.TRAINING`` entry (no branch per
    method elsewhere); a method of another package that declares none trains with its defaults and
    is priced per step."""
    from dataclasses import asdict

    from experiments.costs import cost_group, work_units
    from experiments.plan import TRAINING, ResultsPlan, RunSpec, acts_in_a_simulator, run_config

    plan = ResultsPlan()
    sizes = {}
    for method, training in TRAINING.items():
        cfg = asdict(run_config(RunSpec("r", "maniskill", method), plan))
        sizes[method] = work_units(method, cfg)
        assert sizes[method] == cfg[training.units]
    assert sizes == {"mtgc_dt": plan.steps, "bc": plan.bc_steps, "hac_offline": plan.hac_updates,
                     "hac_online": plan.hac_maniskill_env_steps}
    symbolic = asdict(run_config(RunSpec("r", "", "hac_online", train_backend="symbolic"), plan))
    assert symbolic["env_steps"] == plan.hac_env_steps
    assert cost_group("hac_online", symbolic, "symbolic") == "train hac_online in symbolic"
    assert cost_group("bc", {"eval_every": 500}) == "train bc with a learning curve"
    assert cost_group("mtgc_dt", {"architecture": "objects", "eval_every": 0}) == "train mtgc_dt objects"
    assert work_units("another_packages_method", {"steps": 7, "updates": 9}) == 7
    assert acts_in_a_simulator(RunSpec("h", "", "hac_online"))
    assert not acts_in_a_simulator(RunSpec("h", "", "hac_online", train_backend="symbolic"))
    assert not acts_in_a_simulator(RunSpec("b", "maniskill", "bc"))


def test_a_section_is_declared_and_collected_with_its_own_choice_rule():
    """The page's sections are ``pipeline.SECTION_DECLARATIONS`` in ``plan.SECTIONS``' order, each
    renderer once; the main comparison picks its candidates by the choice rule its declaration
    names (``choose_candidate``: on the tuning episodes), and a section collected with another
    rule picks by that one."""
    from experiments.pipeline import SECTION_DECLARATIONS, SectionRun
    from experiments.plan import SECTIONS, ResultsPlan
    from experiments.seeded import choose_candidate

    assert tuple(s.name for s in SECTION_DECLARATIONS) == SECTIONS
    renderers = [s.render for s in SECTION_DECLARATIONS if s.render]
    assert len(set(renderers)) == len(renderers) == 7
    main = SECTION_DECLARATIONS[0]
    assert (main.name, main.key, main.choose) == ("main comparison", "seeded", choose_candidate)

    class Collector(_FakeCollector):
        progress = False

        def train_together(self, specs):
            return [{"history": []} for _ in specs]

        def evaluate(self, name, backend, setting):  # the second candidate scores higher on the tuning episodes
            rate = 0.9 if name.startswith("seeded_bc_c1") and setting == "seeded_tune" else 0.5
            return [{"success_rate_mean": rate, "normalized_score": 40.0, "optimal_ratio": 1.0, "episodes": 5}] * 2

    plan = ResultsPlan(training_seeds=2)
    run = SectionRun(Collector(), plan, robosuite=False, contenders=["bc"])
    assert main.rows(run, main.choose)["chosen"] == {"bc": "seeded_bc_c1"}
    assert main.rows(run, lambda collector, candidates: candidates[0])["chosen"] == {"bc": "seeded_bc_c0"}


def test_a_dataset_cut_from_others_is_not_priced_as_a_collection():
    """The held-out goals' datasets are subsets of recorded ones: the estimate lists them as derived
    (no simulator time), the base datasets as collections in their simulator."""
    from experiments.costs import dataset_cost_group
    from experiments.generalization import generalization_datasets
    from experiments.plan import ResultsPlan

    specs = {spec.name: spec for spec in generalization_datasets(ResultsPlan())}
    assert dataset_cost_group(specs["maniskill_n34"]) == "collect maniskill"
    assert dataset_cost_group(specs["maniskill_n34_seen_goals"]) == "derive from recorded datasets"


def test_each_seed_is_evaluated_as_soon_as_it_is_trained(tmp_path):
    """A row's seeds trained side by side are each evaluated when their run ends, before the next
    run is trained, and a recorded seed whose checkpoint is missing likewise after its retraining:
    a session that ends mid-row keeps every finished seed's evaluations."""
    from experiments.plan import ResultsPlan, RunSpec
    from experiments.scheduler import collector

    c = collector(ResultsPlan(), str(tmp_path / "runs"), str(tmp_path / "records"), (), False)
    specs = [RunSpec(f"row_s{seed}", "maniskill", "hac_online", train_backend="symbolic") for seed in range(4)]
    log = []
    c._find_train = lambda spec: {"recorded": True} if spec.name in ("row_s0", "row_s1") else None
    (tmp_path / "runs" / "train" / "row_s1").mkdir(parents=True)  # s0 trained on another machine, s1 on this one
    (tmp_path / "runs" / "train" / "row_s1" / "ckpt.pt").write_bytes(b"")

    def train(spec):
        c.trained[spec.name], c.specs[spec.name] = {"history": []}, spec
        return c.trained[spec.name]

    def side_by_side(specs, finished=None):  # runs ending one after the other
        for spec in specs:
            log.append(("train", spec.name))
            finished(spec)

    def checkpoints_for(runs, settings, finished=None):
        assert settings == [("maniskill", "seeded")]
        log.append(("retrain", "row_s0"))
        finished(c.specs["row_s0"])

    c.train, c._side_by_side, c.checkpoints_for = train, side_by_side, checkpoints_for
    c.evaluate = lambda run, backend, setting: log.append(("eval", run)) if ("eval", run) not in log else None
    c.train_and_evaluate(specs, [("maniskill", "seeded")])
    assert log == [("train", "row_s2"), ("eval", "row_s2"), ("train", "row_s3"), ("eval", "row_s3"),
                   ("eval", "row_s1"), ("retrain", "row_s0"), ("eval", "row_s0")]


def test_a_missing_checkpoint_is_retrained_only_for_an_evaluation_of_its_own_cells(tmp_path):
    """Cells given per run (the generalization rows read the same runs at different settings): a
    run whose checkpoint is missing is retrained when one of its own cells is unrecorded, not
    another run's."""
    from experiments.plan import ResultsPlan, RunSpec
    from experiments.scheduler import collector

    c = collector(ResultsPlan(), str(tmp_path / "runs"), str(tmp_path / "records"), (), False)
    for run in ("a", "b"):
        c.specs[run], c.trained[run] = RunSpec(run, "maniskill", "mtgc_dt"), {"config": {"seed": 0}}
        c.train_records[run] = {"key_sha256": run}
    cells = {"a": [("maniskill", "seeded_n6", ("stack",))], "b": [("maniskill", "seeded_n4", ("sort",))]}
    recorded = {"a__maniskill__stack__seeded_n6", "b__maniskill__stack__seeded_n4"}  # b's own cell is sort's
    c.store.find = lambda kind, name, key: {} if name in recorded else None
    retrained = []
    c._side_by_side = lambda specs, finished=None: retrained.extend(s.name for s in specs)
    c.checkpoints_for(["a", "b"], lambda run: cells[run])
    assert retrained == ["b"]


def test_wall_time_counts_pieces_that_ran_at_the_same_time_once():
    """Two jobs side by side each record their full wall time; the machine's wall time is the union of
    the pieces' spans per machine, which ends when a record is written and lasts its seconds."""
    from experiments.costs import record_span, wall_seconds

    def made(created: str, cpu: str = "AMD EPYC") -> dict:
        return {"provenance": {"created": created, "cores": 2, "cpu": cpu}}

    first = record_span(made("2026-12-24T10:00:00Z"), 600.0)  # 09:50-10:00
    beside = record_span(made("2026-12-24T10:05:00Z"), 600.0)  # 09:55-10:05, overlapping it
    later = record_span(made("2026-12-24T11:00:00Z"), 60.0)  # 10:59-11:00, apart
    inside = record_span(made("2026-12-24T10:01:00Z"), 120.0)  # 09:59-10:01, within the first two
    other_machine = record_span(made("2026-12-24T10:00:00Z", cpu="Intel Xeon"), 600.0)
    assert first[0] == "2 cores, AMD EPYC" and first[2] - first[1] == 600.0
    assert wall_seconds([first, beside, later, inside]) == 900.0 + 60.0
    assert wall_seconds([later, inside, beside, first, other_machine]) == 900.0 + 60.0 + 600.0
    assert wall_seconds([]) == 0.0
    assert record_span({"key": {}}, 10.0) is None


def test_the_old_section_commands_say_which_reproduce_options_replaced_them(capsys):
    """``python -m experiments compare|generalize`` answer like ``dthrl``: one line, exit status 2."""
    from experiments.__main__ import main

    assert main(["generalize", "--rows", "objects"]) == 2
    assert capsys.readouterr().err == ("dthrl: error: there is no command 'generalize'; did you mean "
                                       "`dthrl reproduce --sections generalization`?\n")


def test_a_section_is_named_as_the_page_names_it_or_with_dashes():
    from experiments.pipeline import section_named

    assert section_named("settings-with-headroom") == section_named("Settings with headroom") == "settings with headroom"
    assert section_named("hac_online") == "HAC online"
    with pytest.raises(ValueError, match="unknown section 'datasets'; choose from main-comparison, learning-curves"):
        section_named("datasets")


def test_a_store_only_rebuild_makes_nothing_and_prices_each_missing_piece_of_a_request(tmp_path):
    """Store-only: a row whose seeds the store holds only in part is pending at its first missing
    run; every missing run of the request is listed (and the evaluations of the recorded one, whose
    checkpoint a fresh machine retrains), nothing is trained, and the estimate prices exactly those
    pieces at the store's recorded cost per unit of their kind."""
    from dataclasses import asdict

    from experiments.costs import estimate
    from experiments.plan import ResultsPlan, RunSpec, run_config
    from experiments.scheduler import collector

    plan = ResultsPlan(hac_env_steps=40)
    records = str(tmp_path / "records")
    specs = [RunSpec(f"row_s{seed}", "", "hac_online", overrides=(("seed", seed),), train_backend="symbolic")
             for seed in range(3)]
    c = collector(plan, str(tmp_path / "runs"), records, (), False, store_only=True)
    summary = {"name": "row_s0", "method": "hac_online", "train_backend": "symbolic", "seconds": 80.0,
               "config": asdict(run_config(specs[0], plan))}
    c.store.write("train", "row_s0", c._train_key(specs[0]), {"summary": summary, "checkpoint_sha256": "abc"})
    with c.unless_missing("main comparison", "row"):
        c.train_and_evaluate(specs, [("maniskill", "seeded", ("stack",))])
    assert c.pending == [{"section": "main comparison", "item": "row", "missing": "the train record row_s1"}]
    assert [(p["kind"], p["name"]) for p in c.missing] == [("eval", "row_s0__maniskill__stack__seeded"),
                                                           ("train", "row_s1"), ("train", "row_s2")]
    assert [(p["kind"], p["name"]) for p in c.remade] == [("train", "row_s0")]
    assert not (tmp_path / "runs").exists() and c.store.summary()["kinds"] == {"train": 1}  # nothing made
    needed = estimate(c.missing, c.remade, c.store)
    trains = needed["groups"]["train hac_online in symbolic"]
    assert trains["pieces"] == 2 and trains["units"] == 80 and trains["seconds"] == pytest.approx(160.0)  # 2 s a step
    assert needed["groups"]["evaluate maniskill"]["seconds"] is None and needed["unpriced"] == ["evaluate maniskill"]
    assert needed["sections"] == {"other": {"pieces": 3, "seconds": pytest.approx(160.0), "unpriced": 1}}
    assert needed["remade"]["train hac_online in symbolic"]["seconds"] == pytest.approx(80.0)


def test_the_records_a_rebuild_did_not_read_are_named(tmp_path):
    """``records_read``: the store's records a rebuild was served, per kind, and the others by file."""
    from experiments.pipeline import records_read
    from experiments.plan import ResultsPlan
    from experiments.scheduler import collector

    c = collector(ResultsPlan(), str(tmp_path / "runs"), str(tmp_path / "records"), (), False, store_only=True)
    for name in ("a", "b"):
        c.store.write("planner", name, {"task": name}, {"report": {}})
    assert c.store.find("planner", "a", {"task": "a"}) is not None and c.store.find("planner", "c", {}) is None
    read = records_read(c)
    assert read["read"] == 1 and read["in_store"] == 2 and read["read_per_kind"] == {"planner": [1, 2]}
    assert len(read["unread"]) == 1 and read["unread"][0].startswith("planner/b__")
