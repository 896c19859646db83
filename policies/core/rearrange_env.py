"""``DTHRL-Rearrange-v0``: the rearrangement family as a hierarchical gym env over a primitive
controller, and its symbolic controller.

    import gymnasium as gym, policies
    env = gym.make("DTHRL-Rearrange-v0", num_cubes=10, backend="symbolic")
    obs, info = env.reset(seed=0)         # obs: the camera's estimate (policies.core.rearrange_observation)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Arguments: ``num_cubes`` (3-10), ``num_places`` (4-6, default by size), ``state`` ("camera", the
default, or "true": the truth, a reference), ``perception`` ("camera" or a noise grade),
``structure`` (a structure file, ``policies.core.rearrange.load_structure``: every reset starts
from it), ``failure_probs`` (per primitive, as in the other tasks; ``place_in``'s rate applies to
``place_at``). ``reset(options={"episode_config": episode_dict})`` sets one episode.

Observation: ``Box(-5, 5, (REARRANGE_STATE_DIM,))``. Action: ``Discrete(2N + P + 1)`` over
``macro_actions.vocabulary(N, num_places=P)``. Reward: 1.0 on the step the task succeeds, else 0.
``terminated`` on success or fail (``info["fail"]``: a cube lost for good); ``truncated`` after
``6 N`` macro-steps (the registered ``max_episode_steps`` is the largest size's, 60).
``action_masks()`` and ``info["action_mask"]``: the observed preconditions
(``rearrange_observation.observed_action_mask``). ``info`` also holds ``duration``, ``success``,
``primitive_success``, ``failure_reason``, ``injected`` (the failure was injected by
``failure_probs``), ``disturbed`` (cubes the primitive moved although it should not have:
``rearrange.disturbed_cubes``, from the true state), ``hidden_misplaced`` (cubes the camera does
not see whose true support is not their goal's: ``hidden_misplaced``), ``macro_action``,
``macro_steps``, ``low_level_steps``, ``goal`` ((N,) support codes) and, after a reset, ``optimal_plan_length`` (from the true start).

Backends: ``symbolic`` (:class:`SymbolicRearrangeController`, here); ``maniskill``
(``maniskill_dthrl.rearrange_controller``, over ``RearrangeCubes-v1``: the camera state from its
RGB-D perception cameras, or the true state);
``robosuite`` (``robosuite_dthrl.rearrange_controller``, over ``RearrangeCubes``: the same camera state, or the true state).
"""

from __future__ import annotations

import importlib
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from policies.core import geometry as g
from policies.core.controller import (
    BackendNotAvailableError,
    PrimitiveController,
    PrimitiveResult,
    checked_failure_probs,
    failure_stream,
)
from policies.core.hier_env import ControllerEnv
from policies.core.macro_actions import PICK, PLACE_AT, PLACE_IN, PUT_DOWN, REARRANGE_PRIMITIVES
from policies.core.rearrange import (
    PLACES_XY,
    TABLE_BASE,
    TABLE_SPOTS_XY,
    RearrangeEpisode,
    RearrangeTask,
    RState,
    cube_name,
    disturbed_cubes,
    get_rearrange_task,
    goal_reached,
    load_structure,
    transition,
)
from policies.core.rearrange_observation import (
    REARRANGE_STATE_DIM,
    Camera,
    checked_setting,
    mask_of,
    observed_action_mask,
    read_observation,
)
from policies.core.rearrange_planner import planner_for
from policies.core.scene import CUBE_COLOUR_RGBA
from policies.core.state import STATE_BOUND
from policies.core.symbolic_backend import CLOSED_ON_CUBE, FAILED_STEP_SHARE, NOMINAL_STEPS, OPEN_GRIPPER, REST_TCP

REARRANGE_BACKENDS: dict[str, Optional[str]] = {
    "symbolic": "policies.core.rearrange_env:SymbolicRearrangeController",
    "maniskill": "maniskill_dthrl.rearrange_controller:ManiSkillRearrangeController",
    "robosuite": "robosuite_dthrl.rearrange_controller:RobosuiteRearrangeController",
}
"""Backend name -> "module:class" of the family's primitive controller (None: not written yet)."""


STEPS = {**NOMINAL_STEPS, PLACE_AT: NOMINAL_STEPS[PUT_DOWN]}
"""Control steps of a successful symbolic primitive (``place_at`` counted as a put-down)."""


def make_rearrange_controller(backend: str, task: RearrangeTask, **kwargs) -> PrimitiveController:
    if backend not in REARRANGE_BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(REARRANGE_BACKENDS)}")
    target = REARRANGE_BACKENDS[backend]
    if target is None:
        raise BackendNotAvailableError(f"DTHRL-Rearrange-v0 has no {backend} task yet (issue 49: the simulator "
                                       "registrations follow the symbolic one); use backend='symbolic'")
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)(task, **kwargs)


def rearrange_failure_probs(failure_probs: Optional[dict]) -> dict[str, float]:
    """Per primitive of the family: ``failure_probs`` as the other tasks take it (``place_in`` is
    read as ``place_at``), checked."""
    probs = dict(failure_probs or {})
    if PLACE_IN in probs:
        probs.setdefault(PLACE_AT, probs.pop(PLACE_IN))
    at = float(probs.pop(PLACE_AT, 0.0))
    full = checked_failure_probs(probs)
    if not 0.0 <= at <= 1.0:
        raise ValueError(f"failure_probs['place_at'] must lie in [0, 1], got {at}")
    return {name: (at if name == PLACE_AT else full[name]) for name in REARRANGE_PRIMITIVES}


def hidden_misplaced(sym: RState, goal, seen, codes) -> int:
    """Cubes the camera does not see (``seen`` (N,) bool) whose true support is not their goal's:
    buried cubes the policy has yet to move (the held cube aside)."""
    return sum(1 for cube, (support, wanted) in enumerate(zip(sym.supports, goal))
               if cube != sym.held and not seen[cube] and wanted != codes.any and support != wanted)


class SymbolicRearrangeController(PrimitiveController):
    """The family's primitive controller in the symbolic model: each macro-action's precondition
    check (``rearrange.inapplicable_reason`` on the true state: a zero-step failure with its
    reason), then its intended effect; ``failure_probs`` make a pick miss (the cube stays) or a
    placement miss (the cube lands on a free table spot). The observation is the camera model's.

    Args: task; state, perception (``rearrange_observation``); failure_probs; structure (a
    structure file path or a :class:`RearrangeEpisode`: every reset starts there); render,
    budgets, approach, control: accepted for the interface (nothing moves physically).
    """

    backend = "symbolic"
    IMAGE_SIZE = 128

    def __init__(self, task: RearrangeTask, state: str = "camera", perception: str = "camera",
                 failure_probs: Optional[dict] = None, structure=None, render: bool = False,
                 budgets: Optional[dict] = None, record: bool = False, approach: Any = None, control: Any = None):
        if record:
            raise ValueError("the symbolic backend records nothing (it has no native demo format)")
        self.task = task
        self.state_setting, self.perception = state, perception
        self.noise = checked_setting(state, perception)
        self.failure_probs = rearrange_failure_probs(failure_probs)
        if isinstance(structure, str):
            structure = load_structure(structure)
        self.structure = None if structure is None else task.checked_episode(structure)
        self.episode: Optional[RearrangeEpisode] = None
        self.truth = RState(())
        self._spot: dict[int, int] = {}
        self._tcp = np.array(REST_TCP)
        self._obs: Optional[np.ndarray] = None
        self._pos: Optional[np.ndarray] = None

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31))
        episode = (options or {}).get("episode_config")
        if episode is not None:
            episode = self.task.checked_episode(episode)
        else:
            episode = self.structure or self.task.sample_episode(np.random.default_rng([seed, 0]))
        self.episode = episode
        self.goal = episode.goal_supports
        self.truth = RState(episode.start.supports(), -1)
        self._spot = {}
        for tower in episode.start.towers:
            if tower.base == TABLE_BASE:
                self._spot[tower.cubes[0]] = len(self._spot)
        self._rng = failure_stream(seed)
        self.camera = Camera(self.task.num_cubes, self.task.num_places, self.state_setting, self.noise,
                             np.random.default_rng([seed, 2]))
        self._tcp = np.array(REST_TCP)
        self._pos = None
        self._observe()
        return self._obs.copy()

    def execute(self, action) -> PrimitiveResult:
        action = self.task.decode(action)
        reason = self.task.inapplicable_reason(self.truth, action)
        if reason is not None:
            self._observe()  # a new camera frame all the same
            return PrimitiveResult(False, 0, reason)
        steps = STEPS[action.primitive]
        failed = self._rng.random() < self.failure_probs[action.primitive]
        codes = self.task.codes
        if action.primitive == PICK:
            cube = action.target
            self._tcp = np.r_[self.positions()[cube, :2], self._travel_z()]
            self._pos = None
            if failed:
                self._observe()
                return PrimitiveResult(False, int(steps * FAILED_STEP_SHARE), "grasp missed", injected=True)
            self._spot.pop(cube, None)
            self.truth = transition(self.truth, action, codes)
            self._pos = None
        else:
            held = self.truth.held
            if failed or action.primitive == PUT_DOWN:
                supports = list(self.truth.supports)
                supports[held] = codes.table
                self.truth = RState(tuple(supports), -1)
                self._spot[held] = self._free_spot()
            else:
                self.truth = transition(self.truth, action, codes)
            self._pos = None
            self._tcp = self.positions()[held] + np.array([0.0, 0.0, 0.06])
            self._pos = None
            if failed:
                self._observe()
                return PrimitiveResult(False, int(steps * FAILED_STEP_SHARE), "placement missed", injected=True)
        self._observe()
        return PrimitiveResult(True, steps)

    def abstract_state(self) -> np.ndarray:
        return self._obs.copy()

    def symbolic(self) -> RState:
        """The true symbolic state (what the simulators' controllers read from their poses)."""
        return self.truth

    def evaluate(self) -> dict[str, Any]:
        lost = bool(g.cubes_lost(self.positions()).any())
        return {"success": goal_reached(self.truth, self.goal, self.task.codes) and not lost, "fail": lost}

    def render(self) -> np.ndarray:
        """(IMAGE_SIZE, IMAGE_SIZE, 3) uint8 top-down picture: the places, then the cubes, lower first."""
        n = self.IMAGE_SIZE
        image = np.full((n, n, 3), 235, dtype=np.uint8)

        def square(xy, half, rgb):
            row, col = int(n / 2 - xy[0] / 0.005), int(n / 2 - xy[1] / 0.005)
            r = max(1, int(half / 0.005))
            image[max(0, row - r):max(0, row + r), max(0, col - r):max(0, col + r)] = rgb

        for xy in PLACES_XY[: self.task.num_places]:
            square(xy, 1.6 * g.CUBE_HALF_SIZE, (170, 170, 170))
        pos = self.positions()
        for i in np.argsort(pos[:, 2]):
            square(pos[i], g.CUBE_HALF_SIZE, [int(255 * c) for c in CUBE_COLOUR_RGBA[cube_name(i)][:3]])
        return image

    def close(self) -> None:
        pass

    # ---- the true scene --------------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """(N, 3) the cubes' true centres (m): bases at their place or table spot, each cube on the
        one below, a held cube at the TCP."""
        if self._pos is None:  # set to None by every change of the truth, the TCP or the spots
            self._pos = self._compute_positions()
        return self._pos.copy()

    def _compute_positions(self) -> np.ndarray:
        codes, s = self.task.codes, self.truth.supports
        pos = np.zeros((self.task.num_cubes, 3))
        done = [False] * len(s)

        def place(c: int) -> np.ndarray:
            if not done[c]:
                code = s[c]
                if code == codes.held:
                    pos[c] = self._tcp
                elif (below := codes.cube_of(code)) >= 0:
                    pos[c] = place(below) + np.array([0.0, 0.0, 2 * g.CUBE_HALF_SIZE])
                else:
                    xy = PLACES_XY[codes.place_of(code)] if codes.place_of(code) >= 0 else TABLE_SPOTS_XY[self._spot[c]]
                    pos[c] = (xy[0], xy[1], g.CUBE_HALF_SIZE)
                done[c] = True
            return pos[c]

        for c in range(len(s)):
            place(c)
        return pos

    def action_mask(self) -> np.ndarray:
        """``observed_action_mask`` of the current observation, from the camera's split frame."""
        return mask_of(self.camera.last)

    def true_state(self) -> np.ndarray:
        """The observation of the ``true`` setting (for recording beside the estimate)."""
        cam = Camera(self.task.num_cubes, self.task.num_places, "true")
        return cam.observe(self.truth.supports, self.positions(), np.zeros(self.task.num_cubes), self._tcp,
                           CLOSED_ON_CUBE if self.truth.held >= 0 else OPEN_GRIPPER, self.truth.held, self.goal)

    def optimal_plan_length(self) -> int:
        """Macro-steps of an optimal plan from the true state (``rearrange_planner.MovePlanner``)."""
        return planner_for(self.task.codes, self.goal).plan_length(self.truth)

    @property
    def episode_config(self) -> Optional[RearrangeEpisode]:
        return self.episode

    def _observe(self) -> None:
        held = self.truth.held
        self._obs = self.camera.observe(self.truth.supports, self.positions(), np.zeros(self.task.num_cubes), self._tcp,
                                        CLOSED_ON_CUBE if held >= 0 else OPEN_GRIPPER, held, self.goal)

    def _travel_z(self) -> float:
        top = float(self.positions()[:, 2].max()) + g.CUBE_HALF_SIZE
        return top + g.TRAVEL_CLEARANCE + g.CUBE_HALF_SIZE

    def _free_spot(self) -> int:
        used = set(self._spot.values())
        free = [i for i in range(len(TABLE_SPOTS_XY)) if i not in used]
        d = [np.hypot(TABLE_SPOTS_XY[i][0] - self._tcp[0], TABLE_SPOTS_XY[i][1] - self._tcp[1]) for i in free]
        return free[int(np.argmin(d))]


class RearrangeEnv(ControllerEnv):
    """The family's macro-action env over a backend's controller (module docstring)."""

    def __init__(self, backend: str = "maniskill", num_cubes: int = 8, num_places: Optional[int] = None,
                 render_mode: Optional[str] = None, max_macro_steps: Optional[int] = None, **backend_kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task = get_rearrange_task(num_cubes, num_places)
        self.backend, self.render_mode = backend, render_mode
        self.max_macro_steps = int(max_macro_steps or self.task.max_macro_steps)
        self.observation_space = gym.spaces.Box(-STATE_BOUND, STATE_BOUND, shape=(REARRANGE_STATE_DIM,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(self.task.num_actions)
        self.controller = None
        self.controller = make_rearrange_controller(backend, self.task, render=render_mode is not None, **backend_kwargs)
        self._obs: Optional[np.ndarray] = None
        self._macro_steps = self._low_level_steps = 0

    def _info(self, obs: np.ndarray) -> dict[str, Any]:
        return {"task": self.task.name, "task_id": self.task.task_id, "goal": np.array(self.controller.goal),
                "macro_steps": self._macro_steps, "low_level_steps": self._low_level_steps,
                "action_mask": self.controller.action_mask()}

    def action_masks(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("call reset() before action_masks()")
        return observed_action_mask(self._obs)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**31 - 1))
        self._obs = self.controller.reset(seed=seed, options=options)
        self._macro_steps = self._low_level_steps = 0
        info = self._info(self._obs)
        info["optimal_plan_length"] = self.controller.optimal_plan_length()
        return self._obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        macro = self.task.decode(action)
        before = self.controller.symbolic()
        result = self.controller.execute(macro)
        after = self.controller.symbolic()
        disturbed = disturbed_cubes(before, after, macro)
        self._macro_steps += 1
        self._low_level_steps += result.steps
        self._obs = self.controller.abstract_state()
        ev = self.controller.evaluate()
        success, fail = bool(ev["success"]), bool(ev["fail"])
        terminated = success or fail
        truncated = not terminated and self._macro_steps >= self.max_macro_steps
        info = self._info(self._obs)
        info.update(duration=int(result.steps), success=success, fail=fail, primitive_success=bool(result.success),
                    failure_reason=result.reason, macro_action=macro.name, injected=bool(result.injected),
                    disturbed=disturbed,
                    hidden_misplaced=hidden_misplaced(after, self.controller.goal, read_observation(self._obs).seen,
                                                      self.task.codes))
        return self._obs, float(success), terminated, truncated, info
