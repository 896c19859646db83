"""The package's layers run one way (DESIGN.md): a module imports only from its own layer or the
layers below it, there are no import cycles, no module imports another module's private names,
and ``policies.core`` starts no simulator when imported. Every failure names the import."""

import ast
import functools
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("policies", "maniskill_dthrl", "robosuite_dthrl", "demos", "experiments")
LAYERS = (
    ("policies", "policies.core", "policies.checkpoints"),
    ("policies.primitives",),
    ("maniskill_dthrl", "robosuite_dthrl"),
    ("policies.data",),
    ("demos",),
    ("policies.models",),
    ("policies.methods",),
    ("policies.evaluation",),
    ("policies.experiments",),
    ("policies.cli",),
    ("experiments",),
)
"""Lowest first. ``policies`` alone is the package's face (it registers the gym ids by name).
``experiments`` (the results protocol) sits beside the installed library, above it: nothing in the
library imports it (``policies.cli`` finds it by name in a checkout, ``experiments_group``)."""
SIMULATORS = ("mani_skill", "sapien", "robosuite", "mujoco")


def _modules() -> dict[str, str]:
    mods = {}
    for pkg in PACKAGES:
        for folder, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(folder, f), ROOT)[:-3].replace(os.sep, ".")
                    mods[rel[: -len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(folder, f)
    return mods


MODULES = _modules()


def layer_of(module: str) -> int:
    best, depth = None, -1
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and name.count(".") > depth:
                if name == "policies" and module != "policies":
                    continue  # the face only: every subpackage is named
                best, depth = i, name.count(".")
    assert best is not None, f"{module} is in no layer: add it to tests/test_layering.py LAYERS"
    return best


def imports_of(module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) for every import of ``module``, at any depth,
    resolved to this checkout's modules."""
    return _imports_in(module, MODULES[module])


@functools.lru_cache(maxsize=None)
def _imports_in(module: str, path: str) -> list[tuple[str, list[str], int]]:
    """``imports_of`` for ``module`` at ``path``, each file parsed once for the four checks that read it."""
    tree = ast.parse(open(path).read(), path)
    package = module if path.endswith("__init__.py") else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names if a.name.split(".")[0] in PACKAGES]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] not in PACKAGES:
                continue
            names = [a.name for a in node.names]
            submodules = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
            out += [(s, [], node.lineno) for s in submodules]
            out.append((target, [n for n in names if f"{target}.{n}" not in MODULES], node.lineno))
    return out


def test_every_module_is_in_a_layer():
    for module in MODULES:
        layer_of(module)


def test_no_module_imports_from_a_higher_layer():
    upward = []
    for module in MODULES:
        for target, _, line in imports_of(module):
            if target in MODULES and layer_of(target) > layer_of(module):
                upward.append(f"{MODULES[module]}:{line}: {module} (layer {layer_of(module)}) imports {target} "
                              f"(layer {layer_of(target)})")
    assert not upward, "imports upward:\n" + "\n".join(upward)


def test_no_import_cycles():
    graph = {m: set() for m in MODULES}
    for m in MODULES:
        for target, _, _ in imports_of(m):
            # a module importing its own package's face is no cycle (the package is loaded first anyway)
            if target in MODULES and target != m and not m.startswith(target + "."):
                graph[m].add(target)
    cycles = [c for c in _strongly_connected(graph) if len(c) > 1]
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(sorted(c)) for c in cycles)


def test_no_private_names_are_imported_from_another_module():
    private = [f"{MODULES[m]}:{line}: from {target} import {name}"
               for m in MODULES for target, names, line in imports_of(m) if target != m
               for name in names if name.startswith("_") and not name.startswith("__")]
    assert not private, "private names used across modules:\n" + "\n".join(private)


def _strongly_connected(graph: dict[str, set[str]]) -> list[set[str]]:
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            out.append(component)

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_checker_sees_an_upward_import(tmp_path, monkeypatch):
    """The layering check is not vacuous: a core module importing the CLI is reported."""
    bad = tmp_path / "policies" / "core"
    bad.mkdir(parents=True)
    (bad / "oops.py").write_text("def f():\n    from policies.cli import main\n")
    monkeypatch.setitem(MODULES, "policies.core.oops", str(bad / "oops.py"))
    with pytest.raises(AssertionError, match=r"policies.core.oops \(layer 0\) imports policies.cli"):
        test_no_module_imports_from_a_higher_layer()


def test_the_core_imports_no_simulator():
    """``policies`` and every ``policies.core`` module, imported in a fresh process (one: importing
    any module of ``policies.core`` imports ``policies`` first)."""
    core = sorted(m for m in MODULES if m == "policies" or m.startswith("policies.core."))
    code = (f"import importlib, sys\nfor m in {core!r}: importlib.import_module(m)\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {SIMULATORS!r}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", f"importing policies and policies.core loaded simulators: {out.strip()}"
