"""DT-HRL's backend-agnostic core: tasks, macro-actions, abstract state, the primitive-controller
interface and the hierarchical Gymnasium environment. Importing it registers the gym ids
``DTHRL-Stack-v0``, ``DTHRL-Sort-v0`` and
``DTHRL-Approach-v0`` (the approach primitive's training env); no simulator is imported until an env is made."""

import gymnasium as gym

from .controller import BackendNotAvailableError, PrimitiveController, PrimitiveResult, make_controller
from .macro_actions import NUM_MACRO_ACTIONS, VOCABULARY, MacroAction, decode
from .state import STATE_DIM, STATE_SLICES, decode_state, encode_state
from .tasks import SORT, STACK, TASKS, EpisodeConfig, TaskSpec, get_task

__version__ = "0.1.0"

for _spec in TASKS.values():
    if _spec.gym_id not in gym.registry:
        gym.register(
            id=_spec.gym_id,
            entry_point="policies.hier_env:HierarchicalEnv",
            kwargs={"task": _spec.name},
        )
if "DTHRL-Approach-v0" not in gym.registry:  # the learned approach primitive's training env
    gym.register(id="DTHRL-Approach-v0", entry_point="policies.approach_env:ApproachEnv")

__all__ = [
    "BackendNotAvailableError", "EpisodeConfig", "MacroAction", "NUM_MACRO_ACTIONS", "PrimitiveController",
    "PrimitiveResult", "SORT", "STACK", "STATE_DIM", "STATE_SLICES", "TASKS", "TaskSpec", "VOCABULARY",
    "decode", "decode_state", "encode_state", "get_task", "make_controller",
]
