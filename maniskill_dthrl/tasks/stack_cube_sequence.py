"""StackCubeSequence-v1: stack three cubes in a sampled order.

**Task description:** three distinct cubes (red, green, blue) lie on the table; a target order
(bottom to top) is sampled per episode. Stack them in that order and let go.

**Randomizations:** cube xy positions (non-overlapping, at least 10 cm apart) and yaw; the
target order; the robot's initial joint positions (small noise).

**Success conditions:** the middle cube rests on the bottom one and the top cube on the middle
one (within ``policies.core.geometry`` tolerances), every cube is static, and no cube is grasped.

The goal is observed as a per-cube one-hot target support (``goal`` in the extra observations).
"""

from mani_skill.utils.registration import register_env

from policies.core.tasks import STACK

from maniskill_dthrl.tasks.common import MAX_EPISODE_STEPS, DTHRLTabletopEnv


@register_env(STACK.maniskill_id, max_episode_steps=MAX_EPISODE_STEPS)
class StackCubeSequenceEnv(DTHRLTabletopEnv):
    task_spec = STACK
