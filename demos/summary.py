"""``dthrl inspect FILE``: what a demo file or training dataset holds."""

from __future__ import annotations

from collections import Counter

import numpy as np

from demos.native import open_demo
from policies.data.dataset import QUALITIES


def inspect_file(path: str) -> dict:
    """A JSON-friendly summary of ``path`` (any demo format or a training dataset)."""
    demo = open_demo(path)
    episodes = list(demo.episodes())
    wins = [e for e in episodes if e.success]
    counts = Counter(e.quality for e in episodes)
    mean = lambda xs: float(np.mean(xs)) if len(xs) else None
    return {
        "path": path,
        "format": demo.format,
        "tasks": demo.tasks,
        "recorded_in": sorted({e.backend for e in episodes}),
        "env": demo.env_info.get("env_id") or demo.env_info.get("env"),
        "episodes": len(episodes),
        "success_rate": mean([e.success for e in episodes]),
        "qualities": {q: counts[q] for q in QUALITIES if counts[q]},
        "success_by_quality": {q: mean([e.success for e in episodes if e.quality == q]) for q in QUALITIES if counts[q]},
        "mean_macro_steps": mean([e.length for e in episodes]),
        "mean_macro_steps_on_success": mean([e.length for e in wins]),
        "mean_optimal_plan_length": mean([e.optimal_plan_length for e in episodes if e.optimal_plan_length >= 0]),
        "macro_steps_total": int(sum(e.length for e in episodes)),
        "control_steps_total": int(sum(int(e.durations.sum()) for e in episodes)),
        "description": demo.collection.get("description"),
        "num_cubes": sorted({e.num_cubes for e in episodes}),
        "initial_towers": bool(demo.collection.get("initial_towers", False)),
    }



def format_inspect(s: dict) -> str:
    fmt = lambda v, spec=".2f": "n/a" if v is None else format(v, spec)
    quality = ", ".join(f"{q} {n} ({fmt(s['success_by_quality'][q], '.0%')} success)" for q, n in s["qualities"].items())
    lines = [
        f"{s['path']}",
        f"  format                {s['format']}" + (f" ({s['env']})" if s["env"] else ""),
        f"  task                  {', '.join(s['tasks'])}",
        f"  scene                 {'/'.join(map(str, s['num_cubes']))} cubes"
        + (", starting in towers" if s["initial_towers"] else ""),
        f"  recorded in           {', '.join(s['recorded_in'])}",
        f"  episodes              {s['episodes']}",
        f"  success rate          {fmt(s['success_rate'], '.1%')}",
        f"  quality mix           {quality}",
        f"  mean macro length     {fmt(s['mean_macro_steps'])} (on successes {fmt(s['mean_macro_steps_on_success'])}, "
        f"optimal {fmt(s['mean_optimal_plan_length'])})",
        f"  steps                 {s['macro_steps_total']} macro, {s['control_steps_total']} control",
    ]
    if s["description"]:
        lines.append(f"  made as               {s['description']}")
    return "\n".join(lines)


def format_collect(r) -> str:
    """The text report of a collection or cross-simulator conversion (a ``CollectReport``)."""
    mix = ", ".join(f"{q} {n}" + (f" ({r.success_by_quality[q]:.0%} success)" if n else "")  # none: no rate
                    for q, n in r.qualities.items())
    lines = [
        f"wrote {r.out} ({r.backend}, {r.task}): {r.episodes} episodes, success {r.success_rate:.1%}",
        f"  quality mix      {mix}",
        f"  this run         {r.recorded_now} episodes in {r.seconds:.1f} s = {r.episodes_per_second:.2f} episodes/s "
        f"on {r.executor}",
    ]
    if "sizes" in r.extra:  # the rearrangement family's training dataset
        lines.append(f"  scenes           {', '.join(map(str, r.extra['sizes']))} cubes in turn; states: {r.extra['state']} "
                     f"(perception {r.extra['perception']}), true states beside them; {r.extra['macro_steps']} macro "
                     "steps with their observed action masks")
    if "reproduced" in r.extra:
        by_q = ", ".join(f"{q} {v:.1%}" for q, v in r.extra["reproduced_by_quality"].items())
        lines.append(f"  reproduced       {r.extra['reproduced']:.1%} of source outcomes ({by_q})")
    return "\n".join(lines)
