"""Every command the README's tour of the command line names is a ``dthrl`` command: a removed
or renamed one (``compare``, ``generalize``) must leave the README with it."""

from __future__ import annotations

import os
import re

from policies.cli import build_parser

ROOT = os.path.join(os.path.dirname(__file__), "..")


def _tour_commands() -> set[str]:
    """The first word of each backticked command in the README's "| to | commands |" table."""
    with open(os.path.join(ROOT, "README.md")) as f:
        text = f.read()
    table = text.split("| to | commands |", 1)[1].split("\n\n", 1)[0]
    names = set()
    for row in table.splitlines()[2:]:
        cells = re.split(r"(?<!\\)\|", row)  # a cell may hold an escaped pipe
        commands = re.sub(r"\([^()]*(\([^()]*\)[^()]*)*\)", "", cells[2])  # drop the parenthesised notes
        names |= {word.split()[0] for word in re.findall(r"`([^`]+)`", commands)}
    return names


def test_the_readme_names_only_commands_that_exist():
    old_cwd = os.getcwd()
    os.chdir(ROOT)  # the results protocol's commands join from a checkout's root
    try:
        parser = build_parser([])
    finally:
        os.chdir(old_cwd)
    subcommands = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices
    named = _tour_commands()
    assert len(named) >= 15, named
    assert named - set(subcommands) == set()
