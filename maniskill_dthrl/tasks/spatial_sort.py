"""SpatialSort-v1: sort cubes into the bins of their colour, ignoring distractors (the task card
is the class docstring)."""

from mani_skill.utils.registration import register_env

from maniskill_dthrl.tasks.common import ManiSkillTabletopEnv
from policies.core.tasks import SORT

MAX_EPISODE_STEPS = 600
"""The registered low-level limit (control steps, 20 Hz: 30 s), for the task used on its own:
about twice the scripted expert's longest 3-cube episode (315 steps over seeds 0-29, six
macro-actions), as ManiSkill's tasks size theirs by what solving takes. Larger scenes take longer:
pass ``gym.make(..., max_episode_steps=...)``. The primitive controller sets its own limit."""


@register_env(SORT.maniskill_id, max_episode_steps=MAX_EPISODE_STEPS)
class SpatialSortEnv(ManiSkillTabletopEnv):
    """**Task description:** three fixed slots hold three open-top bins drawn at random from red,
    green, blue, brown and black (brown and black are distractors); three cubes (red, green,
    blue) lie on the table. Put every cube whose colour-matching bin is present inside that bin.
    ``num_cubes=N`` (3-5) for N cubes and N slots, ``initial_towers=True`` to start some cubes
    in towers.

    **Supported robots:** ``panda`` (default), ``panda_wristcam``. Robot base at
    ``geometry.ROBOT_BASE_XYZ``; control modes: ManiSkill's Panda modes (the primitives use
    ``pd_joint_pos``, or ``pd_ee_pose`` on the old path).

    **Goal:** observed as a per-cube one-hot target support (``goal`` in the extra observations;
    "in slot k" for a cube whose bin stands in slot k, "any" for one whose bin is absent) and the
    bin type in each slot (``slot_containers``).

    **Randomizations (episode initialisation):** which three bins are present and in which slot;
    cube xy positions (non-overlapping, in ``geometry.CUBE_SPAWN_*``) and yaw; the robot's initial
    joint positions (small noise). ``reset(options={"episode_config": ...})`` sets a given scene
    instead (``policies.core.tasks.EpisodeConfig``).

    **Success conditions:** each cube whose bin is present rests inside it, every cube is
    static, and no cube is grasped. Cubes without a bin carry no requirement.

    **Fail conditions:** a cube fell off the table (its centre below the table top) or lies
    beyond the robot's reach (``geometry.ROBOT_REACH``, 0.855 m horizontally from the base; the
    bins' far corners lie within 0.85 m at 5 slots). Success or fail ends the episode
    (``terminated``); the sparse reward is then 1 or -1.

    **Reward:** ``sparse`` 1 on success, -1 on fail; ``dense`` / ``normalized_dense`` the staged
    reward of ``policies.core.reward`` (2 per met relation, a cube without a bin counting as met,
    then reach / grasp / carry the first cube not yet in its bin; 9, or 1 normalized, on success).

    **Cameras:** ``base_camera`` 128x128 (``obs_mode="rgb"`` etc.), ``render_camera`` 512x512;
    ``perception_cameras=True`` adds the perception primitive's two 256x256 RGB-D cameras.

    **Episode limit:** ``MAX_EPISODE_STEPS`` (600) control steps.
    """

    task_spec = SORT
