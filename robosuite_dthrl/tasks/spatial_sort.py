"""``SpatialSort``: sort cubes into the bins of their colour, ignoring distractors, as a robosuite
environment (the task card is the class docstring; the same task as
``maniskill_dthrl.tasks.spatial_sort``)."""

from policies.core.tasks import SORT
from robosuite_dthrl.tasks.base import RobosuiteTabletopEnv


class SpatialSort(RobosuiteTabletopEnv):
    """**Task description:** three fixed slots hold three open-top bins drawn at random from red,
    green, blue, brown and black (brown and black are distractors); three cubes (red, green,
    blue) lie on the table. Put every cube whose colour-matching bin is present inside that bin.

    **Goal:** observed as a per-cube one-hot target support (the ``goal`` observable; "in slot k"
    for a cube whose bin stands in slot k, "any" for one whose bin is absent) and the bin type in
    each slot (``slot_containers``).

    **Episode initialisation:** at each reset, from robosuite's ``env.rng``: which three bins are
    present and in which slot (placed through ``model.body_pos``), cube xy positions
    (non-overlapping, in ``geometry.CUBE_SPAWN_*``) and yaw; the robot's joints get robosuite's
    ``initialization_noise``. ``get_ep_meta()`` returns the episode (``episode_config``,
    ``goal_supports``, ``robot_init_qpos``); ``set_ep_meta(meta)`` before ``reset()`` reproduces it,
    and so does ``reset_from_xml_string`` with a model saved by ``sim.model.get_xml()`` (which
    carries it); ``set_episode_config`` sets a given scene (``policies.core.tasks.EpisodeConfig``)
    for the next reset.

    **Success conditions:** each cube whose bin is present rests inside it, every cube is
    static, and no cube is grasped. Cubes without a bin carry no requirement.

    **Reward:** 1 on success, else 0; with ``reward_shaping=True`` the staged reward of
    ``policies.core.reward`` divided by its maximum (2 per met relation, a cube without a bin
    counting as met, then reach / grasp / carry the first cube not yet in its bin; 1 on
    success); times ``reward_scale``.
    """

    task_spec = SORT
