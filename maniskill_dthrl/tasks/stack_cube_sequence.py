"""StackCubeSequence-v1: stack the cubes in a sampled order (the task card is the class docstring)."""

from mani_skill.utils.registration import register_env

from maniskill_dthrl.tasks.common import ManiSkillTabletopEnv
from policies.core.tasks import STACK

MAX_EPISODE_STEPS = 400
"""The registered low-level limit (control steps, 20 Hz: 20 s), for the task used on its own (RL
on control steps): about twice the scripted expert's longest 3-cube episode (212 steps over seeds
0-29), as ManiSkill's tasks size theirs by what solving takes (StackCube-v1 50, StackPyramid-v1
250). Larger scenes take longer (the expert's mean is 759 steps at 6 cubes from towers): pass
``gym.make(..., max_episode_steps=...)``. The primitive controller sets its own limit
(``maniskill_dthrl.controller.ManiSkillPrimitiveController``)."""


@register_env(STACK.maniskill_id, max_episode_steps=MAX_EPISODE_STEPS)
class StackCubeSequenceEnv(ManiSkillTabletopEnv):
    """**Task description:** three distinct cubes (red, green, blue) lie on the table; a target
    order (bottom to top) is sampled per episode. Stack them in that order and let go.
    ``num_cubes=N`` (3-6) for N cubes, ``initial_towers=True`` to start some of them in towers
    the goal does not want.

    **Supported robots:** ``panda`` (default), ``panda_wristcam``. Robot base at
    ``geometry.ROBOT_BASE_XYZ``; control modes: ManiSkill's Panda modes (the primitives use
    ``pd_joint_pos``, or ``pd_ee_pose`` on the old path).

    **Goal:** observed as a per-cube one-hot target support (``goal`` in the extra observations):
    the bottom cube on the table, the middle one on the bottom one, the top one on the middle one.

    **Randomizations (episode initialisation):** cube xy positions (non-overlapping, at least
    10 cm apart, in ``geometry.CUBE_SPAWN_*``) and yaw; the target order; the robot's initial
    joint positions (small noise). ``reset(options={"episode_config": ...})`` sets a given scene
    instead (``policies.core.tasks.EpisodeConfig``).

    **Success conditions:** the middle cube rests on the bottom one and the top cube on the
    middle one (within ``policies.core.geometry`` tolerances), every cube is static, and no cube
    is grasped.

    **Fail conditions:** a cube fell off the table (its centre below the table top) or lies
    beyond the robot's reach (``geometry.ROBOT_REACH``, 0.855 m horizontally from the base).
    Success or fail ends the episode (``terminated``); the sparse reward is then 1 or -1.

    **Reward:** ``sparse`` 1 on success, -1 on fail; ``dense`` / ``normalized_dense`` the staged
    reward of ``policies.core.reward`` (2 per met relation, then reach / grasp / carry the lowest
    cube of the tower not yet in place; 9, or 1 normalized, on success).

    **Cameras:** ``base_camera`` 128x128 (``obs_mode="rgb"`` etc.), ``render_camera`` 512x512;
    ``perception_cameras=True`` adds the perception primitive's two 256x256 RGB-D cameras.

    **Episode limit:** ``MAX_EPISODE_STEPS`` (400) control steps.
    """

    task_spec = STACK
