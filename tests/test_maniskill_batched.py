"""One code path: the batched torch task logic of the ManiSkill tasks (``maniskill_dthrl.tasks.batched``,
what the GPU simulation runs) driven with the CPU simulation's tensors, against the CPU shortcuts
and ``policies.core``'s NumPy definitions; the seeds -> scenes mapping as it was before the batched
rewrite; and the CPU dry run of the GPU check."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import maniskill_dthrl  # noqa: F401
from maniskill_dthrl.tasks import batched
from policies.core import geometry as g
from policies.core.reward import staged_reward
from policies.core.scene import SCENE_SIZES
from policies.core.tasks import get_task, goal_levels

# The initial abstract state of seeds 0-2, recorded with the code before the batched rewrite
# (gym.make(id, obs_mode="state", sim_backend="physx_cpu"), reset(seed=s); 6 decimals).
INITIAL_STATES = {
    ("StackCubeSequence-v1", 0): [
        1, 0, -0.077489, 0.011558, 0.02, 0.486557, 0.873649, -0.117752, 0.170239, 0.02, 0.874852,
        -0.484391, -0.207214, -0.165148, 0.02, 0.650054, 0.759888, 0.012254, 0.038011, 0.182152, 0.08, 0,
        0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0,
        0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0,
        0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0,
        0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0,
    ],
    ("StackCubeSequence-v1", 1): [
        1, 0, -0.21507, 0.068187, 0.02, 0.99973, -0.023225, -0.19473, -0.120759, 0.02, -0.992664,
        0.120909, -0.075866, 0.187305, 0.02, -0.034906, -0.999391, -0.017084, 0.014566, 0.164618, 0.08, 0,
        0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0,
        0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0,
        1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0,
        0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0,
    ],
    ("StackCubeSequence-v1", 2): [
        1, 0, -0.108196, 0.011657, 0.02, 0.131467, 0.991321, -0.186801, 0.114134, 0.02, 0.997549,
        -0.069975, -0.067619, -0.168142, 0.02, -0.972354, -0.233511, 0.009448, -0.03557, 0.183168, 0.08, 0,
        0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0,
        0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0,
        1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0,
        0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0,
    ],
    ("SpatialSort-v1", 0): [
        0, 1, -0.077489, 0.011558, 0.02, 0.486557, 0.873649, -0.117752, 0.170239, 0.02, 0.874852,
        -0.484391, -0.207214, -0.165148, 0.02, 0.650054, 0.759888, 0.012254, 0.038011, 0.182152, 0.08, 0,
        0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1,
        0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0,
        0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0,
        1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1,
    ],
    ("SpatialSort-v1", 1): [
        0, 1, -0.21507, 0.068187, 0.02, 0.99973, -0.023225, -0.19473, -0.120759, 0.02, -0.992664,
        0.120909, -0.075866, 0.187305, 0.02, -0.034906, -0.999391, -0.017084, 0.014566, 0.164618, 0.08, 0,
        0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0,
        1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0,
        0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0,
        0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0,
    ],
    ("SpatialSort-v1", 2): [
        0, 1, -0.108196, 0.011657, 0.02, 0.131467, 0.991321, -0.186801, 0.114134, 0.02, 0.997549,
        -0.069975, -0.067619, -0.168142, 0.02, -0.972354, -0.233511, 0.009448, -0.03557, 0.183168, 0.08, 0,
        0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0,
        0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0,
        0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1,
        0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1,
    ],
}


@pytest.mark.sim
@pytest.mark.parametrize("cpu_shortcuts", [True, False])
def test_seeds_give_the_scenes_they_gave_before(cpu_shortcuts):
    for env_id in ("StackCubeSequence-v1", "SpatialSort-v1"):
        env = gym.make(env_id, obs_mode="state", sim_backend="physx_cpu", render_backend="none", cpu_shortcuts=cpu_shortcuts)
        assert env.unwrapped.cpu_shortcuts == cpu_shortcuts
        for seed in range(3):
            env.reset(seed=seed)
            np.testing.assert_allclose(env.unwrapped.abstract_states()[0], INITIAL_STATES[env_id, seed], atol=2e-6,
                                       err_msg=f"{env_id}, seed {seed}")
        env.close()


# ---- the batched path against the CPU shortcuts, at every control step of expert episodes ------
class BothPaths(gym.Wrapper):
    """Around the ManiSkill task of a primitive controller: after every control step, what the
    task computes through its CPU shortcuts (as the episode runs) and through the batched path,
    on the same live state, with the inputs of the batched functions."""

    def __init__(self, env):
        super().__init__(env)
        self.steps: list[dict] = []

    @staticmethod
    def _outputs(sim) -> dict:
        info = sim.evaluate()
        return dict(info, poses=sim.cube_poses().clone(), tcp=sim.tcp_pose().clone(), relations=sim.relations(),
                    reward=sim.compute_dense_reward(None, None, info))

    def step(self, action):
        result = self.env.step(action)
        sim = self.env.unwrapped
        shortcut = self._outputs(sim)
        sim._cpu_shortcuts_asked = False
        try:
            batched_path = self._outputs(sim)
            fingers = (sim.agent.finger1_link, sim.agent.finger2_link)
            inputs = dict(
                pose_before=sim._cube_poses_before.clone(), goal_onehot=sim.goal_onehot().clone(),
                goal_supports=sim.goal_supports.clone(), levels=sim._goal_level.clone(),
                has_container=sim.slot_containers != g.CONTAINER_NONE, opening=sim.gripper_opening(),
                finger_quat=sim._raw_poses(fingers)[..., 3:],
                finger_forces=torch.stack([torch.stack([sim.scene.get_pairwise_contact_forces(f, c) for c in sim.cubes], 1)
                                           for f in fingers]),
            )
        finally:
            sim._cpu_shortcuts_asked = True
        self.steps.append({"shortcut": shortcut, "batched": batched_path, "inputs": inputs})
        return result


EPISODES = {"stack": 0, "sort": 1}  # task: expert seed (sort seed 1 has bins and a cube without one)


@pytest.fixture(scope="module")
def expert_steps():
    """{task: the per-step records of one expert episode (``BothPaths.steps``)}."""
    from policies.core.expert import run_expert_episode

    steps = {}
    for task, seed in EPISODES.items():
        env = gym.make(get_task(task).gym_id, backend="maniskill", reward_mode="dense", disable_env_checker=True)
        controller = env.unwrapped.controller
        controller.env = both = BothPaths(controller.env)
        controller._control_step = both.step  # the whole env.step at every control step, not the lean one
        record = run_expert_episode(env, seed)
        assert record.success, record
        steps[task] = both.steps
        env.close()
    return steps


@pytest.mark.sim
@pytest.mark.parametrize("task", list(EPISODES))
def test_batched_path_gives_the_cpu_shortcuts_outputs_at_every_step(expert_steps, task):
    steps = expert_steps[task]
    for t, step in enumerate(steps):
        shortcut, batched_path = step["shortcut"], step["batched"]
        assert shortcut.keys() == batched_path.keys()
        for key, value in shortcut.items():
            assert torch.equal(value, batched_path[key]), f"{task}, step {t}: {key} {value} vs {batched_path[key]}"
    seen = lambda key: bool(torch.stack([s["shortcut"][key].any() for s in steps]).any())
    assert seen("cube_grasped") and seen("success") and not seen("fail")  # the paths were compared where it matters


@pytest.mark.sim
def test_batched_functions_on_one_batch_of_every_recorded_step(expert_steps):
    """Every recorded step of both tasks as one batch (b ~ 400 sub-scenes: ManiSkill's CPU backend
    has one per process): the batched functions give each row what they gave it alone, and the
    staged reward is the core's NumPy one."""
    steps = [s for task in EPISODES for s in expert_steps[task]]
    cat = lambda part, key: torch.cat([s[part][key] for s in steps])
    poses, before = cat("shortcut", "poses"), cat("inputs", "pose_before")
    slot_xy = g.slots_xy(3)

    relations = g.relation_matrix(poses[..., :3], cat("inputs", "has_container"), slot_xy)
    assert torch.equal(relations, cat("shortcut", "relations"))
    closed_limit = 2 * g.CUBE_HALF_SIZE + 0.02
    grasped = batched.grasped_from_finger_forces(torch.cat([s["inputs"]["finger_forces"] for s in steps], 1),
                                                 cat("inputs", "finger_quat"), cat("inputs", "opening"), closed_limit)
    assert torch.equal(grasped, cat("shortcut", "cube_grasped"))
    info = batched.evaluate(poses, before, relations, grasped, cat("inputs", "goal_onehot"), control_freq=20)
    for key, value in info.items():
        assert torch.equal(value, cat("shortcut", key)), key

    tcp = cat("shortcut", "tcp")[:, :3]
    goals, levels = cat("inputs", "goal_supports"), cat("inputs", "levels")
    reward = batched.staged_reward(poses[..., :3], tcp, goals, info["cube_satisfied"], grasped, info["success"], levels)
    assert torch.equal(reward, cat("shortcut", "reward"))
    core = staged_reward(poses[..., :3].numpy(), tcp.numpy(), goals.numpy(), info["cube_satisfied"].numpy(), grasped.numpy(),
                         info["success"].numpy(), levels.numpy())
    np.testing.assert_allclose(reward.numpy(), core, atol=2e-6)
    assert len(np.unique(np.round(core, 3))) > 20  # reach, grasp, carry and relations all moved it


# ---- the batched functions alone (no simulator) ------------------------------------------------
@pytest.mark.parametrize("task, num_cubes", [("stack", 3), ("stack", 6), ("sort", 3), ("sort", 5)])
def test_staged_reward_in_torch_is_the_core_reward(task, num_cubes):
    spec = get_task(task, num_cubes)
    rng = np.random.default_rng(num_cubes)
    configs = [spec.sample_config(np.random.RandomState(seed)) for seed in range(256)]
    goals = np.stack([spec.goal_supports(c) for c in configs])
    levels = np.stack([goal_levels(goal) for goal in goals])
    b, n = goals.shape
    cube_pos = rng.uniform([-0.3, -0.3, 0.0], [0.2, 0.3, 0.2], size=(b, n, 3))
    tcp = rng.uniform([-0.3, -0.3, 0.0], [0.2, 0.3, 0.3], size=(b, 3))
    satisfied, grasped, success = rng.random((b, n)) < 0.5, rng.random((b, n)) < 0.3, rng.random(b) < 0.1
    satisfied[:8] = True  # some episodes with every goal met (no next cube)
    expected = staged_reward(cube_pos, tcp, goals, satisfied, grasped, success, levels)
    t = lambda a, dtype=torch.float64: torch.as_tensor(a, dtype=dtype)
    got = batched.staged_reward(t(cube_pos), t(tcp), t(goals, torch.long), t(satisfied, torch.bool), t(grasped, torch.bool),
                                t(success, torch.bool), t(levels, torch.long))
    np.testing.assert_allclose(got.numpy(), expected, rtol=0, atol=1e-12)  # float64: the same arithmetic
    got32 = batched.staged_reward(t(cube_pos, torch.float32), t(tcp, torch.float32), t(goals, torch.long),
                                  t(satisfied, torch.bool), t(grasped, torch.bool), t(success, torch.bool), t(levels, torch.long))
    assert got32.dtype == torch.float32
    np.testing.assert_allclose(got32.numpy(), expected, atol=2e-6)


@pytest.mark.parametrize("num_cubes", [3, 5])
def test_episode_initialisation_tensors_for_many_sub_scenes(num_cubes):
    spec = get_task("sort", num_cubes)
    configs = [spec.sample_config(np.random.RandomState(seed)) for seed in range(64)]
    episode = batched.episode_tensors(configs, "cpu")
    b = len(configs)
    assert episode["cube_xyz"].shape == (b, num_cubes, 3) and episode["cube_quat"].dtype == torch.float32
    for i, config in enumerate(configs):
        np.testing.assert_array_equal(episode["cube_xyz"][i].numpy(), config.cube_xyz.astype(np.float32))
        half = config.cube_yaw / 2  # what the scene was set with before: NumPy in float64, then rounded
        quat = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], -1).astype(np.float32)
        np.testing.assert_array_equal(episode["cube_quat"][i].numpy(), quat)
        np.testing.assert_array_equal(episode["goal_levels"][i].numpy(), goal_levels(spec.goal_supports(config)))
    codes = torch.tensor(spec.scene.container_pool())
    parked = torch.stack([torch.tensor([2.0 + c, 2.0, -5.0]) for c in codes.tolist()])
    slot_xy = torch.tensor(g.slots_xy(num_cubes), dtype=torch.float32)
    where = batched.container_positions(episode["slot_containers"], codes, slot_xy, parked)
    for i, config in enumerate(configs):
        for k, code in enumerate(codes.tolist()):
            slots = np.flatnonzero(config.slot_containers == code)
            expected = [*g.slots_xy(num_cubes)[slots[0]], 0.0] if len(slots) else parked[k].tolist()
            np.testing.assert_allclose(where[i, k].numpy(), expected, atol=1e-7)


def test_lost_cubes_and_the_reach_that_defines_them():
    base_x = g.ROBOT_BASE_XYZ[0]
    pos = np.array([[[-0.1, 0.0, 0.02], [-0.1, 0.0, -0.01], [base_x + g.ROBOT_REACH + 0.001, 0.0, 0.02]]])
    np.testing.assert_array_equal(g.cubes_lost(pos), [[False, True, True]])
    assert torch.equal(g.cubes_lost(torch.as_tensor(pos, dtype=torch.float32)), torch.tensor([[False, True, True]]))
    # No place of any task is out of reach: the spawn regions' corners at every size, the bins'
    # outer corners at every sorting size (stacking leaves its slots empty).
    for task, sizes in SCENE_SIZES.items():
        for num_cubes in sizes:
            (x_lo, x_hi), (y_lo, y_hi) = g.spawn_region(num_cubes)
            corners = [(x, y) for x in (x_lo, x_hi) for y in (y_lo, y_hi)]
            if task == "sort":
                half = g.CONTAINER_OUTER_HALF
                corners += [(sx + dx, sy + dy) for sx, sy in g.slots_xy(num_cubes) for dx in (-half, half) for dy in (-half, half)]
            places = np.array([[x, y, g.CUBE_HALF_SIZE] for x, y in corners])
            assert not g.cubes_lost(places).any(), (task, num_cubes)


# ---- the GPU check's dry run -------------------------------------------------------------------
@pytest.mark.sim
@pytest.mark.slow
def test_gpu_check_dry_run(tmp_path):
    """``python -m maniskill_dthrl.gpu_check --cpu``: the GPU check's steps on one CPU sub-scene
    through the batched path (``scripts/gpu_check.sh --cpu`` adds ManiSkill's benchmark, ~1 min)."""
    from maniskill_dthrl import gpu_check

    out = tmp_path / "gpu_check.json"
    assert gpu_check.main(["--cpu", "--out", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["failed"] == [] and len(summary["checks"]) == 6
    rows = [row for row in summary["checks"] if "known_scenes" in row]
    assert {(row["task"], row["num_cubes"]) for row in rows} == {("stack", 3), ("stack", 6), ("sort", 3), ("sort", 5)}
    assert all(row["known_scenes"] == {"finished": 2, "out_of_reach": 1} for row in rows)
