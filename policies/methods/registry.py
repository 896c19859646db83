"""The method registry: every high-level learner behind one interface.

A method is one module that defines its config dataclass (every hyperparameter with its default:
the one place defaults live; the CLI and the reproduce pipeline read them from there), a
``train`` function and a ``load_policy`` function, and registers them::

    register(Method("my_method", "My method", MyConfig, train=my_train, load_policy=my_policy))

``train(config, out, dataset=None, *, resume=False, progress=True, evaluate_fn=None,
backend="maniskill") -> dict`` writes ``out/ckpt.pt`` (``policies.methods.checkpoint``) and returns
a summary with at least ``steps``, ``final_loss``, ``seconds`` and ``history`` (learning-curve
points from ``evaluate_fn(network, progress) -> dict``). ``load_policy(checkpoint dict)`` returns
the greedy :class:`~policies.models.policy.MacroPolicy`. ``dthrl train --method NAME``,
``dthrl eval`` and ``dthrl reproduce`` then work for it unchanged.

A method of another package registers itself through the entry-point group ``dthrl.methods``,
``DTHRL_IMPORT`` or ``dthrl --import MODULE`` (``policies.methods.outside``), read the first time
the registry is asked for a method or the names; with a ``contender`` (:class:`ContenderSpec`) it
is also a row of the main comparison (``dthrl reproduce --contenders NAME``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Callable, Optional

from policies.models.policy import MacroPolicy


@dataclass(frozen=True)
class ContenderSpec:
    """A method's own row in the main comparison (``experiments.seeded.contenders``:
    key the method's name, trained on the ManiSkill dataset, tuned like every row between its two
    candidates, then trained with every training seed through the config's ``seed`` field)."""

    label: str
    """The row's name in the tables."""
    information: str = "none"
    """What it learns from beyond the data's states, actions, success and length (e.g. "none",
    "oracle distance (planner)")."""
    candidates: tuple = ((), ())
    """The two tuning candidates, each ``(field, value)`` overrides (or a dict) over the config's
    defaults, plain values only: the default first, the alternative second."""

    def __post_init__(self):
        try:
            candidates = tuple(tuple((str(k), v) for k, v in (c.items() if isinstance(c, dict) else c))
                               for c in self.candidates)
        except (TypeError, ValueError):
            candidates = None
        if candidates is None or len(candidates) != 2:
            raise ValueError("a contender has two tuning candidates, each a tuple of (field, value) pairs: "
                             f"got {self.candidates!r}")
        object.__setattr__(self, "candidates", candidates)


@dataclass(frozen=True)
class Method:
    name: str
    """Registry key, also the ``kind`` of its checkpoints."""
    label: str
    """Human-readable name for tables."""
    config_class: type
    """Dataclass of hyperparameters (its defaults are the method's defaults)."""
    train: Callable[..., dict]
    load_policy: Callable[[dict], MacroPolicy]
    needs_dataset: bool = True
    """False for methods that collect their own experience online."""
    describe_config: Optional[Callable[[dict], str]] = None
    """A short description of a stored config for result tables (default: the settings that
    differ from the defaults)."""
    legacy: dict = field(default_factory=dict)
    """What a record written before a setting existed (a checkpoint, a run summary) was trained
    with, where that is not the setting's default now; a setting not named here: its default."""
    contender: Optional[ContenderSpec] = None
    """Its row in the main comparison, if it declares one (the built-in methods' rows are
    ``seeded.contenders``' own)."""

    def __post_init__(self):
        if self.contender is None:
            return
        known = {f.name for f in fields(self.config_class)}
        if "seed" not in known:
            raise ValueError(f"{self.name}: a contender trains with several seeds: its config needs a seed field")
        unknown = sorted({k for c in self.contender.candidates for k, _ in c} - known)
        if unknown:
            raise ValueError(f"{self.name}'s contender: its config has no setting {', '.join(unknown)}")

    def describe(self, config: dict) -> str:
        if self.describe_config is not None:
            return self.describe_config(config)
        defaults = asdict(self.config_class())
        changed = [f"{k} {v}" for k, v in config.items() if k in defaults and defaults[k] != v]
        return ", ".join(changed) or "defaults"

    def config(self, **overrides: Any):
        """A config with ``overrides`` over the defaults (unknown names: ValueError)."""
        unknown = set(overrides) - {f.name for f in fields(self.config_class)}
        if unknown:
            raise ValueError(f"{self.name} has no setting {', '.join(sorted(unknown))}")
        return self.config_class(**overrides)

    def config_from_dict(self, data: dict):
        """The config a checkpoint stored (names this version does not know are ignored)."""
        known = {f.name for f in fields(self.config_class)}
        return self.config_class(**{k: v for k, v in data.items() if k in known})

    def recorded_config(self, data: dict):
        """The config a record stored, settings it predates filled in with ``legacy``."""
        return self.config_from_dict({**self.legacy, **data})


_METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add ``method`` to the registry (a later registration of the same name replaces it)."""
    _METHODS[method.name] = method
    return method


def unregister(name: str) -> None:
    _METHODS.pop(name, None)


def _outside() -> None:
    import sys

    from policies.methods.outside import load_outside_methods

    load_outside_methods(sys.modules[__name__])


def get_method(name: str) -> Method:
    _outside()
    if name not in _METHODS:
        raise ValueError(f"unknown method {name!r}; registered: {', '.join(_METHODS)} (a method of another "
                         "package: install it, or name its module with --import MODULE or DTHRL_IMPORT)")
    return _METHODS[name]


def method_names() -> list[str]:
    _outside()
    return list(_METHODS)


def registered_methods() -> list[Method]:
    """Every registered method, in the order registered (the built-in ones first)."""
    _outside()
    return list(_METHODS.values())


def config_dict(config) -> dict:
    """A config dataclass as plain data (what checkpoints and summaries store)."""
    return asdict(config)


def setting(default: Any, help: str = "", check: Optional[str] = None, choices: Optional[tuple] = None):
    """A config field with its command-line help; ``check`` is "positive" (an int >= 1) or
    "fraction" (a float in [0, 1]), ``choices`` the allowed values."""
    return field(default=default, metadata={"help": help, "check": check, "choices": choices})
