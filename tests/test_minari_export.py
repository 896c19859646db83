"""Minari export (demos.minari_export): the files load with Minari's own loader and hold our data."""

import dataclasses
import hashlib
import json
import sys

import numpy as np
import pytest

minari = pytest.importorskip("minari", reason="the minari extra is not installed (pip install 'dthrl[minari]')")
# tests.conftest.macro_episode's states count steps in an entry past STATE_BOUND; the export warns about it
pytestmark = pytest.mark.filterwarnings("ignore:.*outside the observation space:UserWarning")


def _load(monkeypatch, root, dataset_id):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return minari.load_dataset(dataset_id)


def test_export_loads_with_minari_and_equals_the_dataset(tiny_macro_dataset, tmp_path, monkeypatch):
    import policies
    from demos.minari_export import export_minari
    from policies.data.dataset import load_dataset

    root = tmp_path / "minari"
    summary = export_minari(tiny_macro_dataset, str(root))
    assert summary["ids"] == ["dthrl/stack/tiny-v0"]
    assert summary["source_sha256"] == hashlib.sha256(open(tiny_macro_dataset, "rb").read()).hexdigest()
    assert summary["datasets"]["dthrl/stack/tiny-v0"]["episodes"] == 4
    ours = load_dataset(tiny_macro_dataset).episodes()
    assert summary["episodes_outside_observation_space"] == sum(bool(np.any(np.abs(e.states) > 5.0)) for e in ours)
    json.dumps(summary)  # what `dthrl export minari --json` prints

    ds = _load(monkeypatch, root, "dthrl/stack/tiny-v0")
    assert len(ds) == ds.total_episodes == 4 and ds.total_steps == sum(e.length for e in ours)
    assert ds.observation_space.shape == (66,) and ds.action_space.n == 10
    meta = list(ds.storage.get_episode_metadata(ds.episode_indices))
    for ep, e, m in zip(ds.iterate_episodes(), ours, meta):
        assert ep.observations.dtype == np.float32 and np.array_equal(ep.observations, e.states)
        assert np.array_equal(ep.actions, e.actions) and np.array_equal(ep.rewards, e.rewards)
        assert list(ep.terminations) == [False] * (e.length - 1) + [e.success]
        assert list(ep.truncations) == [False] * (e.length - 1) + [not e.success]
        assert np.array_equal(ep.infos["duration"], np.r_[0, e.durations])
        assert np.array_equal(ep.infos["low_level_steps"], np.r_[0, np.cumsum(e.durations)])
        assert ep.infos["success"][-1] == e.success and not ep.infos["success"][:-1].any()
        assert m["seed"] == e.seed and m["quality"] == e.quality and m["task"] == "stack" and m["backend"] == "maniskill"
        assert m["success"] == e.success and m["optimal_plan_length"] == 4 and m["duration"] == int(e.durations.sum())
        assert np.array_equal(m["goal"], e.goal)
    md = ds.storage.metadata
    assert md["author"] == {"DT-HRL"} and "stack" in md["description"] and md["requirements"] == [f"dthrl=={policies.__version__}"]
    assert md["dthrl_source_sha256"] == summary["source_sha256"] and md["dthrl_code_version"].startswith("dthrl ")
    assert md["dthrl_action_names"][0] == "pick(red)" and md["dthrl_state_slices"]["goal"] == [42, 66]
    assert md["dthrl_qualities"] == {"expert": 1, "suboptimal": 2, "random": 1}
    assert ds.spec.env_spec.id == "DTHRL-Stack-v0" and ds.spec.env_spec.kwargs == {"task": "stack", "backend": "maniskill"}


def test_recover_environment_is_the_hierarchical_env(tiny_macro_dataset, tmp_path, monkeypatch):
    """No simulator: the env's controller is a stand-in (the sim test below builds the real one)."""
    from demos.minari_export import export_minari
    from policies.core import hier_env

    made = []

    class Stub:
        def close(self):
            pass

    monkeypatch.setattr(hier_env, "make_controller", lambda backend, task, **kw: made.append((backend, task.name)) or Stub())
    export_minari(tiny_macro_dataset, str(tmp_path), dataset_id="mine/run-v3")
    ds = _load(monkeypatch, tmp_path, "mine/stack/run-v3")
    env = ds.recover_environment()
    assert env.spec.id == "DTHRL-Stack-v0" and isinstance(env.unwrapped, hier_env.HierarchicalEnv)
    assert env.observation_space == ds.observation_space and env.action_space == ds.action_space
    assert ds.recover_environment(eval_env=True, backend="robosuite").spec.id == "DTHRL-Stack-v0"
    assert made == [("maniskill", "stack"), ("robosuite", "stack")]
    env.close()


def test_both_tasks_give_one_dataset_each(tmp_path, monkeypatch):
    from demos.minari_export import export_minari
    from policies.data.dataset import write_dataset
    from tests.conftest import macro_episode

    def sort_episode(length, success, seed, backend):
        e = macro_episode(length, success, "expert", seed, action=6)
        e.states[:, 0:2] = [0.0, 1.0]
        return dataclasses.replace(e, task="sort", task_id=1, backend=backend)

    eps = [macro_episode(3, True, "expert", 0), sort_episode(4, False, 1, "robosuite"), macro_episode(5, True, "random", 2),
           sort_episode(2, True, 3, "robosuite")]
    path = str(tmp_path / "mixed.h5")
    write_dataset(path, eps)
    summary = export_minari(path, str(tmp_path / "m"))
    assert summary["ids"] == ["dthrl/sort/mixed-v0", "dthrl/stack/mixed-v0"]
    stack = _load(monkeypatch, tmp_path / "m", "dthrl/stack/mixed-v0")
    sort = _load(monkeypatch, tmp_path / "m", "dthrl/sort/mixed-v0")
    assert [len(e) for e in stack] == [3, 5] and [len(e) for e in sort] == [4, 2]
    assert sort.spec.env_spec.id == "DTHRL-Sort-v0" and sort.spec.env_spec.kwargs["backend"] == "robosuite"
    assert [m["source_index"] for m in sort.storage.get_episode_metadata(sort.episode_indices)] == [1, 3]
    assert list(sort[0].truncations) == [False, False, False, True] and not sort[0].terminations.any()


def test_each_scene_size_gets_its_own_dataset_and_env(tmp_path, monkeypatch):
    from demos.minari_export import export_minari
    from policies.data.dataset import write_dataset
    from tests.test_scenes import _symbolic_episode

    eps = [_symbolic_episode("stack", 5, 0), _symbolic_episode("stack", 5, 1, initial_towers=True),
           _symbolic_episode("sort", 4, 2), _symbolic_episode("stack", 5, 3)]
    path = str(tmp_path / "sizes.h5")
    write_dataset(path, eps)
    summary = export_minari(path, str(tmp_path / "m"))
    assert summary["ids"] == ["dthrl/sort4/sizes-v0", "dthrl/stack5/sizes-v0", "dthrl/stack5-towers/sizes-v0"]
    stack5 = _load(monkeypatch, tmp_path / "m", "dthrl/stack5/sizes-v0")
    towers = _load(monkeypatch, tmp_path / "m", "dthrl/stack5-towers/sizes-v0")
    sort4 = _load(monkeypatch, tmp_path / "m", "dthrl/sort4/sizes-v0")
    assert [m["source_index"] for m in stack5.storage.get_episode_metadata(stack5.episode_indices)] == [0, 3]
    assert stack5.observation_space.shape == (349,) and stack5.action_space.n == 16 and sort4.action_space.n == 13
    assert np.array_equal(towers[0].observations, eps[1].states) and np.array_equal(towers[0].actions, eps[1].actions)
    assert towers.spec.env_spec.kwargs == {"task": "stack", "backend": "maniskill", "num_cubes": 5, "initial_towers": True,
                                          "state_layout": "objects"}
    md = sort4.storage.metadata
    assert md["dthrl_num_cubes"] == 4 and not md["dthrl_initial_towers"] and md["dthrl_state_layout"] == "objects"
    assert md["dthrl_action_names"][-1] == "put_down(table)" and len(md["dthrl_action_names"]) == 13
    assert md["dthrl_state_slices"]["cube0/present"] == [7, 8] and md["dthrl_state_slices"]["cube_token_stride"] == 45
    env = towers.recover_environment(backend="symbolic")  # Minari's own loader builds the scene it holds
    try:
        assert env.observation_space == towers.observation_space and env.action_space == towers.action_space
        obs, info = env.reset(seed=1)
        assert np.array_equal(obs, eps[1].states[0])  # the same start: a tower of 5 cubes seeded as recorded
    finally:
        env.close()


def test_existing_dataset_refused_unless_overwrite(tiny_macro_dataset, tmp_path, monkeypatch):
    from demos.minari_export import export_minari

    export_minari(tiny_macro_dataset, str(tmp_path), dataset_id="x-v0")
    with pytest.raises(ValueError, match="exists.*overwrite"):
        export_minari(tiny_macro_dataset, str(tmp_path), dataset_id="x-v0")
    export_minari(tiny_macro_dataset, str(tmp_path), dataset_id="x-v0", overwrite=True)
    assert len(_load(monkeypatch, tmp_path, "dthrl/stack/x-v0")) == 4
    with pytest.raises(ValueError, match="malformed"):
        export_minari(tiny_macro_dataset, str(tmp_path), dataset_id="bad id!")


def test_without_minari_one_line_hint(tiny_macro_dataset, tmp_path, monkeypatch):
    from demos.minari_export import export_minari

    monkeypatch.setitem(sys.modules, "minari", None)  # import minari raises ImportError
    with pytest.raises(ValueError, match=r"pip install 'dthrl\[minari\]'") as err:
        export_minari(tiny_macro_dataset, str(tmp_path))
    assert "\n" not in str(err.value) and not (tmp_path / "dthrl").exists()


@pytest.mark.sim
def test_recovered_environment_resets_and_steps(tiny_macro_dataset, tmp_path, monkeypatch):
    from demos.minari_export import export_minari

    export_minari(tiny_macro_dataset, str(tmp_path))
    env = _load(monkeypatch, tmp_path, "dthrl/stack/tiny-v0").recover_environment()
    try:
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs) and info["task"] == "stack"
        obs, reward, terminated, truncated, info = env.step(1)  # pick(green)
        assert env.observation_space.contains(obs) and info["duration"] > 0 and not terminated
    finally:
        env.close()
