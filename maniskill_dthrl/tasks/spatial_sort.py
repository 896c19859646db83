"""SpatialSort-v1: sort cubes into the containers of their colour, ignoring distractors.

**Task description:** three fixed slots hold three open-top bins drawn at random from red,
green, blue, brown and black (brown and black are distractors); three cubes (red, green, blue)
lie on the table. Put every cube whose colour-matching bin is present inside that bin.

**Randomizations:** which three bins are present and in which slot; cube xy positions and yaw;
the robot's initial joint positions (small noise).

**Success conditions:** each cube whose bin is present rests inside it, every cube is static,
and no cube is grasped. Cubes without a bin carry no requirement.
"""

from mani_skill.utils.registration import register_env

from policies.core.tasks import SORT

from maniskill_dthrl.tasks.common import MAX_EPISODE_STEPS, DTHRLTabletopEnv


@register_env(SORT.maniskill_id, max_episode_steps=MAX_EPISODE_STEPS)
class SpatialSortEnv(DTHRLTabletopEnv):
    task_spec = SORT
