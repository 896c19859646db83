"""The primitive-controller interface every simulator backend implements, and the backend registry.

A controller owns one simulator episode. Each macro-action runs the same three-step pipeline:
(1) query the live simulator state, (2) compute end-effector waypoints from it, (3) execute them
with the simulator's motion controller, within a step budget. An inapplicable or failed primitive
returns ``PrimitiveResult(success=False, ...)`` with a reason; it never raises and never hangs.

Backends are chosen by name and imported lazily, so ``policies`` imports no simulator.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from policies.core.macro_actions import PICK, PLACE_IN, PLACE_ON, PRIMITIVES, MacroAction, decode
from policies.core.recording import EpisodeRecorder
from policies.core.tasks import TaskSpec, get_task


@dataclass(frozen=True)
class PrimitiveResult:
    """Outcome of one macro-action.

    Attributes:
        success: whether the primitive achieved its effect (e.g. the cube is now held).
        steps: low-level control steps it took (the SMDP duration); 0 when inapplicable.
        reason: why it failed, None on success.
        injected: whether the failure was injected (``failure_probs``, the stochastic-primitive
            stress) rather than one the physics or a bad precondition made.
    """

    success: bool
    steps: int
    reason: Optional[str] = None
    injected: bool = False


class PrimitiveController(ABC):
    """One simulator episode driven by macro-actions.

    Attributes:
        task: the :class:`~policies.core.tasks.TaskSpec` of this controller.
        backend: the backend's name, e.g. ``"maniskill"``.
        recorder: the :class:`~policies.core.recording.EpisodeRecorder` of a controller made with
            ``record=True`` (every control step in the simulator's native format), else None.
    """

    task: TaskSpec
    backend: str
    recorder: Optional["EpisodeRecorder"] = None

    @abstractmethod
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        """Start an episode; same seed, same episode. ``options["episode_config"]`` (an
        :class:`~policies.core.tasks.EpisodeConfig` or its dict) sets the scene instead of sampling it.
        Returns the (STATE_DIM,) abstract state."""

    @abstractmethod
    def execute(self, action: MacroAction) -> PrimitiveResult:
        """Run one macro-action to completion (or failure) within its step budget."""

    @abstractmethod
    def abstract_state(self) -> np.ndarray:
        """The (STATE_DIM,) float32 abstract state of the live scene."""

    @abstractmethod
    def evaluate(self) -> dict[str, Any]:
        """The simulator's own success check; at least ``{"success": bool}``."""

    @abstractmethod
    def render(self) -> np.ndarray:
        """An (H, W, 3) uint8 frame."""

    @abstractmethod
    def close(self) -> None:
        """Release the simulator."""

    # Shared helper: the precondition check, so all backends agree with the planner.
    def precondition_failure(self, action) -> Optional[PrimitiveResult]:
        """A zero-step failure if ``action`` is inapplicable in the live state, else None."""
        reason = self.task.inapplicable_reason(self.abstract_state(), decode(action, self.task.num_cubes))
        return None if reason is None else PrimitiveResult(False, 0, reason)


CONTROL_PATHS = ("joint", "ee_pose")
"""How a backend's primitives drive the robot: ``"joint"`` (the default) joint-position targets
from inverse kinematics once per waypoint knot, ``"ee_pose"`` (the old path) a TCP pose at every
control step for the simulator's end-effector controller (``policies.primitives.waypoints``)."""


INNER_LOOPS = ("lean", "legacy")
"""How a backend runs the control steps inside a macro-action: ``"lean"`` (the default) sets the
drive targets and steps the physics, nothing else (no observation, reward, info dict or
per-substep observables between control steps); ``"legacy"`` (the previous loop, kept for the
side-by-side figure of ``dthrl bench`` until the speed issue is closed) goes through the
simulator's own step (ManiSkill's ``_step_action`` with the controller's ``set_action``,
robosuite's ``env.step``). Both give bitwise the same physics (``tests/test_inner_loop.py``). A
recording controller records every control step: on the lean loop, ManiSkill's and robosuite's
compute after each what ``env.step`` returns (the same file, byte for byte)."""


FAILURE_PRIMITIVES = PRIMITIVES
"""The primitives whose failures can be injected (``failure_probs`` of every backend)."""
INJECTED_FAILURES = (PICK, PLACE_ON, PLACE_IN)
"""What a headroom failure rate applies to: grasps and placements. (A put-down that fails puts the
cube down on the table all the same.)"""


def checked_failure_probs(failure_probs: Optional[dict]) -> dict[str, float]:
    """``failure_probs`` (primitive name -> probability that an applicable primitive fails, or
    None) as a full dict over ``FAILURE_PRIMITIVES``; ``ValueError`` for an unknown name or a
    probability outside [0, 1]."""
    unknown = set(failure_probs or {}) - set(FAILURE_PRIMITIVES)
    if unknown:
        raise ValueError(f"failure_probs: unknown primitives {sorted(unknown)}; choose from {sorted(FAILURE_PRIMITIVES)}")
    for name, p in (failure_probs or {}).items():
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"failure_probs[{name!r}] must lie in [0, 1], got {p}")
    return {name: float((failure_probs or {}).get(name, 0.0)) for name in FAILURE_PRIMITIVES}


def injected_failures(rate: float) -> dict[str, float]:
    """``failure_probs`` of the stochastic-primitive setting: each grasp and placement fails
    with probability ``rate``."""
    return checked_failure_probs({name: rate for name in INJECTED_FAILURES})


def failure_stream(seed: Optional[int]) -> np.random.Generator:
    """The random stream that decides an episode's injected failures: a function of the episode
    seed, separate from the scene's, the same in every backend (so a seed fails the same
    primitives in the symbolic model and in a simulator, as long as the same actions run)."""
    return np.random.default_rng([seed, 1]) if seed is not None else np.random.default_rng()


class BackendNotAvailableError(RuntimeError):
    """Raised when a backend is named that this installation cannot provide yet."""


# Backend name -> "module:factory" creating a controller for a task; imported only when used.
BACKENDS: dict[str, Optional[str]] = {
    "maniskill": "maniskill_dthrl.controller:ManiSkillPrimitiveController",
    "robosuite": "robosuite_dthrl.controller:RobosuitePrimitiveController",
    "symbolic": "policies.core.symbolic_backend:SymbolicPrimitiveController",
}
FAMILY_FACTORIES: dict[str, str] = {"rearrange": "policies.core.rearrange_env:make_rearrange_controller"}
"""Task family -> "module:factory(backend, task, **kwargs)" of its own controllers, imported by name
only when used, as ``BACKENDS`` (the family's env module builds on this one)."""
SIMULATORS = ("maniskill", "robosuite")
"""The backends with physics; ``symbolic`` is the tasks' symbolic model (a tool for tests and screening)."""
BOX_STACKING_BROKEN = {"robosuite": ("mujoco", "3.9.")}
"""Backend -> (package, version prefix) whose collider cannot run towers: MuJoCo 3.9's box-box
collider returns 9 contacts for a cube resting square on another and aborts the process ("at
most 8", or a double free; docs/tasks_and_primitives.md). pyproject pins mujoco 3.8.0."""


def check_scene(backend: str, spec: TaskSpec) -> None:
    """``ValueError`` if ``backend`` cannot run ``spec``'s scene with the installed simulator
    (``BOX_STACKING_BROKEN``: scenes beyond the 3-cube table start, where towers of 4 and more and
    towers at the start are common); checked before any output is made."""
    if backend not in BOX_STACKING_BROKEN or (spec.num_cubes, spec.initial_towers) == (3, False):
        return
    from importlib.metadata import PackageNotFoundError, version

    package, broken = BOX_STACKING_BROKEN[backend]
    try:
        installed = version(package)
    except PackageNotFoundError:
        return  # the backend's own import error says what is missing
    if installed.startswith(broken):
        raise ValueError(f"{backend}: {package} {installed}'s box-box collider aborts on stacked cubes; scenes of "
                         f"num_cubes={spec.num_cubes}, initial_towers={spec.initial_towers} need {package} 3.8.0 "
                         f"(pip install '{package}==3.8.0', as pyproject.toml pins it)")


def make_controller(backend: str, task: str | TaskSpec, **kwargs) -> PrimitiveController:
    """Create a primitive controller of ``backend`` for ``task`` (name or spec; ``"rearrange"`` or a
    ``rearrange.RearrangeTask`` goes to the family's controllers, ``rearrange_env.REARRANGE_BACKENDS``)."""
    if task == "rearrange" or getattr(task, "name", None) == "rearrange":
        from policies.core.rearrange import get_rearrange_task

        module_name, attr = FAMILY_FACTORIES["rearrange"].split(":")
        factory = getattr(importlib.import_module(module_name), attr)
        return factory(backend, get_rearrange_task() if task == "rearrange" else task, **kwargs)
    spec = task if isinstance(task, TaskSpec) else get_task(task)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    target = BACKENDS[backend]
    if target is None:
        raise BackendNotAvailableError(
            f"the {backend!r} backend is not available yet; use backend='maniskill'"
        )
    check_scene(backend, spec)
    module_name, attr = target.split(":")
    factory = getattr(importlib.import_module(module_name), attr)
    return factory(spec, **kwargs)
