"""Methods from outside this project: other packages' methods in the registry (docs/bring_your_own_policy.md).

Three ways in, each a module (or callable) whose loading calls ``register``:

- the entry-point group ``dthrl.methods`` of any installed distribution (``[project.entry-points."dthrl.methods"]``
  ``my_method = "my_pkg.method"``): a module is imported; a ``module:callable`` is called (a Method, or several,
  that it returns are registered too);
- ``DTHRL_IMPORT``: comma-separated modules;
- ``dthrl --import MODULE`` (repeatable, before or after the subcommand): imported before the command line is
  built, and added to ``DTHRL_IMPORT`` so that worker processes import it as well.

The entry points and ``DTHRL_IMPORT`` are read once, the first time the registry is asked for a method or for
the names (``registry.get_method``, ``method_names``). One that fails to load prints one warning line naming it
and the error, and leaves the registry as it was before it (its methods are absent, the others work); one that
registers a name taken already is refused the same way (a plugin cannot replace a built-in method).
"""

from __future__ import annotations

import importlib
import os
import sys
import types
from typing import Callable, Iterable, Optional, Sequence

ENTRY_POINT_GROUP = "dthrl.methods"
IMPORT_ENV = "DTHRL_IMPORT"

_loaded = False


def env_modules() -> list[str]:
    """The modules ``DTHRL_IMPORT`` names."""
    return [m.strip() for m in os.environ.get(IMPORT_ENV, "").split(",") if m.strip()]


def imports_in(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(``argv`` without its ``--import MODULE`` / ``--import=MODULE`` options, the modules they
    name; a value may list several, comma-separated). Read before parsing, like ``--method``:
    the modules decide which methods (and so which options) there are."""
    rest, modules = [], []
    argv = list(argv)
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--import" or arg.startswith("--import="):
            if arg == "--import":
                if i + 1 >= len(argv) or argv[i + 1].startswith("-"):
                    raise ValueError("--import needs a MODULE")
                value, i = argv[i + 1], i + 2
            else:
                value, i = arg.split("=", 1)[1], i + 1
            names = [m.strip() for m in value.split(",") if m.strip()]
            if not names:
                raise ValueError("--import needs a MODULE")
            modules += names
            continue
        rest.append(arg)
        i += 1
    return rest, modules


def _importable_from_here() -> None:
    """A module named with ``--import`` or ``DTHRL_IMPORT`` may also be a file in the current
    directory (the ``dthrl`` script's path does not hold it); installed modules come first."""
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.append(os.getcwd())


def import_modules(modules: Sequence[str], registry) -> None:
    """``dthrl --import``: import ``modules`` now (ValueError, one line, for one that fails: the
    user asked for it) and add them to ``DTHRL_IMPORT`` for worker processes. ``registry``: the
    ``policies.methods.registry`` module (handed in: it calls this module, not the other way)."""
    load_outside_methods(registry)  # the entry points first: an --import module cannot replace their methods either
    _importable_from_here()
    for module in modules:
        error = _load(f"--import {module}", lambda module=module: importlib.import_module(module), registry, warn=False)
        if error:
            raise ValueError(error)
    known = env_modules()
    extra = [m for m in modules if m not in known]
    if extra:
        os.environ[IMPORT_ENV] = ",".join(known + extra)


def _entry_points() -> list:
    from importlib.metadata import entry_points

    seen, out = set(), []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if (ep.name, ep.value) not in seen:  # the same distribution twice on the path
            seen.add((ep.name, ep.value))
            out.append(ep)
    return out


def _register_result(obj, registry) -> None:
    """What a loaded entry point gives: a module (its import registered its methods) or a
    callable, called; a Method or an iterable of them it returns is registered."""
    if isinstance(obj, types.ModuleType) or not callable(obj):
        return
    result = obj()
    if isinstance(result, registry.Method):
        registry.register(result)
    elif isinstance(result, Iterable) and not isinstance(result, (str, bytes, dict)):
        for method in result:
            if isinstance(method, registry.Method):
                registry.register(method)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _load(what: str, load: Callable[[], object], registry, warn: bool = True) -> Optional[str]:
    """Run ``load`` (an import or an entry point's load), keeping the registry as it was where it
    fails or replaces a method; the problem (one line), printed as a warning when ``warn``."""
    before = dict(registry._METHODS)
    problem = None
    try:
        _register_result(load(), registry)
    except Exception as exc:  # a broken plugin must not break the built-in methods
        problem = f"{what} failed to load ({_first_line(exc)}); its methods are not available"
    if problem is None:
        replaced = sorted(n for n, m in before.items() if registry._METHODS.get(n) is not m)
        if replaced:
            problem = f"{what} registers {', '.join(replaced)}, taken already; refused (its methods are not available)"
    if problem is not None:
        registry._METHODS.clear()
        registry._METHODS.update(before)
        if warn:
            print(f"dthrl: warning: {problem}", file=sys.stderr)
    return problem


def load_outside_methods(registry) -> None:
    """Register into ``registry`` (the ``policies.methods.registry`` module) the methods of the
    ``dthrl.methods`` entry points and of ``DTHRL_IMPORT`` (once; the built-in methods first)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    import policies.methods  # noqa: F401  (the built-in methods: registered before any plugin)

    for ep in _entry_points():
        dist = f" of {ep.dist.name}" if getattr(ep, "dist", None) is not None else ""
        _load(f"method plugin {ep.name} = {ep.value} (entry point {ENTRY_POINT_GROUP}{dist})", ep.load, registry)
    modules = env_modules()
    if modules:
        _importable_from_here()
    for module in modules:
        _load(f"{IMPORT_ENV} module {module}", lambda module=module: importlib.import_module(module), registry)
