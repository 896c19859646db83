"""SpatialSort-v1: sort cubes into the bins of their colour, ignoring distractors (the task card
is the class docstring)."""

from mani_skill.utils.registration import register_env

from maniskill_dthrl.tasks.common import MAX_EPISODE_STEPS, ManiSkillTabletopEnv
from policies.core.tasks import SORT


@register_env(SORT.maniskill_id, max_episode_steps=MAX_EPISODE_STEPS)
class SpatialSortEnv(ManiSkillTabletopEnv):
    """**Task description:** three fixed slots hold three open-top bins drawn at random from red,
    green, blue, brown and black (brown and black are distractors); three cubes (red, green,
    blue) lie on the table. Put every cube whose colour-matching bin is present inside that bin.

    **Goal:** observed as a per-cube one-hot target support (``goal`` in the extra observations;
    "in slot k" for a cube whose bin stands in slot k, "any" for one whose bin is absent) and the
    bin type in each slot (``slot_containers``).

    **Randomizations (episode initialisation):** which three bins are present and in which slot;
    cube xy positions (non-overlapping, in ``geometry.CUBE_SPAWN_*``) and yaw; the robot's initial
    joint positions (small noise). ``reset(options={"episode_config": ...})`` sets a given scene
    instead (``policies.core.tasks.EpisodeConfig``).

    **Success conditions:** each cube whose bin is present rests inside it, every cube is
    static, and no cube is grasped. Cubes without a bin carry no requirement.

    **Reward:** ``sparse`` 1 on success; ``dense`` / ``normalized_dense`` the staged reward of
    ``policies.core.reward`` (2 per met relation, a cube without a bin counting as met, then
    reach / grasp / carry the first cube not yet in its bin; 9, or 1 normalized, on success).
    """

    task_spec = SORT
