"""How big the experiments code is: its total lines, every module over ``--module`` lines and every
function over ``--function`` lines (a function's lines: ``end_lineno - lineno + 1``, its decorators
and docstring included); exit status 1 when a limit is broken.

    python scripts/code_size.py                          # the limits of issue 48: 600 per module, 60 per function
    python scripts/code_size.py --total 3700             # and the whole at most 3.7k lines
    python scripts/code_size.py experiments/*.py         # other files (default: the experiments code, below)
"""

from __future__ import annotations

import argparse
import ast
import glob
import os
import sys
from typing import Optional

EXPERIMENTS_CODE = ("experiments/*.py", "policies/experiments/*.py", "policies/cli/experiments.py",
                    "policies/cli/records.py")
"""The experiments code and its CLI, as globs from the repository's root."""


def python_files(patterns, root: str = ".") -> list[str]:
    """The files the globs ``patterns`` match under ``root``, sorted, each once."""
    return sorted({os.path.join(root, path) if root != "." else path
                   for pattern in patterns for path in glob.glob(pattern, root_dir=root)})


def long_functions(path: str, limit: int) -> list[tuple[str, int]]:
    """(qualified name, lines) of every function (methods and nested ones too) in ``path`` over ``limit`` lines."""
    with open(path) as f:
        tree = ast.parse(f.read(), path)
    found = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}."
                lines = child.end_lineno - child.lineno + 1
                if not isinstance(child, ast.ClassDef) and lines > limit:
                    found.append((name[:-1], lines))
            visit(child, name)

    visit(tree, "")
    return found


def line_count(path: str) -> int:
    with open(path) as f:
        return sum(1 for _ in f)


def check(paths: list[str], module: int, function: int, total: Optional[int] = None) -> list[str]:
    """The broken limits of ``paths``, one line each (empty: within every limit)."""
    problems = []
    sizes = {path: line_count(path) for path in paths}
    if total is not None and sum(sizes.values()) > total:
        problems.append(f"total: {sum(sizes.values())} lines > {total}")
    problems += [f"{path}: {lines} lines > {module}" for path, lines in sizes.items() if lines > module]
    problems += [f"{path}: {name} has {lines} lines > {function}"
                 for path in paths for name, lines in long_functions(path, function)]
    return problems


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="*", help="Python files (default: the experiments code and its CLI)")
    p.add_argument("--module", type=int, default=600, help="the most lines a module may have")
    p.add_argument("--function", type=int, default=60, help="the most lines a function may have")
    p.add_argument("--total", type=int, default=None, help="the most lines all of them together may have (default: no limit)")
    args = p.parse_args(argv)
    paths = args.files or python_files(EXPERIMENTS_CODE)
    total = sum(line_count(path) for path in paths)
    print(f"{len(paths)} files, {total} lines" + (f" (limit {args.total})" if args.total is not None else ""))
    problems = check(paths, args.module, args.function, args.total)
    for line in problems:
        print(line)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
