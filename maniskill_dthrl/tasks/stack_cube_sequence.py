"""StackCubeSequence-v1: stack three cubes in a sampled order (the task card is the class docstring)."""

from mani_skill.utils.registration import register_env

from maniskill_dthrl.tasks.common import MAX_EPISODE_STEPS, ManiSkillTabletopEnv
from policies.core.tasks import STACK


@register_env(STACK.maniskill_id, max_episode_steps=MAX_EPISODE_STEPS)
class StackCubeSequenceEnv(ManiSkillTabletopEnv):
    """**Task description:** three distinct cubes (red, green, blue) lie on the table; a target
    order (bottom to top) is sampled per episode. Stack them in that order and let go.

    **Goal:** observed as a per-cube one-hot target support (``goal`` in the extra observations):
    the bottom cube on the table, the middle one on the bottom one, the top one on the middle one.

    **Randomizations (episode initialisation):** cube xy positions (non-overlapping, at least
    10 cm apart, in ``geometry.CUBE_SPAWN_*``) and yaw; the target order; the robot's initial
    joint positions (small noise). ``reset(options={"episode_config": ...})`` sets a given scene
    instead (``policies.core.tasks.EpisodeConfig``).

    **Success conditions:** the middle cube rests on the bottom one and the top cube on the
    middle one (within ``policies.core.geometry`` tolerances), every cube is static, and no cube
    is grasped.

    **Reward:** ``sparse`` 1 on success; ``dense`` / ``normalized_dense`` the staged reward of
    ``policies.core.reward`` (2 per met relation, then reach / grasp / carry the lowest cube of
    the tower not yet in place; 9, or 1 normalized, on success).
    """

    task_spec = STACK
