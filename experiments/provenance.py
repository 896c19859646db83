"""Provenance that matches: every figure on the page describes the weights that were evaluated.

Each evaluation record holds the SHA-256 of the checkpoint file it ran (and, since weights were
hashed, of its weights alone: ``policies.methods.checkpoint.weights_sha256``); so does its training
record. ``classify`` compares the two. The page build (``check``) then holds two rules:

- an evaluation that ran weights other than its training record's (a checkpoint retrained on a
  machine whose runs folder lacked it) is allowed only for a run declared in ``RETRAINED``: its
  row is labelled, because the training figures (curves, seconds) describe other weights;
- a cell (one run, one backend, one setting: the tasks a table combines) never mixes checkpoint
  files, unless the run is declared in ``FILES_MIXED`` and its row labelled so.

Anything else fails the build with one line naming the records. A declaration that the records no
longer need (the run was retrained, re-recorded and re-evaluated together) fails too, so a label
cannot outlive its reason. Where the files differ and one side holds no weights hash, the records
cannot prove the weights equal or not: the row is labelled ``NOT_RECORDED`` (no declaration)."""

from __future__ import annotations

import os
from collections import defaultdict
from typing import Optional

from policies.experiments.records import DEFAULT_ROOT

SAME_FILE = "same file"
SAME_WEIGHTS = "same weights"
"""Another file of the same tensors (its stored config gained a field)."""
OTHER_WEIGHTS = "other weights"
NOT_RECORDED = "weights not recorded"
"""The files differ and one record predates weight hashes: the records cannot tell."""

RETRAINED_TAG, FILES_MIXED_TAG, NOT_RECORDED_TAG = "retrained", "files mixed", "weights not recorded"
TAG_MEANINGS = {
    RETRAINED_TAG: "some of its evaluations ran a checkpoint retrained since its training record, with other "
                   "weights: its evaluation figures describe the retrained networks, its training figures (curve, "
                   "seconds) the recorded ones",
    FILES_MIXED_TAG: "one of its cells combines evaluations that ran two checkpoint files of one training run",
    NOT_RECORDED_TAG: "some of its evaluations ran a checkpoint file other than its training record's, and one of "
                      "the two records predates weight hashes: whether the weights are the same is not recorded",
}
"""The tag a row's label gains -> what it means (the page's Records section says it)."""

HAC_ONLINE_SYMBOLIC_RETRAINED = tuple(f"maniskill_hac_online_demos_symbolic{suffix}" for suffix in ("", "_s1", "_s2", "_s3"))
NO_EXPERT_RETRAINED = tuple(f"no_expert_seeded_hac_offline_c0_s{seed}" for seed in (2, 3, 4))

RETRAINED: dict[str, str] = {
    **{run: "HAC online with demonstrations, trained in the symbolic model: trained and recorded at 06:09-07:13 on "
            "2026-12-24 (commit 7b16b46e); all 6 evaluations ran a retraining at 12:42-12:58 (ad461279)"
       for run in HAC_ONLINE_SYMBOLIC_RETRAINED},
    **{run: "HAC offline on the no-expert data: recorded at 08:31 on 2026-12-24 (68389aa4); evaluated after a "
            "retraining at 08:50-08:51 (3a6c10d4), seed 2 its sort cell only" for run in NO_EXPERT_RETRAINED},
}
"""Run name -> why its evaluations ran other weights than its training record's. The honest fix is
to retrain, re-record and re-evaluate together (``REMAKE_COMMAND``), then delete the entry."""

FILES_MIXED: dict[str, str] = {
    "seeded_goal_pel_data_c0": "ManiSkill greedy: stack ran the recorded file, sort a later one (weights not recorded)",
    "seeded_mlp_pel_data_c0": "ManiSkill sampled: stack ran the recorded file, sort a later one (weights not recorded)",
    "no_expert_seeded_hac_offline_c0_s2": "stack ran the recorded weights, sort a retraining's",
    "gen_objects": "symbolic tuning at 5 cubes: stack and sort ran two files (weights not recorded)",
}
"""Run name -> which of its cells mixes two checkpoint files, and how."""

REMAKE_COMMAND = ("dthrl reproduce --no-bench --rerun 'maniskill_hac_online_demos_symbolic' "
                  "--rerun 'maniskill_hac_online_demos_symbolic__*' --rerun 'maniskill_hac_online_demos_symbolic_s[123]*' "
                  "--rerun 'no_expert_seeded_hac_offline_c0_s[234]*'")
"""Retrain, re-record and re-evaluate the runs of ``RETRAINED`` together."""

DECLARED_STORE = DEFAULT_ROOT
"""The store whose records ``RETRAINED`` and ``FILES_MIXED`` describe: in any other (a test's, a
protocol made afresh) every evaluation must match its training record with no declaration."""


class ProvenanceError(ValueError):
    """The evaluations a page reads do not match their training records (one line)."""


def classify(evaluated: dict, trained: dict) -> str:
    if evaluated.get("checkpoint_sha256") == trained.get("checkpoint_sha256"):
        return SAME_FILE
    if evaluated.get("weights_sha256") and trained.get("weights_sha256"):
        return SAME_WEIGHTS if evaluated["weights_sha256"] == trained["weights_sha256"] else OTHER_WEIGHTS
    return NOT_RECORDED


def _record_file(root: str, kind: str, name: str, key_hash: str) -> str:
    return f"{root}/{kind}/{name}__{key_hash[:16]}.json"


def _eval_file(root: str, evaluation: dict) -> str:
    from policies.experiments.records import key_sha256

    e = evaluation
    return _record_file(root, "eval", f"{e['run']}__{e['backend']}__{e['task']}__{e['setting']}", key_sha256(e["key"]))


def _named(files: list[str], most: int = 4) -> str:
    return ", ".join(files[:most]) + (f" and {len(files) - most} more" if len(files) > most else "")


def check(evaluations: list[dict], train_records: dict, root: str, retrained: Optional[dict] = None,
          files_mixed: Optional[dict] = None) -> dict[tuple, set[str]]:
    """The provenance tags of each cell the page reads ((run, backend, setting) -> ``TAG_MEANINGS``'
    keys); ``retrained``, ``files_mixed``: the declarations (default ``RETRAINED``, ``FILES_MIXED`` in
    ``DECLARED_STORE``, else none). ``ProvenanceError`` (one line naming the records) for an undeclared
    evaluation of other weights or cell of two files, or a declaration the records no longer need."""
    declared = os.path.realpath(root) == os.path.realpath(DECLARED_STORE)
    retrained = (RETRAINED if declared else {}) if retrained is None else retrained
    files_mixed = (FILES_MIXED if declared else {}) if files_mixed is None else files_mixed
    tags: dict[tuple, set[str]] = defaultdict(set)
    other: dict[str, list[str]] = defaultdict(list)
    files: dict[tuple, set] = defaultdict(set)
    for e in evaluations:
        record = train_records.get(e["run"])
        if record is None:
            continue
        cell = (e["run"], e["backend"], e["setting"])
        verdict = classify(e, record["data"])
        if verdict == OTHER_WEIGHTS:
            other[e["run"]].append(_eval_file(root, e))
            tags[cell].add(RETRAINED_TAG)
        elif verdict == NOT_RECORDED:
            tags[cell].add(NOT_RECORDED_TAG)
        files[cell].add(e.get("checkpoint_sha256"))
    mixed = sorted(cell for cell, held in files.items() if len(held) > 1)
    for cell in mixed:
        tags[cell].add(FILES_MIXED_TAG)
    problems = []
    undeclared = sorted(run for run in other if run not in retrained)
    if undeclared:
        named = [f for run in undeclared for f in other[run]]
        problems.append(f"{len(named)} evaluations ran weights other than their training record's ({_named(named)}; "
                        f"train records: {', '.join(undeclared)}) and their rows are not labelled retrained "
                        "(experiments.provenance.RETRAINED)")
    unlabelled = [" ".join(cell) for cell in mixed if cell[0] not in files_mixed]
    if unlabelled:
        problems.append(f"cells mixing two checkpoint files: {_named(unlabelled)} (experiments.provenance.FILES_MIXED)")
    read = {e["run"] for e in evaluations}
    stale = sorted(run for run in read & set(retrained) if run not in other)
    stale += sorted(run for run in read & set(files_mixed) if run not in {cell[0] for cell in mixed})
    if stale:
        problems.append(f"labels the records no longer need (remove them from experiments.provenance): {', '.join(stale)}")
    if problems:
        raise ProvenanceError("provenance: " + "; ".join(problems))
    return dict(tags)


def counts(evaluations: list[dict], train_records: dict) -> dict[str, int]:
    """How many of ``evaluations`` fall in each class of ``classify``."""
    out = {SAME_FILE: 0, SAME_WEIGHTS: 0, OTHER_WEIGHTS: 0, NOT_RECORDED: 0}
    for e in evaluations:
        record = train_records.get(e["run"])
        if record is not None:
            out[classify(e, record["data"])] += 1
    return out


def tagged(label: str, found: set[str]) -> str:
    ordered = [tag for tag in TAG_MEANINGS if tag in found]
    return f"{label} [{', '.join(ordered)}]" if ordered else label


def _same_scenes(setting: str, evaluation: str) -> bool:
    from dataclasses import replace

    from experiments.settings import EvalSetting

    plain = [replace(EvalSetting.parse(s), decoding="greedy", temperature=0.0) for s in (setting, evaluation)]
    return plain[0] == plain[1]


def label_rows(sections: dict, cell_tags: dict[tuple, set[str]], reads: set[tuple]) -> list[dict]:
    """Append to each row's label, in place, the provenance tags of the cells its section read of its
    runs (``reads``: (section, run, backend, setting)), in every section of the results; returns the
    tagged rows, {"section", "row", "tags": tag -> its runs}, for the Records section."""
    out = []

    def found(collected: tuple, runs: list[str], evaluation: str = "") -> dict[str, list[str]]:
        by_tag: dict[str, list[str]] = defaultdict(list)
        for section, run, backend, setting in sorted(reads):
            if section in collected and run in runs and (not evaluation or _same_scenes(setting, evaluation)):
                for tag in cell_tags.get((run, backend, setting), ()):
                    if run not in by_tag[tag]:
                        by_tag[tag].append(run)
        return dict(by_tag)

    def mark(section: str, row: str, holder: Optional[dict], field: str, by_tag: dict) -> None:
        if not by_tag:
            return
        if holder is not None:
            holder[field] = tagged(holder[field], set(by_tag))
        out.append({"section": section, "row": row, "tags": by_tag})

    def mark_labelled(section: str, part: dict, collected: tuple, evaluation: str = "") -> None:
        for row, runs in (part.get("runs") or {}).items():
            if row in part.get("labels", {}):
                mark(section, row, part["labels"], row, found(collected, runs, evaluation))

    mark_labelled("main comparison", sections.get("seeded") or {}, ("main comparison", "HAC online"))
    for key, setting in (sections.get("headroom") or {}).items():
        mark_labelled(f"settings with headroom, {key}", setting, ("settings with headroom",), setting["evaluation"])
    mark_labelled("deployment", sections.get("deployment") or {}, ("deployment",))
    generalization = sections.get("generalization") or {}
    for row, entry in (generalization.get("rows") or {}).items():
        mark("generalization", row, entry, "label", found(("generalization",), entry.get("runs") or []))
    held_out = generalization.get("held_out")
    if held_out and "label" in held_out:
        mark("generalization, held-out goals", held_out.get("row", ""), held_out, "label",
             found(("generalization",), held_out.get("runs") or [], "seeded_held_out"))
    cross = sections.get("cross_simulator") or {}
    mark("across simulators", "goal_pel", None, "", found(("across simulators",), cross.get("runs") or []))
    return out


def provenance_lines(provenance: dict) -> list[str]:
    """The Records section's account of provenance: evaluations per class, what each tag means, the rows carrying it."""
    if not provenance:
        return []
    n = provenance["counts"]
    lines = ["", f"Of the {sum(n.values())} evaluations read here, against their training records' checkpoints "
             f"(`experiments.provenance`): {n[SAME_FILE]} ran the same file, {n[SAME_WEIGHTS]} another file of the same "
             f"weights, {n[OTHER_WEIGHTS]} other weights, {n[NOT_RECORDED]} another file whose weights are not recorded."]
    rows = provenance["rows"]
    if rows:
        lines += ["", "Rows whose label ends in a bracket carry a provenance tag:", ""]
    for tag, meaning in TAG_MEANINGS.items():
        carrying = [r for r in rows if tag in r["tags"]]
        if carrying:
            where = "; ".join(f"{r['section']}: `{r['row']}` ({_runs(r['tags'][tag])})" for r in carrying)
            lines.append(f"- **{tag}**: {meaning}. {where}.")
    return lines


def _runs(runs: list[str]) -> str:
    return f"`{runs[0]}`" + (f" and {len(runs) - 1} more" if len(runs) > 1 else "")
