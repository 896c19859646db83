"""The committed record store (``policies.experiments.records``): validation, atomic writes, several writers."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from policies.experiments.records import (
    EPISODE_COLUMNS,
    RecordError,
    RecordStore,
    episode_columns,
    episode_runs,
    validate,
)


def _eval_data(episodes: int = 3) -> dict:
    columns = {"run": [0] * episodes, "seed": list(range(episodes)), "success": [True] * episodes,
               "macro_steps": [6] * episodes, "optimal_steps": [6] * episodes, "control_steps": [300] * episodes,
               "inapplicable_steps": [0] * episodes, "failure": [None] * episodes}
    return {"episodes": columns, "seconds": 1.5, "checkpoint_sha256": "ab" * 32}


def test_a_record_round_trips_with_its_provenance(tmp_path):
    store = RecordStore(str(tmp_path))
    key = {"run": "r", "backend": "maniskill", "episodes": 3}
    written = store.write("eval", "r__maniskill__stack__seeded", key, _eval_data())
    found = store.find("eval", "r__maniskill__stack__seeded", key)
    assert found["data"] == written["data"] and found["key"] == key
    assert found["provenance"]["cores"] >= 1 and "torch" in found["provenance"]["software"]
    assert store.find("eval", "r__maniskill__stack__seeded", {**key, "episodes": 4}) is None  # another key
    assert store.find("eval", "other", key) is None
    # --rerun: a matching name is not served
    assert RecordStore(str(tmp_path), rerun=("r__*",)).find("eval", "r__maniskill__stack__seeded", key) is None


def test_episode_outcomes_survive_the_columns():
    from policies.evaluation.metrics import EpisodeOutcome, summarize_runs

    runs = [[EpisodeOutcome(5, True, 7, 6, 420, 1), EpisodeOutcome(6, False, 30, 6, 900, 12, True)],
            [EpisodeOutcome(1005, False, 30, 5, 800, 3, False)]]
    columns = episode_columns(runs)
    assert set(columns) == set(EPISODE_COLUMNS) and columns["failure"] == [None, "looping", "step_limit"]
    back = episode_runs(json.loads(json.dumps(columns)))
    assert back == runs
    assert summarize_runs("stack", "maniskill", back, 1.0) == summarize_runs("stack", "maniskill", runs, 1.0)


@pytest.mark.parametrize("damage, message", [
    (lambda r: r.update(schema="other/1"), "not a dthrl.record/1 record"),
    (lambda r: r.update(kind="weights"), "unknown kind"),
    (lambda r: r["key"].update(episodes=99), "key_sha256 does not match"),
    (lambda r: r["data"].pop("seconds"), "missing field 'seconds'"),
    (lambda r: r["data"]["episodes"]["success"].append(True), "columns of different lengths"),
    (lambda r: r["data"]["episodes"]["success"].__setitem__(0, 1), "episode column 'success'"),
    (lambda r: r["provenance"].pop("commit"), "missing field 'commit'"),
])
def test_a_malformed_record_is_refused_with_one_line_naming_the_file(tmp_path, damage, message):
    store = RecordStore(str(tmp_path))
    key = {"run": "r"}
    path = store.write("eval", "r", key, _eval_data())["path"]
    record = json.loads(open(path).read())
    damage(record)
    with open(path, "w") as f:
        json.dump(record, f)
    with pytest.raises(RecordError, match=message) as err:
        store.records()
    assert str(err.value).startswith(path) and "\n" not in str(err.value)


def test_a_torn_or_foreign_file_is_refused(tmp_path):
    store = RecordStore(str(tmp_path))
    os.makedirs(tmp_path / "train")
    (tmp_path / "train" / "x__0.json").write_text('{"schema": "dthrl.record/1", "kind": "tr')
    with pytest.raises(RecordError, match=r"x__0.json: not JSON"):
        store.records("train")
    (tmp_path / "train" / "x__0.json").write_text("[1, 2]")
    with pytest.raises(RecordError, match="not a record"):
        store.records("train")
    with pytest.raises(RecordError, match="f.json: missing field 'kind'"):
        validate({"schema": "dthrl.record/1"}, "f.json")


_WRITER = """
import sys
from policies.experiments.records import RecordStore
store, name, count, size = RecordStore(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
for i in range(count):
    key = {"piece": i % 3 if size else i}
    store.write("bench", f"{name}_{i % 3 if size else i}", key, {"result": {"writer": name, "i": i, "pad": "x" * size}})
    if i == 0:
        print("started", flush=True)
"""


def _writer(root, name: str, count: int, size: int = 0) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _WRITER, str(root), name, str(count), str(size)],
                            stdout=subprocess.PIPE, text=True)


def test_kill_9_mid_write_leaves_the_old_record_or_the_new_one(tmp_path):
    # a writer replacing three large records over and over, killed while it writes
    writer = _writer(tmp_path, "big", 100_000, size=2_000_000)
    assert writer.stdout.readline().strip() == "started"
    time.sleep(0.5)
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    store = RecordStore(str(tmp_path))
    records = store.records("bench")  # every file whole and valid (RecordError otherwise)
    assert 1 <= len(records) <= 3 and all(len(r["data"]["result"]["pad"]) == 2_000_000 for r in records)
    leftovers = [f for f in os.listdir(tmp_path / "bench") if not f.endswith(".json") or f.startswith(".tmp-")]
    assert all(f.startswith(".tmp-") for f in leftovers)  # at most the killed write's temporary file, never read


def test_two_writers_never_lose_each_others_records(tmp_path):
    writers = [_writer(tmp_path, name, 40) for name in ("a", "b")]
    for w in writers:
        assert w.wait(timeout=120) == 0
    names = sorted(r["name"] for r in RecordStore(str(tmp_path)).records("bench"))
    assert names == sorted(f"{w}_{i}" for w in ("a", "b") for i in range(40))


def test_dthrl_records_counts_the_store_and_refuses_a_bad_record_in_one_line(tmp_path, capsys):
    from policies.cli import main

    store = RecordStore(str(tmp_path))
    store.write("eval", "r", {"run": "r"}, _eval_data())
    assert main(["records", "--records", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "1 records" in out and "kind     eval: 1" in out
    (tmp_path / "eval" / "bad__0.json").write_text("{}")
    assert main(["records", "--records", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad__0.json" in err
