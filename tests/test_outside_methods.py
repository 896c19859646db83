"""Methods from outside the project (policies.methods.outside, docs/bring_your_own_policy.md): a
package of its own, found through its ``dthrl.methods`` entry point (a ``*.dist-info`` folder on
the path, as pip installs it), through ``--import MODULE`` or ``DTHRL_IMPORT``, trains, evaluates,
is a contender of the main comparison and records demos, each through the ``dthrl`` command's main
with the registry as a fresh process finds it (``fresh_registry``: the entry points and
``DTHRL_IMPORT`` not read yet; a fresh process each would load torch again, seconds each); a broken
plugin warns and leaves the built-in methods working. The sim tests run ``dthrl`` in processes of
their own."""

import json
import os
import subprocess
import sys

import pytest

from policies.methods.outside import imports_in

PLUGIN = '''
"""A whole method from outside dthrl: the planner's next macro-action ("plan") or the first
applicable one ("first"), as scores, so it samples at a temperature too."""
from dataclasses import dataclass

import numpy as np
import torch

from policies.core.state import decode_state
from policies.core.tasks import TASKS
from policies.methods.checkpoint import make_checkpoint, save_checkpoint
from policies.methods.registry import ContenderSpec, Method, register, setting
from policies.models.policy import GreedyStatePolicy

TASK_BY_ID = {t.task_id: t for t in TASKS.values()}


@dataclass
class TinyConfig:
    rule: str = setting("plan", "plan: the planner's next action; first: the first applicable one",
                        choices=("plan", "first"))
    seed: int = 0


class RuleScores(torch.nn.Module):
    def __init__(self, rule):
        super().__init__()
        self.rule = rule

    def forward(self, states):
        out = []
        for state in states.numpy():
            task = TASK_BY_ID[decode_state(state).task_id]
            mask = task.action_mask(state)
            scores = np.where(mask, 0.0, -1e9)
            plan = task.optimal_plan(state) if self.rule == "plan" else None
            scores[plan[0] if plan else np.flatnonzero(mask)[0]] = 5.0
            out.append(scores)
        return torch.as_tensor(np.array(out), dtype=torch.float32)


def train(cfg, out, dataset=None, *, resume=False, progress=True, evaluate_fn=None, backend="maniskill"):
    save_checkpoint(f"{out}/ckpt.pt", make_checkpoint("tinyplan", {"rule": cfg.rule, "seed": cfg.seed}, {}, None))
    return {"steps": 0, "final_loss": 0.0, "seconds": 0.0, "history": []}


def load_policy(ckpt):
    return GreedyStatePolicy(RuleScores(ckpt["config"]["rule"]))


register(Method("tinyplan", "Tiny planner", TinyConfig, train=train, load_policy=load_policy, needs_dataset=False,
                contender=ContenderSpec("tiny planner (outside)", "oracle distance (planner)",
                                        ((), (("rule", "first"),)))))
'''

SHADOW = '''
"""A plugin that tries to replace the built-in bc."""
from policies.methods import get_method, register
from policies.methods.registry import Method

bc = get_method("bc")
register(Method("bc", "not BC", bc.config_class, train=bc.train, load_policy=bc.load_policy))
'''


def _distribution(site, name: str, entry_points: dict) -> None:
    """What pip leaves in site-packages for an installed distribution: its dist-info folder."""
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    lines = "".join(f"{k} = {v}\n" for k, v in entry_points.items())
    (info / "entry_points.txt").write_text(f"[dthrl.methods]\n{lines}")


@pytest.fixture
def plugin_module(tmp_path):
    """A folder holding the plugin's module only (no distribution: --import / DTHRL_IMPORT)."""
    folder = tmp_path / "modules"
    folder.mkdir()
    (folder / "tinyplan_method.py").write_text(PLUGIN)
    return folder


@pytest.fixture
def installed_plugin(tmp_path):
    """A site folder with the plugin's module and its distribution's dthrl.methods entry point."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "tinyplan_method.py").write_text(PLUGIN)
    _distribution(site, "tinyplan_dthrl", {"tinyplan": "tinyplan_method"})
    return site


PLUGIN_MODULES = ("tinyplan_method", "shadow_bc", "my_dthrl_method")


@pytest.fixture
def fresh_registry(monkeypatch):
    """This process's method registry as a fresh ``dthrl`` process finds it: the methods registered
    so far, the entry points and ``DTHRL_IMPORT`` not read yet (they are read on the next question
    to the registry, from the ``sys.path`` and environment of then). Yields ``forget``, which puts
    it back in that state again. Everything is restored afterwards: the registry, ``sys.path``, the
    working directory, ``DTHRL_IMPORT`` (unset by ``forget``) and the plugin modules (imported or not)."""
    from policies.methods import outside, registry

    registry.method_names()  # the built-in methods registered (and the environment's plugins, if any)
    methods = dict(registry._METHODS)
    monkeypatch.setenv("DTHRL_IMPORT", "")  # recorded, so that what --import adds is undone too
    monkeypatch.setattr(sys, "path", list(sys.path))  # put back afterwards: --import may append the cwd
    monkeypatch.chdir(os.getcwd())

    def forget():
        os.environ.pop("DTHRL_IMPORT", None)  # as --import left it
        monkeypatch.setattr(registry, "_METHODS", dict(methods))
        monkeypatch.setattr(outside, "_loaded", False)
        for name in PLUGIN_MODULES:
            sys.modules.pop(name, None)

    forget()
    yield forget
    for name in PLUGIN_MODULES:
        sys.modules.pop(name, None)


def printed(args, capsys) -> str:
    """What ``dthrl ARGS`` prints, through the command's main in this process (it must succeed)."""
    from policies.cli import main

    capsys.readouterr()
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    assert status == 0, (args, status, err[-3000:])
    return out


def _dthrl() -> list[str]:
    script = os.path.join(os.path.dirname(sys.executable), "dthrl")
    return [script] if os.path.exists(script) else [sys.executable, "-c", "import sys; from policies.cli import main; "
                                                                       "sys.exit(main())"]


def run(args, path=None, cwd=None, python=False, env=None) -> subprocess.CompletedProcess:
    """``dthrl ARGS`` (``python``: ``python -c ARGS[0]``) in a fresh process with ``path`` on its
    PYTHONPATH and no DTHRL_IMPORT but ``env``'s."""
    environ = {k: v for k, v in os.environ.items() if k not in ("DTHRL_IMPORT", "PYTHONPATH")}
    environ.update(OMP_NUM_THREADS="1", **(env or {}))
    if path is not None:
        environ["PYTHONPATH"] = str(path)
    command = [sys.executable, "-c", args[0]] if python else _dthrl() + [str(a) for a in args]
    return subprocess.run(command, capture_output=True, text=True, env=environ, cwd=cwd, timeout=300)


def ok(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def eval_args(checkpoint, *extra):
    return ["eval", "--checkpoint", checkpoint, "--backend", "symbolic", "--task", "stack", "--episodes", "2",
            "--seeds", "1", "--json", "--no-progress", *extra]


# -------------------------------------------------------------------------------------------------


def test_import_options_are_read_out_of_the_command_line_anywhere():
    assert imports_in(["--import", "a", "train", "--method", "m", "--import=b,c", "--out", "x"]) == (
        ["train", "--method", "m", "--out", "x"], ["a", "b", "c"])
    assert imports_in(["eval", "--json"]) == (["eval", "--json"], [])
    for bad in (["--import"], ["--import", "--json"], ["--import="]):
        with pytest.raises(ValueError, match="--import needs a MODULE"):
            imports_in(bad)


def test_an_installed_method_trains_evaluates_and_is_a_contender(installed_plugin, tmp_path, fresh_registry,
                                                                 monkeypatch, capsys):
    import contextlib

    from experiments import ResultsPlan, run_config
    from experiments.seeded import chosen_contenders, contenders, seeded_spec
    from policies.cli import main

    alone = [c.key for c in contenders()]  # the built-in rows, the plugin's distribution not on the path
    fresh_registry()
    monkeypatch.syspath_prepend(str(installed_plugin))  # as pip leaves it: the method comes from the entry point
    run_dir = tmp_path / "run"
    summary = json.loads(printed(["train", "--method", "tinyplan", "--out", run_dir, "--json", "--no-progress"], capsys))
    assert summary["steps"] == 0 and (run_dir / "ckpt.pt").exists()
    # the planner's next action: every episode succeeds in the fewest macro steps
    report = json.loads(printed(eval_args(run_dir / "ckpt.pt"), capsys))
    assert report["episodes"] == 2 and report["success_rate_mean"] == 1.0 and report["optimal_ratio"] == 1.0

    def help_of(*command):  # what `dthrl COMMAND --help` prints
        with contextlib.suppress(SystemExit):
            main([*command, "--help"])
        return capsys.readouterr().out

    assert "--rule {plan,first}" in help_of("train", "--method", "tinyplan")  # its settings are the command's options
    assert "tinyplan" in help_of("reproduce").replace("\n", "").replace(" ", "")
    keys = [c.key for c in contenders()]
    assert "tinyplan" not in alone and keys == alone + ["tinyplan"]  # the built-in rows as they were
    (row,) = chosen_contenders(["tinyplan"])
    assert [row.label, row.information, [s.name for s in row.candidates]] == [
        "tiny planner (outside)", "oracle distance (planner)", ["seeded_tinyplan_c0", "seeded_tinyplan_c1"]]
    assert [vars(run_config(s, ResultsPlan())) for s in row.candidates] == [{"rule": "plan", "seed": 0},
                                                                           {"rule": "first", "seed": 0}]
    assert vars(run_config(seeded_spec(row.candidates[1], 2), ResultsPlan())) == {"rule": "first", "seed": 2}


def test_import_option_and_env_var_register_a_module(plugin_module, tmp_path, fresh_registry, monkeypatch, capsys):
    from policies.cli import main

    args = ["train", "--method", "tinyplan", "--no-progress", "--out"]
    # --import after the command names a file in the working directory, not on the path
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(plugin_module))])
    monkeypatch.chdir(plugin_module)
    printed(args + [tmp_path / "r1", "--import", "tinyplan_method"], capsys)
    checkpoint = tmp_path / "r1" / "ckpt.pt"
    assert checkpoint.exists()
    fresh_registry()
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(plugin_module))  # on the path, not imported: not a method
    with pytest.raises(SystemExit) as missing:
        main(args + [str(tmp_path / "r0")])
    assert missing.value.code == 2 and "invalid choice: 'tinyplan'" in capsys.readouterr().err
    # DTHRL_IMPORT names it; then, that variable gone, --import before the command, from the path, and
    # dthrl eval's worker processes import it too (--import reaches them through DTHRL_IMPORT)
    for args, env in ((eval_args(checkpoint), "json, tinyplan_method"),
                      (["--import", "tinyplan_method", *eval_args(checkpoint, "--workers", "2")], None)):
        fresh_registry()
        if env:
            monkeypatch.setenv("DTHRL_IMPORT", env)
        report = json.loads(printed(args, capsys))
        assert report["success_rate_mean"] == 1.0 and report["episodes"] == 2
    assert main(["--import", "no_such_module_for_dthrl"] + [str(a) for a in eval_args(checkpoint)]) == 2
    assert capsys.readouterr().err.strip() == ("dthrl: error: --import no_such_module_for_dthrl failed to load "
                                               "(ModuleNotFoundError: No module named 'no_such_module_for_dthrl'); "
                                               "its methods are not available")


def test_a_broken_plugin_warns_once_and_the_built_in_methods_still_work(tmp_path, tiny_macro_dataset, fresh_registry,
                                                                        monkeypatch, capsys):
    from policies.methods import get_method, method_names

    site = tmp_path / "site"
    site.mkdir()
    (site / "shadow_bc.py").write_text(SHADOW)
    (site / "tinyplan_method.py").write_text(PLUGIN)
    _distribution(site, "broken_dthrl", {"broken": "no_such_module_for_dthrl", "shadow": "shadow_bc"})
    _distribution(site, "tinyplan_dthrl", {"tinyplan": "tinyplan_method"})
    monkeypatch.syspath_prepend(str(site))
    capsys.readouterr()
    assert method_names() == ['bc', 'hac_offline', 'cql', 'hac_online', 'mtgc_dt', 'tinyplan']  # in the order the built-in modules register
    assert get_method("bc").label == "BC" and method_names() == method_names()
    warnings = capsys.readouterr().err.strip().splitlines()
    train = ["train", "--method", "bc", "--dataset", tiny_macro_dataset, "--out", tmp_path / "bc", "--steps", "2",
             "--json", "--no-progress"]
    assert json.loads(printed(train, capsys))["steps"] == 2  # the built-in bc trains
    assert len(warnings) == 2, warnings  # once each, though the registry was asked five times
    assert warnings[0].startswith("dthrl: warning: method plugin broken = no_such_module_for_dthrl "
                                  "(entry point dthrl.methods of broken_dthrl) failed to load "
                                  "(ModuleNotFoundError: No module named 'no_such_module_for_dthrl')")
    assert warnings[1].startswith("dthrl: warning: method plugin shadow = shadow_bc") and "bc, taken already" in warnings[1]


def test_collect_checkpoint_refuses_what_does_not_apply_before_any_simulator(tmp_path, capsys):
    from policies.cli import main
    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT

    common = ["collect", "--task", "stack", "--episodes", "1", "--out", str(tmp_path / "bad.h5"), "--no-progress"]
    for extra, message in ((["--checkpoint", SHIPPED_CHECKPOINT, "--noise", "0.5"], "--noise do not apply"),
                           (["--checkpoint", SHIPPED_CHECKPOINT, "--temperature", "-1"], "temperature must be >= 0"),
                           (["--temperature", "1"], "--temperature: with --checkpoint only"),
                           (["--checkpoint", SHIPPED_CHECKPOINT, "--num-cubes", "4"], "fixed-size model")):
        assert main(common + extra) == 2  # (a simulator here would fail: this test is not marked sim)
        assert message in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "bad.h5") and not os.path.exists(tmp_path / "bad.h5.parts")


@pytest.mark.sim
def test_collect_checkpoint_records_a_policy_as_native_demos(installed_plugin, tmp_path):
    import h5py

    from demos.native import open_demo
    from policies.cli import main
    from policies.data.dataset import load_dataset
    from policies.methods.checkpoint import file_sha256

    run_dir, policy_file, expert_file = tmp_path / "run", tmp_path / "policy.h5", tmp_path / "expert.h5"
    ok(run(["train", "--method", "tinyplan", "--out", run_dir, "--no-progress"], installed_plugin))
    checkpoint = run_dir / "ckpt.pt"
    common = ["collect", "--task", "stack", "--backend", "maniskill", "--episodes", "1", "--seed", "3", "--no-progress"]
    report = json.loads(ok(run(common + ["--checkpoint", checkpoint, "--out", policy_file, "--json"], installed_plugin)))
    assert report["episodes"] == 1 and report["qualities"] == {"suboptimal": 1}
    ok(run(common + ["--expert-fraction", "1", "--suboptimal-fraction", "0", "--out", expert_file], installed_plugin))

    dataset = tmp_path / "d.h5"
    assert main(["convert", "dataset", str(policy_file), "--out", str(dataset)]) == 0  # the native file reads as demos
    (episode,) = load_dataset(str(dataset)).episodes()
    (expert,) = open_demo(str(expert_file)).episodes()
    # the plugin's planner acted in ManiSkill: the expert's own plan, macro-action for macro-action
    assert episode.success and episode.quality == "suboptimal" and episode.seed == 3 and episode.backend == "maniskill"
    assert episode.actions.tolist() == expert.actions.tolist() and len(episode.actions) == 4
    with h5py.File(policy_file) as f:
        collection = json.loads(f.attrs["dthrl"])
    assert collection["kind"] == "collect_policy" and collection["method"] == "tinyplan"
    assert collection["checkpoint_sha256"] == file_sha256(str(checkpoint)) and collection["temperature"] == 0.0
    assert "expert_fraction" not in collection and collection["episodes"] == 1 and collection["seed"] == 3


def _data_dir_without_simulator(folder, dataset: str) -> str:
    """A data folder compare takes as made: demo files that record what compare would collect
    (nothing else in them: the outside method never reads them), older than the training dataset
    (``dataset``, copied in), so nothing is collected or converted."""
    import shutil
    from dataclasses import asdict

    import h5py

    from experiments import DataSpec, ResultsPlan
    from experiments.making import collection_spec
    from experiments.plan import demo_path

    spec = DataSpec("maniskill", "maniskill")
    for task in ("stack", "sort"):
        path = demo_path(spec, task, str(folder))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with h5py.File(path, "w") as f:
            f.attrs["dthrl"] = json.dumps(asdict(collection_spec(spec, task, ResultsPlan())))
        os.utime(path, (0, 0))
    os.makedirs(folder / "datasets")
    shutil.copy(dataset, folder / "datasets" / "maniskill.h5")
    return str(folder)


@pytest.mark.sim
def test_dthrl_reproduce_tunes_trains_and_evaluates_an_outside_contender(installed_plugin, tmp_path, tiny_macro_dataset):
    data = _data_dir_without_simulator(tmp_path / "data", tiny_macro_dataset)
    runs = tmp_path / "runs"
    ok(run(["reproduce", "--sections", "main-comparison", "--contenders", "tinyplan", "--headroom", "",
            "--training-seeds", "2", "--seeded-eval-seeds", "1", "--seeded-eval-episodes", "1", "--no-robosuite",
            "--no-bench", "--data-dir", data, "--runs", runs, "--records", tmp_path / "records",
            "--workers", "1", "--no-progress"], installed_plugin))
    seeded = json.loads((runs / "results.json").read_text())["seeded"]
    # tuned between its two candidates (the planner's rule wins), trained with two seeds in
    # processes of their own (which found the plugin themselves), evaluated in ManiSkill
    assert seeded["tuning"]["tinyplan"] == {"candidates": ["seeded_tinyplan_c0", "seeded_tinyplan_c1"],
                                            "chosen": "seeded_tinyplan_c0"}
    assert seeded["runs"]["tinyplan"] == ["seeded_tinyplan_c0", "seeded_tinyplan_c0_s1"]
    assert seeded["labels"]["tinyplan"] == "tiny planner (outside)"
    assert seeded["summary"]["tinyplan"]["both"]["per_seed_success"] == [1.0, 1.0]
    assert "tiny planner (outside)" in (runs / "RESULTS.md").read_text()


def _python_blocks(page: str) -> list[str]:
    import re

    return re.findall(r"```python\n(.*?)```", open(page).read(), re.S)


def test_the_docs_examples_run(tmp_path, tiny_macro_dataset, fresh_registry, monkeypatch, capsys):
    method, any_policy = _python_blocks(os.path.join(os.path.dirname(__file__), "..", "docs", "bring_your_own_policy.md"))
    package = tmp_path / "modules" / "my_dthrl_method"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text(method)
    monkeypatch.syspath_prepend(str(tmp_path / "modules"))
    run_dir = tmp_path / "linear"
    # the two commands as the page types them
    printed(["--import", "my_dthrl_method", "train", "--method", "linear_bc", "--dataset", tiny_macro_dataset,
             "--out", run_dir, "--steps", "50", "--no-progress"], capsys)
    evaluate = ["--import", "my_dthrl_method", *eval_args(run_dir / "ckpt.pt", "--temperature", "1")]
    assert json.loads(printed(evaluate, capsys))["episodes"] == 2
    exec(compile(any_policy.replace("episodes=5, seeds=4", "episodes=2, seeds=1"), "bring_your_own_policy.md", "exec"), {})
    assert capsys.readouterr().out.split() == ["1.0", "100.0"]  # the planner: every episode, in the fewest steps
