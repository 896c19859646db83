"""What the records cost: the page's Records section (store, machines, commits, compute per section)
with the compute the protocol still needs, and the quoted block ``compute``."""

from __future__ import annotations

from typing import Optional

from experiments.markdown import count_of, prose, table
from experiments.plan import SECTIONS
from experiments.provenance import provenance_lines


def rows_or_settings(n: int) -> str:
    return "1 row or setting" if n == 1 else f"{n} rows or settings"


def records_section(results: dict) -> list[str]:
    r = results.get("records")
    if not r:
        return []
    wall = prose("records", "wall", wall_hours=r["wall_seconds"] / 3600) if r.get("wall_seconds") else ""
    lines = ["", prose("records", "heading"), "",
             prose("records", "intro", store=r["store"], train_hours=r["train_seconds"] / 3600,
                   eval_hours=r["eval_seconds"] / 3600) + " " + wall, "",
             *table(["training runs made on", "runs"], ([machine, str(n)] for machine, n in sorted(r["machines"].items()))),
             "", *table(["at commit", "training runs"],
                        ([f"`{commit[:12]}{'+dirty' if commit.endswith('+dirty') else ''}`", str(n)]
                         for commit, n in sorted(r["commits"].items())))]
    lines += section_compute_lines(r.get("sections") or {}, (results.get("estimate") or {}).get("sections") or {})
    if r["retrained"]:
        lines += ["", prose("records", "retrained", retrained=r["retrained"])]
    lines += provenance_lines(r.get("provenance") or {})
    return lines + estimate_lines(results.get("estimate"), r["train_seconds"] + r["eval_seconds"], r.get("wall_seconds"))


def section_compute_lines(recorded: dict, needed: dict) -> list[str]:
    """What each section cost and, given the estimate's ``needed``, still needs."""
    if not recorded and not needed:
        return []
    rows = []
    for name in [*SECTIONS, *sorted((set(recorded) | set(needed)) - set(SECTIONS))]:
        if name not in recorded and name not in needed:
            continue
        r, n = recorded.get(name, {}), needed.get(name)
        left = ""
        if n:
            left = f"{n['seconds'] / 3600:.1f} h ({count_of(n['pieces'], 'piece')}"
            left += f", {n['unpriced']} not priced yet)" if n["unpriced"] else ")"
        rows.append([name, *(f"{r.get(f'{kind}_seconds', 0.0) / 3600:.2f}" for kind in ("train", "eval", "wall")), left])
    return ["", prose("records", "sections"), "",
            *table(["section", "training h", "evaluation h", "wall h", "still needed"], rows)]


def estimate_lines(estimate: Optional[dict], recorded_seconds: float, wall_seconds: Optional[float] = None) -> list[str]:
    """The compute still needed per kind of piece, then the whole protocol's (in wall time too, at the
    records' overlap)."""
    if not estimate or not estimate["groups"]:
        return []
    rows = []
    for group, g in sorted(estimate["groups"].items()):
        cost = estimate["recorded"].get(group.replace("collect ", "evaluate "), {}).get("seconds_per_unit")
        hours = "not priced yet" if g["seconds"] is None else f"{g['seconds'] / 3600:.1f}"
        rows.append([group, str(g["pieces"]), f"{g['units']:,}", "" if cost is None else f"{cost:.3f}", hours])
    recorded, priced = recorded_seconds / 3600, estimate["seconds"] / 3600
    wall = ""
    if wall_seconds and recorded:
        wall_hours = wall_seconds / 3600
        pending_wall = priced * wall_hours / recorded  # the pieces still needed, at the records' overlap
        wall = " " + prose("records", "whole-wall", wall_hours=wall_hours, recorded=recorded, pending_wall=pending_wall,
                           total=wall_hours + pending_wall)
    unpriced = estimate["unpriced"]
    return ["", prose("records", "estimate-heading"), "", prose("records", "estimate"), "",
            *table(["kind of piece", "pieces", "units (steps, updates, macro steps or episodes)", "recorded s per unit",
                    "estimated hours"], rows),
            "", f"Priced total: {priced:.1f} h" + (f", plus {count_of(len(unpriced), 'kind')} not priced yet." if unpriced else "."),
            "", prose("records", "whole", recorded=recorded, priced=priced, total=recorded + priced, wall=wall,
                      unpriced=" and more for the kinds not priced yet" if unpriced else "")] + _remade_lines(estimate)


def _remade_lines(estimate: dict) -> list[str]:
    """What a machine without the runs folder makes first: the datasets and checkpoints the pieces read."""
    remade = estimate.get("remade") or {}
    if not remade:
        return []
    count = {kind: sum(g["pieces"] for group, g in remade.items() if group.startswith(kind))
             for kind in ("collect", "derive", "train")}
    unpriced = [group for group, g in remade.items() if g["seconds"] is None and g["units"]]
    return ["", prose("records", "remade", collected=count_of(count["collect"], "dataset"), derived=count["derive"],
                      retrained=count_of(count["train"], "recorded run"),
                      their="its checkpoint" if count["train"] == 1 else "their checkpoints",
                      hours=sum(g["seconds"] or 0.0 for g in remade.values()) / 3600,
                      unpriced=f", plus {', '.join(unpriced)} (not priced yet)" if unpriced else "")]


def compute_block(results: dict) -> list[str]:
    r, pending = results["records"], results.get("pending") or []
    machines = ", ".join(f"{machine} ({n} training runs)" for machine, n in sorted(r["machines"].items())) or "none yet"
    line = (f"Compute recorded so far: training {r['train_seconds'] / 3600:.1f} h, evaluation "
            f"{r['eval_seconds'] / 3600:.1f} h, on {machines}"
            + (f"; {r['wall_seconds'] / 3600:.1f} h of wall time, pieces that ran at the same time counted once."
               if r.get("wall_seconds") else "."))
    if pending:
        sections = sorted({p["section"].split(":")[0] for p in pending})
        line += f" Not recorded yet: {rows_or_settings(len(pending))} ({', '.join(sections)})."
    estimate = results.get("estimate")
    if estimate and estimate["groups"]:
        line += (f" Estimated compute still needed at the recorded cost per kind of piece: {estimate['seconds'] / 3600:.1f} h"
                 + (f" for the kinds priced so far ({count_of(len(estimate['unpriced']), 'kind')} with no record yet)."
                    if estimate["unpriced"] else "."))
    return [line]
