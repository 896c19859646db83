"""The hierarchical Gymnasium environment: one step = one macro-action (an SMDP option).

    import gymnasium as gym, policies
    env = gym.make("DTHRL-Stack-v0")                    # ManiSkill3, CPU
    obs, info = env.reset(seed=0)                        # obs: (66,) abstract state
    obs, reward, terminated, truncated, info = env.step(0)   # pick(red)

Observation: the (STATE_DIM,) abstract state of ``policies.core.state`` (task id in ``[0:2]``, goal in
``[42:66]``; ``info["task_id"]`` and ``info["goal"]`` repeat them). Action: ``Discrete(10)`` over
``policies.core.macro_actions.VOCABULARY``.

Scenes of other sizes: ``gym.make("DTHRL-Stack-v0", num_cubes=5, initial_towers=True,
backend="symbolic")`` (``policies.core.scene``; stacking 3-6 cubes, sorting 3-5): the observation is
the (OBJECT_STATE_DIM,) object-centric state (``policies.core.objects``; also at 3 cubes with
``state_layout="objects"``), ``info["goal"]`` the (N,) goal support codes, the action
``Discrete(3 N + 1)`` over ``vocabulary(N)``. Reward: sparse, 1.0 on the step the task succeeds, else 0.
The episode terminates on success and is truncated after the scene's macro-step limit
(``env.unwrapped.max_macro_steps``: 16 stacking, 20 sorting at 3 cubes, in proportion beyond). The
registered ``max_episode_steps`` (the ``TimeLimit`` that ``gym.make`` adds) is the longest limit of
any size (``policies.core.tasks.longest_macro_step_limit``), so it never truncates first.

Action masks: ``env.unwrapped.action_masks()`` and ``info["action_mask"]`` (after reset and every
step) are the (num_actions,) bool mask of the current state, True where the macro-action's
preconditions hold (``TaskSpec.action_mask``, the symbolic model's ``inapplicable_reason``, which
every backend's primitives check before they move): what ``sb3_contrib.MaskablePPO`` reads. A
masked action may still be taken; it fails in zero control steps with its reason.

``info`` after a step: ``duration`` (low-level control steps the option took), ``success``,
``primitive_success``, ``failure_reason`` (None on success), ``macro_action`` (its name),
``macro_steps`` (so far), ``low_level_steps`` (so far), ``action_mask``.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np

from policies.core.controller import PrimitiveController, make_controller
from policies.core.geometry import NUM_CUBES
from policies.core.macro_actions import decode
from policies.core.state import STATE_BOUND, STATE_SLICES
from policies.core.tasks import get_task, goal_of


class ControllerEnv(gym.Env):
    """What every macro-action env over a primitive controller (``self.controller``) shares:
    rendering through it and closing it."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        return self.controller.render()

    def close(self):
        if getattr(self, "controller", None) is not None:
            self.controller.close()
            self.controller = None


class HierarchicalEnv(ControllerEnv):
    """Macro-action environment over any backend's primitive controller.

    Args:
        task: "stack" or "sort".
        backend: "maniskill" (default) or "robosuite".
        render_mode: None or "rgb_array".
        max_macro_steps: override the task's macro-step limit.
        num_cubes, initial_towers, state_layout: the scene's size, towers at the start, and the
            observation layout (``policies.core.tasks.get_task``).
        **backend_kwargs: passed to the backend's controller (e.g. ``sim_backend``).
    """

    def __init__(
        self,
        task: str = "stack",
        backend: str = "maniskill",
        render_mode: Optional[str] = None,
        max_macro_steps: Optional[int] = None,
        num_cubes: int = NUM_CUBES,
        initial_towers: bool = False,
        state_layout: Optional[str] = None,
        **backend_kwargs: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.task = get_task(task, num_cubes, initial_towers, state_layout)
        self.backend = backend
        self.render_mode = render_mode
        self.max_macro_steps = int(max_macro_steps or self.task.max_macro_steps)
        self.observation_space = gym.spaces.Box(-STATE_BOUND, STATE_BOUND, shape=(self.task.observation_dim,),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Discrete(self.task.num_actions)
        self.controller: PrimitiveController = make_controller(
            backend, self.task, render=render_mode is not None, **backend_kwargs
        )
        self._macro_steps = 0
        self._low_level_steps = 0
        self._obs: Optional[np.ndarray] = None

    def _base_info(self, obs: np.ndarray) -> dict[str, Any]:
        return {
            "task": self.task.name,
            "task_id": self.task.task_id,
            "goal": obs[STATE_SLICES["goal"]].copy() if self.task.state_layout == "vector" else goal_of(obs),
            "macro_steps": self._macro_steps,
            "low_level_steps": self._low_level_steps,
            "action_mask": self.task.action_mask(obs),
        }

    def action_masks(self) -> np.ndarray:
        """(num_actions,) bool: True where a macro-action is applicable in the current state (the
        ``action_masks()`` method that ``sb3_contrib``'s maskable algorithms call)."""
        if self._obs is None:
            raise RuntimeError("call reset() before action_masks()")
        return self.task.action_mask(self._obs)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is None:
            # Draw the simulator's episode seed from our own (seeded) generator: reproducible runs.
            seed = int(self.np_random.integers(2**31 - 1))
        obs = self.controller.reset(seed=seed, options=options)
        self._macro_steps = 0
        self._low_level_steps = 0
        self._obs = obs
        info = self._base_info(obs)
        info["optimal_plan_length"] = self.task.optimal_plan_length(obs)
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        macro = decode(action, self.task.num_cubes)  # ValueError for an index outside the vocabulary
        result = self.controller.execute(macro)
        self._macro_steps += 1
        self._low_level_steps += result.steps
        obs = self.controller.abstract_state()
        self._obs = obs
        success = bool(self.controller.evaluate()["success"])
        terminated = success
        truncated = (not terminated) and self._macro_steps >= self.max_macro_steps
        info = self._base_info(obs)
        info.update(
            duration=int(result.steps),
            success=success,
            primitive_success=bool(result.success),
            failure_reason=result.reason,
            macro_action=macro.name,
        )
        return obs, float(success), terminated, truncated, info
