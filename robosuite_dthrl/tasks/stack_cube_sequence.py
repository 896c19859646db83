"""``StackCubeSequence``: stack three cubes in a sampled order, as a robosuite environment (the
task card is the class docstring; the same task as ``maniskill_dthrl.tasks.stack_cube_sequence``)."""

from policies.core.tasks import STACK
from robosuite_dthrl.tasks.base import RobosuiteTabletopEnv


class StackCubeSequence(RobosuiteTabletopEnv):
    """**Task description:** three distinct cubes (red, green, blue) lie on the table; a target
    order (bottom to top) is sampled per episode. Stack them in that order and let go.

    **Goal:** observed as a per-cube one-hot target support (the ``goal`` observable): the bottom
    cube on the table, the middle one on the bottom one, the top one on the middle one.

    **Episode initialisation:** at each reset, from robosuite's ``env.rng``: cube xy positions
    (non-overlapping, at least 10 cm apart, in ``geometry.CUBE_SPAWN_*``) and yaw, and the target
    order; the robot's joints get robosuite's ``initialization_noise``. ``get_ep_meta()`` returns
    the episode (``episode_config``, ``goal_supports``, ``robot_init_qpos``); ``set_ep_meta(meta)``
    before ``reset()`` reproduces it, and so does ``reset_from_xml_string`` with a model saved by
    ``sim.model.get_xml()`` (which carries it); ``set_episode_config`` sets a given scene
    (``policies.core.tasks.EpisodeConfig``) for the next reset.

    **Success conditions:** the middle cube rests on the bottom one and the top cube on the
    middle one (within ``policies.core.geometry`` tolerances), every cube is static, and no cube
    is grasped (robosuite's grasp check).

    **Reward:** 1 on success, else 0; with ``reward_shaping=True`` the staged reward of
    ``policies.core.reward`` divided by its maximum (2 per met relation, then reach / grasp /
    carry the lowest cube of the tower not yet in place; 1 on success); times ``reward_scale``.
    """

    task_spec = STACK
