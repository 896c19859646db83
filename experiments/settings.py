"""Evaluation settings as values: ``EvalSetting`` names the scenes, the primitives and the decoding
of one evaluation, and its ``name`` is the string the record store has always used
(``seeded_tune_n6_skip_refused``), so every record keeps its name and key.

    EvalSetting()                                   # "seeded": fresh scenes, 3 cubes, greedy
    EvalSetting(split="tune", num_cubes=6, decoding="skip_refused").name   # "seeded_tune_n6_skip_refused"
    EvalSetting.parse("seeded_failures30") == EvalSetting(failure_rate=0.3)

The grammar of a name, in order: ``seeded``, ``_tune`` (the tuning episodes) or ``_held_out``
(fresh scenes, held-out goals only), ``_failures<percent>``, ``_perception_<level>``, ``_n<cubes>``
(other than 3), ``_sampled`` (temperature 1), ``_skip_refused``."""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Optional

FRESH_BASE_SEED = 3_000_000
"""First evaluation seed of the fresh splits: nothing was tuned or reported on these."""
TUNE_BASE_SEED = 900_000
SCENE_OFFSET = 100_000
"""Training seed s is evaluated on scenes of its own: the fresh seeds from ``FRESH_BASE_SEED +
SCENE_OFFSET * s`` (``EvalSetting.size``), so an interval over training seeds holds the
scene-to-scene variance too; seed s of every contender meets the same scenes (paired tests)."""
PERCEPTION_LEVELS = {"low": "camera_noise_low", "high": "camera_noise_high"}
"""The noisy-perception settings: the primitives read their targets from the RGB-D cameras through
these sensors (``policies.primitives.perception.SENSOR_NOISE``), at evaluation."""
SPLITS = ("fresh", "tune", "held_out")
DECODINGS = ("greedy", "skip_refused")
_NAME = re.compile(r"^seeded(?P<split>_tune|_held_out)?(?:_failures(?P<failures>\d\d))?(?:_perception_(?P<perception>low|high))?"
                   r"(?:_n(?P<num_cubes>\d+))?(?P<sampled>_sampled)?(?P<skip>_skip_refused)?$")


@dataclass(frozen=True)
class EvalSetting:
    """One evaluation setting: ``split`` (``fresh``: each training seed's own scenes; ``tune``: the tuning
    episodes; ``held_out``: fresh scenes, held-out goals only), cubes, injected failure rate, camera
    ``perception`` ('' the simulator's state), ``decoding`` (``skip_refused``: ``SkipRefused``) and
    sampling ``temperature`` (0: argmax)."""

    split: str = "fresh"
    num_cubes: int = 3
    failure_rate: float = 0.0
    perception: str = ""
    decoding: str = "greedy"
    temperature: float = 0.0

    def __post_init__(self):
        if self.split not in SPLITS or self.decoding not in DECODINGS or self.perception not in ("", *PERCEPTION_LEVELS):
            raise ValueError(f"not an evaluation setting: {self!r}")

    @property
    def name(self) -> str:
        parts = ["seeded", {"fresh": "", "tune": "_tune", "held_out": "_held_out"}[self.split]]
        parts += [f"_failures{round(100 * self.failure_rate):02d}"] if self.failure_rate else []
        parts += [f"_perception_{self.perception}"] if self.perception else []
        parts += [f"_n{self.num_cubes}"] if self.num_cubes != 3 else []
        parts += ["_sampled"] if self.temperature else []
        parts += ["_skip_refused"] if self.decoding == "skip_refused" else []
        return "".join(parts)

    def __str__(self) -> str:
        return self.name

    @classmethod
    def parse(cls, name: "str | EvalSetting") -> "EvalSetting":
        """The setting ``name`` names (an ``EvalSetting`` as is); ValueError for another string."""
        if isinstance(name, EvalSetting):
            return name
        m = _NAME.match(name)
        if m is None:
            raise ValueError(f"{name!r} is not an evaluation setting name (e.g. seeded, seeded_tune_n6_skip_refused)")
        split = {None: "fresh", "_tune": "tune", "_held_out": "held_out"}[m["split"]]
        setting = cls(split, int(m["num_cubes"] or 3), int(m["failures"] or 0) / 100, m["perception"] or "",
                      "skip_refused" if m["skip"] else "greedy", 1.0 if m["sampled"] else 0.0)
        if setting.name != name:  # e.g. "seeded_n3": no setting has two names
            raise ValueError(f"{name!r} is not an evaluation setting name; did you mean {setting.name!r}?")
        return setting

    def skip_refused(self) -> "EvalSetting":
        return replace(self, decoding="skip_refused")

    def at(self, num_cubes: int) -> "EvalSetting":
        return replace(self, num_cubes=num_cubes)

    def options(self) -> dict:
        """What the setting adds to an evaluation record's key (the fields a greedy fresh 3-cube one leaves out)."""
        out: dict = {"goals": "held_out"} if self.split == "held_out" else {}
        out.update({"failure_rate": self.failure_rate} if self.failure_rate else {})
        out.update({"perception": PERCEPTION_LEVELS[self.perception]} if self.perception else {})
        out.update({"num_cubes": self.num_cubes} if self.num_cubes != 3 else {})
        out.update({"skip_refused": True} if self.decoding == "skip_refused" else {})
        return out

    def size(self, seeds: int, episodes: int, tune_episodes: int, training_seed: int = 0) -> tuple[int, int, int]:
        """(seeds, episodes per seed, first seed) for a run of ``training_seed``."""
        if self.split == "tune":
            return 1, tune_episodes, TUNE_BASE_SEED
        return seeds, episodes, FRESH_BASE_SEED + SCENE_OFFSET * training_seed

    def controller_kwargs(self) -> dict:
        from policies.core.controller import injected_failures

        out: dict = {"failure_probs": injected_failures(self.failure_rate)} if self.failure_rate else {}
        out.update({"num_cubes": self.num_cubes} if self.num_cubes != 3 else {})
        out.update({"perception": PERCEPTION_LEVELS[self.perception]} if self.perception else {})
        return out

    @property
    def goals(self) -> Optional[str]:
        return "held_out" if self.split == "held_out" else None


FRESH = EvalSetting()
TUNE = EvalSetting(split="tune")
SAMPLED = EvalSetting(temperature=1.0)
HELD_OUT = EvalSetting(split="held_out")
