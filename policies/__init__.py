"""DT-HRL's backend-agnostic core: tasks, macro-actions, abstract state, the primitive-controller
interface and the hierarchical Gymnasium environment. Importing it registers the gym ids
``DTHRL-Stack-v0``, ``DTHRL-Sort-v0``, ``DTHRL-Rearrange-v0`` and
``DTHRL-Approach-v0`` (the approach primitive's training env); no simulator is imported until an env is made."""

import os

# MuJoCo picks its OpenGL backend when it is first imported, by whichever package that is (ManiSkill
# may be first): headless EGL by default, set before any of them (set MUJOCO_GL yourself to override).
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

from policies.core.controller import BackendNotAvailableError, PrimitiveController, PrimitiveResult, make_controller  # noqa: E402
from policies.core.macro_actions import NUM_MACRO_ACTIONS, VOCABULARY, MacroAction, decode  # noqa: E402
from policies.core.state import STATE_DIM, STATE_SLICES, decode_state, encode_state  # noqa: E402
from policies.core.tasks import SORT, STACK, TASKS, EpisodeConfig, TaskSpec, get_task, longest_macro_step_limit  # noqa: E402

__version__ = "0.1.0"

for _spec in TASKS.values():
    if _spec.gym_id not in gym.registry:
        # The env truncates itself at its scene's macro-step limit (16 / 20 at 3 cubes, more for
        # larger scenes); the TimeLimit that make() adds for max_episode_steps is the longest of
        # those limits, so it never cuts an episode shorter than the env's own limit does.
        gym.register(
            id=_spec.gym_id,
            entry_point="policies.core.hier_env:HierarchicalEnv",
            kwargs={"task": _spec.name},
            max_episode_steps=longest_macro_step_limit(_spec.name),
        )
if "DTHRL-Rearrange-v0" not in gym.registry:  # the rearrangement family (policies.core.rearrange_env)
    from policies.core.rearrange import LONGEST_MACRO_STEP_LIMIT  # noqa: E402

    gym.register(id="DTHRL-Rearrange-v0", entry_point="policies.core.rearrange_env:RearrangeEnv",
                 max_episode_steps=LONGEST_MACRO_STEP_LIMIT)
if "DTHRL-Approach-v0" not in gym.registry:  # the learned approach primitive's training env
    gym.register(id="DTHRL-Approach-v0", entry_point="policies.primitives.approach_env:ApproachEnv")

__all__ = [
    "BackendNotAvailableError", "EpisodeConfig", "MacroAction", "NUM_MACRO_ACTIONS", "PrimitiveController",
    "PrimitiveResult", "SORT", "STACK", "STATE_DIM", "STATE_SLICES", "TASKS", "TaskSpec", "VOCABULARY",
    "decode", "decode_state", "encode_state", "get_task", "make_controller",
]
