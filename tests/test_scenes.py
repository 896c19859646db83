"""Scenes of any size (policies.core.scene) and the symbolic model and planner over them
(policies.core.symbolic): the 3-cube codes and plans unchanged, optimal plans at every size."""

from collections import deque

import numpy as np
import pytest

from policies.core import geometry as g
from policies.core.macro_actions import VOCABULARY, decode, vocabulary
from policies.core.scene import SCENE_SIZES, checked_size, scene_of
from policies.core.symbolic import (
    GoalDistances,
    SymbolicState,
    inapplicable_reason,
    moves_needed,
    symbolic_goal_reached,
    symbolic_transition,
)
from policies.core.tasks import SORT, STACK, get_task, symbolic_state


def test_three_cube_scene_keeps_todays_codes_and_vocabulary():
    three = scene_of(3)
    assert (three.table, three.on_cube(0), three.in_slot(0), three.any, three.num_support_codes, three.held, three.off) == \
           (g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE, g.SUPPORT_IN_SLOT, g.SUPPORT_ANY, g.NUM_SUPPORT_CODES, g.SUPPORT_HELD,
            g.SUPPORT_OFF) == (0, 1, 4, 7, 8, 8, 9)
    assert vocabulary(3) == VOCABULARY and [a.name for a in VOCABULARY][:4] == ["pick(red)", "pick(green)", "pick(blue)",
                                                                                 "place_on(red)"]
    assert three.container_pool() == (1, 2, 3, 4, 5)  # red, green, blue, brown, black: today's sorting pool
    assert [three.container_for_cube(c) for c in range(3)] == [g.container_for_cube(c) for c in range(3)]


@pytest.mark.parametrize("n", [4, 5, 6])
def test_larger_scenes_extend_the_codes(n):
    scene = scene_of(n)
    names = [a.name for a in vocabulary(n)]
    assert len(names) == 3 * n + 1 == len(set(names))
    assert names[n - 1] == f"pick({scene.cube_names[-1]})" and names[-1] == "put_down(table)"
    assert decode(f"place_in(slot{n - 1})", n).index == 3 * n - 1
    with pytest.raises(ValueError, match=rf"\[0, {3 * n + 1}\)"):
        decode(3 * n + 1, n)
    assert [scene.support_name(c) for c in (scene.on_cube(n - 1), scene.in_slot(n - 1), scene.any, scene.off)] == \
           [f"on({scene.cube_names[-1]})", f"in(slot{n - 1})", "any", "off"]
    pool = scene.container_pool()
    assert len(pool) == n + 2 and all(scene.container_for_cube(c) in pool for c in range(n))


@pytest.mark.parametrize("task, bad, message", [
    ("stack", 0, "one of 3, 4, 5, 6"), ("stack", 2, "one of 3, 4, 5, 6"), ("stack", 7, "got 7"),
    ("sort", 6, "one of 3, 4, 5 for sort"), ("stack", "5", "an integer"), ("stack", 5.0, "an integer"),
    ("stack", True, "an integer"), ("stack", None, "an integer"),
])
def test_bad_sizes_are_refused_clearly(task, bad, message):
    with pytest.raises(ValueError, match=message):
        checked_size(task, bad)


def test_sizes_accept_numpy_integers():
    assert checked_size("sort", np.int64(5)) == 5 and all(checked_size(t, n) == n for t in SCENE_SIZES for n in SCENE_SIZES[t])


# ---- the planner ---------------------------------------------------------------------------------

def _tower_supports(n: int, towers) -> tuple[int, ...]:
    """Support codes of cubes in ``towers`` (each bottom to top) on the table."""
    scene, supports = scene_of(n), [None] * n
    for tower in towers:
        supports[tower[0]] = scene.table
        for lower, upper in zip(tower[:-1], tower[1:]):
            supports[upper] = scene.on_cube(lower)
    return tuple(supports)


def _bfs_plan(task, start: SymbolicState, goal) -> list[int]:
    """An independent reference: breadth-first search, ties to the lower action index."""
    if symbolic_goal_reached(start, goal):
        return []
    parents = {start: (start, -1)}
    frontier = deque([start])
    while frontier:
        sym = frontier.popleft()
        for action in vocabulary(len(goal)):
            if inapplicable_reason(task, sym, action) is None and (nxt := symbolic_transition(sym, action)) not in parents:
                parents[nxt] = (sym, action.index)
                if symbolic_goal_reached(nxt, goal):
                    plan = []
                    while nxt != start:
                        nxt, a = parents[nxt]
                        plan.append(a)
                    return plan[::-1]
                frontier.append(nxt)
    raise AssertionError("goal unreachable")


def _reachable(task, start: SymbolicState, n: int) -> set:
    seen, frontier = {start}, [start]
    while frontier:
        sym = frontier.pop()
        for action in vocabulary(n):
            if inapplicable_reason(task, sym, action) is None and (nxt := symbolic_transition(sym, action)) not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    return seen


def test_reversing_a_five_tower_takes_ten_steps_in_order():
    goal = _tower_supports(5, [(4, 3, 2, 1, 0)])
    start = SymbolicState(_tower_supports(5, [(0, 1, 2, 3, 4)]), -1)
    plan = GoalDistances(STACK, goal).plan(start)
    # pick(4) put_down, then each cube onto the one that was above it: pick(3) place_on(4), ...
    assert plan == [4, 15, 3, 9, 2, 8, 1, 7, 0, 6]
    assert moves_needed(start, goal) == 10  # the bound is tight here


def test_six_cubes_in_two_wrong_towers():
    goal = _tower_supports(6, [(2, 5, 1, 4, 0, 3)])
    start = SymbolicState(_tower_supports(6, [(0, 1, 2), (3, 4, 5)]), -1)
    distances = GoalDistances(STACK, goal)
    plan = distances.plan(start)
    assert plan == _bfs_plan(STACK, start, goal)
    assert len(plan) == distances.distance(start) == 12  # every cube moves once: 2 is the only base that fits


@pytest.mark.parametrize("task, goals", [
    (STACK, [_tower_supports(3, [(0, 1, 2)]), _tower_supports(3, [(2, 0, 1)])]),
    (SORT, [(4, 7, 6), (7, 5, 4)]),  # red in slot 0, blue in slot 2 / green in slot 1, blue in slot 0
])
def test_three_cube_plans_are_the_breadth_first_ones(task, goals):
    for goal in goals:
        distances = GoalDistances(task, goal)
        for sym in _reachable(task, SymbolicState((0, 0, 0), -1), 3):
            assert distances.plan(sym) == _bfs_plan(task, sym, goal), sym


@pytest.mark.parametrize("task, n", [(STACK, 4), (SORT, 4)])
def test_bound_is_admissible_and_distances_exact(task, n):
    scene = scene_of(n)
    rng = np.random.default_rng(0)
    for _ in range(4):
        if task is STACK:
            goal = _tower_supports(n, [tuple(rng.permutation(n))])
        else:  # cubes to random slots, one with no requirement
            goal = [scene.in_slot(int(k)) for k in rng.permutation(n)]
            goal[int(rng.integers(n))] = scene.any
        distances = GoalDistances(task, goal)
        states = sorted(_reachable(task, SymbolicState((0,) * n, -1), n), key=repr)
        for i in rng.choice(len(states), 25, replace=False):
            sym = states[i]
            plan = distances.plan(sym)
            assert len(plan) == len(_bfs_plan(task, sym, goal)) == distances.distance(sym)
            assert moves_needed(sym, goal) <= len(plan)


def test_an_unreachable_goal_has_no_plan():
    scene = scene_of(4)
    fallen = SymbolicState((scene.off, 0, 0, 0), -1)
    assert GoalDistances(STACK, _tower_supports(4, [(0, 1, 2, 3)])).plan(fallen) is None


# ---- the object-centric state ----------------------------------------------------------------------

def test_object_state_is_the_fixed_vector_at_three_cubes():
    from policies.core.objects import OBJECT_STATE_DIM, from_vector, split_objects, to_vector
    from policies.core.state import decode_state, encode_state

    for task in (STACK, SORT):
        for seed in range(20):
            config = task.sample_config(np.random.RandomState(seed))
            vector = task.initial_state(config, tcp_pos=(0.01 * seed, -0.1, 0.2))
            if seed % 2:  # a cube held up at the TCP, another stacked on a third
                s = decode_state(vector)
                pos = s.cube_pos.copy()
                pos[0] = (0.01 * seed, -0.1, 0.2)
                pos[2] = pos[1] + (0, 0, 2 * g.CUBE_HALF_SIZE)
                vector = encode_state(s.task_id, pos, s.cube_yaw, (0.01 * seed, -0.1, 0.2), 0.04, 0,
                                      s.slot_containers, s.goal_supports)
            objects = from_vector(vector)
            assert objects.shape == (OBJECT_STATE_DIM,)
            np.testing.assert_allclose(to_vector(objects), vector, atol=1e-6)
            split = split_objects(objects)
            assert split.num_cubes == 3 and split.cube_mask.tolist() == [True] * 3 + [False] * 3
            assert tuple(split.supports) == symbolic_state(vector).supports
            assert split.held == (0 if seed % 2 else -1)


def test_object_state_of_five_cubes_round_trips_and_pads():
    from policies.core.objects import CUBE_FIELDS, encode_objects, split_objects, to_vector

    n, scene = 5, scene_of(5)
    xy = [(-0.2, -0.25), (-0.2, -0.1), (-0.2, 0.05), (-0.1, 0.2), (-0.1, -0.2)]
    pos = np.array([[x, y, g.CUBE_HALF_SIZE] for x, y in xy])
    pos[3] = pos[2] + (0, 0, 2 * g.CUBE_HALF_SIZE)  # cube 3 on cube 2
    slots = np.array([scene.container_for_cube(4), 4, 0, scene.container_for_cube(1), 5])
    sx, sy = g.slots_xy(n)[0]
    pos[4] = (sx, sy, g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE)  # cube 4 in slot 0's bin
    goal = [scene.any, scene.in_slot(3), scene.any, scene.any, scene.in_slot(0)]
    state = encode_objects(1, pos, np.zeros(n), (0, 0, 0.3), 0.08, -1, slots, goal)
    split = split_objects(state)
    assert split.num_cubes == 5 and split.slot_mask.sum() == 5 and split.task_id == 1
    assert split.goal_supports.tolist() == goal
    assert split.supports.tolist() == [scene.table, scene.table, scene.table, scene.on_cube(2), scene.in_slot(0)]
    assert split.slot_containers.tolist() == slots.tolist()
    np.testing.assert_allclose(split.cube_pos, pos, atol=1e-6)
    assert not split.cubes[5].any() and not split.slots[5].any()  # padding is zero
    assert split.cubes[3, CUBE_FIELDS["colour"]].argmax() == 3  # identity = colour
    with pytest.raises(ValueError, match="3 cubes"):
        to_vector(state)


# ---- tasks of every size, in the symbolic backend -----------------------------------------------

def test_task_sizes_and_their_refusals():
    from policies.core.tasks import get_task

    assert get_task("stack") is STACK and get_task("stack", 3, state_layout="vector") is STACK
    big = get_task("stack", 6, initial_towers=True)
    assert (big.num_actions, big.state_layout, big.max_macro_steps) == (19, "objects", 32)
    with pytest.raises(ValueError, match="state_layout='objects' for 5"):
        get_task("sort", 5, state_layout="vector")
    with pytest.raises(ValueError, match="one of 3, 4, 5 for sort"):
        get_task("sort", 6)
    with pytest.raises(ValueError, match="initial_towers must be True or False"):
        get_task("stack", 4, initial_towers="yes")


@pytest.mark.parametrize("bad", [0, 2, 7, "5"])
def test_gym_make_refuses_bad_sizes(bad):
    import gymnasium as gym

    with pytest.raises(ValueError, match="num_cubes must be"):
        gym.make("DTHRL-Stack-v0", backend="symbolic", num_cubes=bad)


@pytest.mark.parametrize("gym_id, n", [("DTHRL-Stack-v0", n) for n in (3, 4, 5, 6)] + [("DTHRL-Sort-v0", n) for n in (3, 4, 5)])
def test_every_size_passes_check_env(gym_id, n):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    for towers in (False, True):
        env = gym.make(gym_id, backend="symbolic", num_cubes=n, initial_towers=towers, disable_env_checker=True)
        check_env(env.unwrapped, skip_render_check=True)
        assert env.action_space.n == 3 * n + 1
        env.close()


def test_towers_start_stacked_and_seeds_repeat():
    import gymnasium as gym

    from policies.core.tasks import symbolic_state

    env = gym.make("DTHRL-Stack-v0", backend="symbolic", num_cubes=5, initial_towers=True, disable_env_checker=True)
    scene, lengths = scene_of(5), []
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        again, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, again)
        supports = symbolic_state(obs).supports
        assert any(scene.supporting_cube(c) >= 0 for c in supports)  # some cube starts on another
        goal = info["goal"]  # (5,) support codes: one cube on the table, each other on a cube
        assert goal.shape == (5,) and (goal == scene.table).sum() == 1
        assert len(set(goal.tolist())) == 5 and all(scene.supporting_cube(c) >= 0 for c in goal if c != scene.table)
        lengths.append(info["optimal_plan_length"])
    assert min(lengths) >= 8 and max(lengths) <= 16 and np.mean(lengths) > 9  # longer than the 8 steps from the table
    env.close()


@pytest.mark.parametrize("task, n", [("stack", 6), ("sort", 5)])
def test_symbolic_expert_is_optimal_at_the_largest_sizes(task, n):
    from policies.core.expert import run_expert

    report, _ = run_expert(task, "symbolic", episodes=10, progress=False, num_cubes=n, initial_towers=True)
    assert report.success_rate == 1.0 and report.optimal_on_successes == 1.0


def test_episode_config_of_five_cubes_round_trips():
    from policies.core.tasks import EpisodeConfig, get_task

    task = get_task("sort", 5, initial_towers=True)
    config = task.sample_config(np.random.RandomState(3))
    again = EpisodeConfig.from_dict(config.to_dict())
    assert again.num_cubes == 5 and again.to_dict() == config.to_dict()
    assert task.checked_config(config.to_dict()).to_dict() == config.to_dict()
    assert EpisodeConfig.from_abstract_state(task.initial_state(config)).to_dict()["slot_containers"] == \
           config.slot_containers.tolist()
    with pytest.raises(ValueError, match="5 cubes, this task 3"):
        get_task("sort").checked_config(config)


def _symbolic_episode(task: str, n: int, seed: int, initial_towers: bool = False):
    """A MacroEpisode of the symbolic expert at size ``n`` (no simulator)."""
    import gymnasium as gym

    from policies.data.dataset import MacroEpisode

    env = gym.make(f"DTHRL-{task.title()}-v0", backend="symbolic", num_cubes=n, initial_towers=initial_towers,
                   disable_env_checker=True, state_layout="objects" if n != 3 else None)
    obs, info = env.reset(seed=seed)
    spec, states, actions = env.unwrapped.task, [obs], []
    done = False
    while not done:
        actions.append(spec.optimal_plan(obs)[0])
        obs, _, terminated, truncated, _ = env.step(actions[-1])
        states.append(obs)
        done = terminated or truncated
    env.close()
    m = len(actions)
    return MacroEpisode(task=task, task_id=spec.task_id, states=np.stack(states), actions=np.array(actions),
                        durations=np.full(m, 40), rewards=np.r_[np.zeros(m - 1), 1.0].astype(np.float32),
                        primitive_success=np.ones(m, bool), quality="expert", success=True,
                        optimal_plan_length=info["optimal_plan_length"], seed=seed, backend="maniskill")


def test_datasets_of_other_sizes_are_version_two(tmp_path):
    import h5py

    from policies.data.dataset import DatasetError, load_dataset, write_dataset

    three = [_symbolic_episode("stack", 3, s) for s in range(2)]
    write_dataset(str(tmp_path / "three.h5"), three)
    with h5py.File(tmp_path / "three.h5", "r") as f:  # 3-cube data: version 1, as before sizes existed
        assert f.attrs["version"] == 1 and "state_layout" not in f.attrs and "num_cubes" not in f["episodes"]
    assert load_dataset(str(tmp_path / "three.h5")).num_cubes.tolist() == [3, 3]

    mixed = [_symbolic_episode("stack", 5, 0), _symbolic_episode("sort", 4, 1)]
    write_dataset(str(tmp_path / "mixed.h5"), mixed)
    data = load_dataset(str(tmp_path / "mixed.h5"))
    assert data.state_layout == "objects" and data.num_cubes.tolist() == [5, 4] and data.states.shape[1] == 349
    with h5py.File(tmp_path / "mixed.h5", "r") as f:
        assert f.attrs["version"] == 2 and f.attrs["num_actions"] == 16  # the largest vocabulary, 5 cubes
    again = data.episode(1)
    np.testing.assert_array_equal(again.actions, mixed[1].actions)
    assert again.num_cubes == 4 and again.goal.tolist()[4:] == [-1, -1]
    with pytest.raises(DatasetError, match="both state layouts"):
        write_dataset(str(tmp_path / "bad.h5"), three + mixed)


@pytest.mark.parametrize("command", [["collect", "--num-cubes", "7"], ["expert", "--task", "sort", "--num-cubes", "6"],
                                     ["collect", "--backend", "robosuite", "--num-cubes", "4"]])
def test_the_command_line_refuses_bad_scenes(command, capsys, tmp_path, monkeypatch):
    import importlib.metadata

    from policies.cli import main

    monkeypatch.setattr(importlib.metadata, "version", lambda package: "3.9.0")  # a MuJoCo that aborts on towers
    out = str(tmp_path / ("x.hdf5" if "robosuite" in command else "x.h5"))
    assert main([*command, "--episodes", "1", *(["--out", out] if command[0] == "collect" else [])]) == 2
    err = capsys.readouterr().err
    assert "num_cubes must be one of" in err or "mujoco 3.9.0's box-box collider" in err
    assert list(tmp_path.iterdir()) == []


def test_put_down_beside_a_tower_moves_with_the_hand_by_millimetres():
    # Cube 1 held above a 2-tower (cubes 0 and 2); cube 3 farther off. Every free grid point lies on
    # a ring around the tower, so the grid rule's choice hinges on the hand's millimetres.
    cubes = np.array([[-0.15, 0.0, 0.02], [-0.15, 0.0, 0.14], [-0.15, 0.0, 0.06], [-0.10, -0.20, 0.02]])
    hand = np.array([-0.15, 0.0, 0.16])
    spot = g.free_table_spot(cubes, 1, hand)
    np.testing.assert_allclose(spot, hand[:2] + [0.0, g.PUT_DOWN_BESIDE_RADII[0]])  # the first offset, +y
    jumps = []
    for dx, dy in [(0.003, 0.0), (-0.003, 0.002), (0.0, -0.003), (0.002, 0.003)]:
        nudged = hand + [dx, dy, 0.0]
        np.testing.assert_allclose(g.free_table_spot(cubes, 1, nudged), spot + [dx, dy], atol=1e-12)
        old = g.free_table_spot(cubes, 1, nudged, beside_towers=False)
        assert np.min(np.linalg.norm(np.delete(cubes, 1, 0)[:, :2] - old, axis=1)) >= g.CUBE_MIN_SEPARATION
        jumps.append(np.linalg.norm(old - g.free_table_spot(cubes, 1, hand, beside_towers=False)))
    assert max(jumps) > 0.05  # what the rule replaces: 3 mm of hand moved the grid rule's spot across the ring
    # Where the first offsets are taken, the next free one; above free table, the grid rule.
    blocked = np.vstack([cubes, [[-0.15, 0.12, 0.02]]])
    np.testing.assert_allclose(g.free_table_spot(blocked, 1, hand), hand[:2] + [0.0, -g.PUT_DOWN_BESIDE_RADII[0]])
    free = np.array([-0.12, 0.15, 0.16])
    assert np.array_equal(g.free_table_spot(cubes, 1, free), g.free_table_spot(cubes, 1, free, beside_towers=False))


def test_only_the_papers_scene_keeps_the_grid_rule():
    assert get_task("stack").paper_scene and get_task("sort").paper_scene
    assert not get_task("stack", num_cubes=4).paper_scene and not get_task("stack", initial_towers=True).paper_scene
