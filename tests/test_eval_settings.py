"""Evaluation settings are typed values whose names are the record store's strings byte for byte
(``experiments.settings.EvalSetting``): no record is orphaned by the typing, and no setting has two
names."""

import glob
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _store_settings() -> set[str]:
    """Every setting name of the committed store's evaluation and planner records (the last part of
    a record's name before its key hash: ``<run>__<backend>__<task>__<setting>``), the long-horizon
    study's aside (its names end in the scene size, ``n8``)."""
    names = set()
    for kind in ("eval", "planner"):
        for path in glob.glob(os.path.join(ROOT, "results", "records", kind, "*.json")):
            if os.path.basename(path).startswith("long_horizon_"):  # the study names its own (long_horizon.eval_piece)
                continue
            names.add(os.path.basename(path).rsplit("__", 1)[0].split("__")[-1])
    return names


def test_every_setting_name_in_the_store_parses_and_renders_back_byte_for_byte():
    from experiments.settings import EvalSetting

    names = _store_settings()
    assert len(names) >= 28, sorted(names)  # every kind of setting the page reads
    for name in sorted(names):
        assert EvalSetting.parse(name).name == name


def test_each_field_has_its_part_of_the_name_and_its_record_key():
    from experiments.settings import EvalSetting

    assert EvalSetting().name == "seeded" and EvalSetting().options() == {}
    s = EvalSetting(split="tune", num_cubes=6, decoding="skip_refused")
    assert s.name == "seeded_tune_n6_skip_refused" and s.options() == {"num_cubes": 6, "skip_refused": True}
    assert EvalSetting(failure_rate=0.3).name == "seeded_failures30"
    assert EvalSetting(perception="low").options() == {"perception": "camera_noise_low"}
    assert EvalSetting(split="held_out").options() == {"goals": "held_out"}
    assert EvalSetting(temperature=1.0).name == "seeded_sampled"
    assert EvalSetting(split="tune").size(10, 5, 50, training_seed=3) == (1, 50, 900_000)
    assert EvalSetting().size(10, 5, 50, training_seed=3) == (10, 5, 3_300_000)


@pytest.mark.parametrize("bad", ["seeded_n3", "seeded_failures5", "tune", "seeded_skip_refused_tune", "seeded_perception_mid"])
def test_a_string_that_is_no_setting_name_is_refused(bad):
    from experiments.settings import EvalSetting

    with pytest.raises(ValueError):
        EvalSetting.parse(bad)


def test_every_evaluation_record_key_is_what_its_setting_asks_for():
    """The options in each committed evaluation record's key are its setting's ``options()`` (and its
    temperature the setting's), so the typed settings find every record they found as strings."""
    import json

    from experiments.settings import EvalSetting

    sizes = {"run", "train", "backend", "task", "episodes", "seeds", "base_seed", "temperature"}
    for path in glob.glob(os.path.join(ROOT, "results", "records", "eval", "*.json")):
        with open(path) as f:
            record = json.load(f)
        setting = EvalSetting.parse(record["name"].split("__")[-1])
        key = record["key"]
        assert {k: v for k, v in key.items() if k not in sizes} == setting.options(), path
        assert key.get("temperature", 0.0) == setting.temperature, path
