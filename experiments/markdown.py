"""The pieces every page of the results protocol is made of: Markdown tables, the tables of
contenders' summaries with their planner row (``summary_table`` and its columns), the cells, and the
fixed prose of ``experiments/templates`` (``prose``): named paragraphs, each after a ``<!-- name -->``
line, whose ``{field}`` places ``str.format_map`` fills; a paragraph's line breaks are spaces."""

from __future__ import annotations

import functools
import os
import re
from typing import Callable, Iterable, Optional, Sequence

from policies.evaluation.stats import Interval

TEMPLATES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "templates")
_NAMED = re.compile(r"^<!-- (?P<name>[a-z0-9-]+) -->$", re.M)


def ci(interval: dict, scale: float = 100.0) -> str:
    """An interval dict (``Interval.to_dict``) as "mean [low, high]", in points by default."""
    return Interval(**interval).format(scale)


def ratio(summary: dict) -> str:
    return "n/a" if summary["optimal_ratio"] is None else f"{summary['optimal_ratio']:.2f}"


def count_of(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def table_row(cells: Sequence[Optional[str]]) -> str:
    """One Markdown table row; a None cell is written bare ("| |"), an empty string as "|  |"."""
    return "|" + "".join(" |" if cell is None else f" {cell} |" for cell in cells)


def table(header: Sequence[str], rows: Iterable[Sequence[Optional[str]]]) -> list[str]:
    return [table_row(header), "|" + "---|" * len(header)] + [table_row(row) for row in rows]


Column = tuple[str, Callable[[str, dict], str], Callable[[dict], Optional[str]]]
"""A column of ``summary_table``: its header, the cell of a contender (key, its
``seeded.summarize_contender`` summary) and the cell of the planner row (the planner's reports
by task)."""


def _blank(_planner: dict) -> None:
    return None


def label_column(labels: dict) -> Column:
    return "method", lambda key, _: labels[key], lambda _: "planner (upper bound)"


def information_column(information: dict) -> Column:
    return "information", lambda key, _: information[key], lambda _: "symbolic model"


def success_column(task: str, header: str) -> Column:
    return header, lambda _, s: ci(s[task]["success"]), lambda planner: f"{100 * planner[task]['success_rate']:.1f}"


LOOPS: Column = ("failures ending in a loop",
                 lambda _, s: f"{s['both']['looping_failures']} of {s['both']['failures']}", _blank)
"""How many of a contender's failed episodes (all seeds, both tasks) ended in a loop."""


def summary_table(summaries: dict, columns: Sequence[Column], planner: Optional[dict] = None) -> list[str]:
    """One row per contender of ``summaries``, then the planner's row where ``planner`` is given."""
    rows = [[cell(key, summary) for _, cell, _ in columns] for key, summary in summaries.items()]
    if planner:
        rows.append([planner_cell(planner) for _, _, planner_cell in columns])
    return table([header for header, _, _ in columns], rows)


@functools.lru_cache(maxsize=None)
def _paragraphs(page: str) -> dict[str, str]:
    with open(os.path.join(TEMPLATES, f"{page}.md")) as f:
        parts = _NAMED.split(f.read())
    return {name: " ".join(body.split("\n")).strip() for name, body in zip(parts[1::2], parts[2::2])}


def prose(page: str, name: str, *sources: dict, **fields) -> str:
    """Paragraph ``name`` of ``templates/<page>.md``, filled from ``sources`` (merged in order), then ``fields``."""
    merged: dict = {}
    for source in sources:
        merged.update(source)
    return _paragraphs(page)[name].format_map({**merged, **fields})
