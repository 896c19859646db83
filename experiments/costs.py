"""What the protocol's pieces cost: each kind of piece priced at the seconds per work unit its records
took, the wall time records covered, and the compute a store-only rebuild found missing (``estimate``)."""

from __future__ import annotations

import datetime
from typing import Optional

from experiments.plan import TASK_ORDER, ResultsPlan, training
from policies.experiments.records import CREATED_FORMAT, RecordStore


def cost_group(method: str, config: dict, train_backend: str = "") -> str:
    """Which kind of training run a config is, for the compute estimate: runs of one group cost about
    the same per ``work_units`` (the object model's steps cost more; a learning curve adds its
    simulator episodes; an online method's macro steps cost what its simulator does)."""
    if training(method).online:
        return f"train {method} in {train_backend or 'maniskill'}"
    kind = " objects" if config.get("architecture") == "objects" else ""
    curve = " with a learning curve" if config.get("eval_every") else ""
    return f"train {method}{kind}{curve}"


def work_units(method: str, config: dict) -> int:
    """A training run's size in its method's units (``plan.TRAINING``: steps, updates, macro steps)."""
    return int(config.get(training(method).units, 0))


def own_seconds(summary: dict) -> float:
    """A training run's wall seconds as its share of the cores (divided by the runs beside it)."""
    return summary.get("seconds", 0.0) / summary.get("side_by_side", 1)


def dataset_units(spec, plan: ResultsPlan) -> int:
    """The simulator episodes that make dataset ``spec`` (none for a subset or union of others' files)."""
    return 0 if spec.source or spec.union else plan.demo_episodes * len(TASK_ORDER) * len(spec.sizes)


def dataset_cost_group(spec) -> str:
    return "derive from recorded datasets" if spec.source or spec.union else f"collect {spec.backend}"


def eval_cost_group(key: dict) -> str:
    """The kind of an evaluation: per backend, apart where the primitives read rendered cameras."""
    cameras = key.get("perception", "state") != "state"
    return f"evaluate {key['backend']}" + (" with camera perception" if cameras else "")


def recorded_costs(store: RecordStore) -> dict[str, dict]:
    """Per kind of piece: the seconds and work units its records took, and their ratio."""
    totals: dict[str, list] = {}
    for record in store.records("train"):
        summary = record["data"]["summary"]
        method, cfg = summary.get("method", "mtgc_dt"), summary["config"]
        entry = totals.setdefault(cost_group(method, cfg, summary.get("train_backend", "")), [0.0, 0])
        entry[0] += own_seconds(summary)
        entry[1] += work_units(method, cfg)
    for record in store.records("eval"):
        entry = totals.setdefault(eval_cost_group(record["key"]), [0.0, 0])
        entry[0] += record["data"]["seconds"]
        entry[1] += len(record["data"]["episodes"]["success"])
    return {group: {"seconds": sec, "units": units, "seconds_per_unit": sec / units if units else None}
            for group, (sec, units) in sorted(totals.items())}


def estimate(missing: list[dict], remade: list[dict], store: RecordStore) -> dict:
    """The compute still needed for the ``missing`` pieces, each at the recorded cost per unit of its
    kind (a demonstration episode at an evaluation episode's); ``remade``: what a machine without the runs
    folder makes first. Per kind and section; a kind with no record yet is unpriced."""
    costs = recorded_costs(store)
    groups, sections = _priced(missing, costs)
    remade_groups, _ = _priced(remade, costs)
    return {"groups": groups, "sections": sections, "seconds": sum(g["seconds"] or 0.0 for g in groups.values()),
            "unpriced": sorted(group for group, g in groups.items() if g["seconds"] is None and g["units"]),
            "remade": remade_groups, "recorded": costs}


def _priced(pieces: list[dict], costs: dict) -> tuple[dict, dict]:
    groups: dict[str, dict] = {}
    sections: dict[str, dict] = {}
    for piece in pieces:
        priced = costs.get(piece["group"].replace("collect ", "evaluate "), {}).get("seconds_per_unit")
        seconds = 0.0 if not piece["units"] else None if priced is None else priced * piece["units"]
        group = groups.setdefault(piece["group"], {"pieces": 0, "units": 0, "seconds": 0.0, "names": []})
        group["pieces"] += 1
        group["names"].append(piece["name"])
        group["units"] += piece["units"]
        group["seconds"] = None if seconds is None or group["seconds"] is None else group["seconds"] + seconds
        section = sections.setdefault(piece["section"] or "other", {"pieces": 0, "seconds": 0.0, "unpriced": 0})
        section["pieces"] += 1
        section["seconds"] += seconds or 0.0
        section["unpriced"] += seconds is None
    return groups, sections


def record_span(record: dict, seconds: float) -> Optional[tuple[str, float, float]]:
    """When a record's piece ran: (machine, start, end), from its write time and ``seconds``."""
    p = record.get("provenance")
    if not p:
        return None
    end = datetime.datetime.strptime(p["created"], CREATED_FORMAT).replace(tzinfo=datetime.timezone.utc).timestamp()
    return f"{p['cores']} cores, {p['cpu']}", end - seconds, end


def wall_seconds(spans: list) -> float:
    """The wall time ``spans`` cover per machine, pieces that ran at once counted once."""
    total, by_machine = 0.0, {}
    for machine, start, end in spans:
        by_machine.setdefault(machine, []).append((start, end))
    for intervals in by_machine.values():
        covered_to = None
        for start, end in sorted(intervals):
            if covered_to is None or start > covered_to:
                total += end - start
                covered_to = end
            elif end > covered_to:
                total += end - covered_to
                covered_to = end
    return total
