"""The rearrangement family in the symbolic backend (``policies.core.rearrange*``): task and goal
validity, the planners against brute force, the camera's occlusion flags, bad input, the gym id,
the expert and its command. Seconds, no simulator."""

import json

import gymnasium as gym
import numpy as np
import pytest

import policies  # noqa: F401 (registers the ids)
from policies.core.macro_actions import vocabulary
from policies.core.rearrange import (
    MAX_TOWER_HEIGHT,
    NUM_CUBES_RANGE,
    TABLE_BASE,
    Codes,
    RState,
    StructureError,
    default_num_places,
    disturbed_cubes,
    episode_from_dict,
    from_stacking_config,
    get_rearrange_task,
    goal_reached,
    load_structure,
    sample_episode,
    transition,
)
from policies.core.rearrange_expert import RearrangeExpert, run_rearrange_episode, run_rearrange_expert
from policies.core.rearrange_observation import CUBE_FIELDS, SUPPORT_KINDS, observed_action_mask, read_observation
from policies.core.rearrange_planner import (
    MovePlanner,
    astar_plan,
    bfs_plan_length,
    final_flags,
    greedy_moves,
    planner_for,
)
from policies.core.tasks import get_task


def _episodes(n, count, seed=0):
    rng = np.random.default_rng([seed, n])
    return [sample_episode(rng, n, default_num_places(n)) for _ in range(count)]


# ---- task and goal validity ------------------------------------------------------------------------
@pytest.mark.parametrize("n", NUM_CUBES_RANGE)
def test_sampled_episodes_are_valid_structures(n):
    for ep in _episodes(n, 40):
        start_cubes = sorted(c for t in ep.start.towers for c in t.cubes)
        assert start_cubes == list(range(n))  # every cube once
        for s in (ep.start, ep.goal):
            assert all(1 <= len(t.cubes) <= MAX_TOWER_HEIGHT for t in s.towers)
            bases = [t.base for t in s.towers if t.base != TABLE_BASE]
            assert len(bases) == len(set(bases)) and all(0 <= b < ep.num_places for b in bases)
        assert not goal_reached(RState(ep.start.supports()), ep.goal_supports, Codes(n, ep.num_places))
        episode_from_dict(json.loads(json.dumps(ep.to_dict())))  # the file format holds it, and checks it


def test_plans_are_long_at_eight_to_ten_cubes():
    for n in (8, 9, 10):
        lengths = [planner_for(Codes(n, ep.num_places), ep.goal_supports).plan_length(RState(ep.start.supports()))
                   for ep in _episodes(n, 60)]
        assert 15 <= np.mean(lengths) <= 30, (n, np.mean(lengths))


def test_vocabulary_grows_with_the_scene_and_the_old_one_is_unchanged():
    task = get_rearrange_task(10, 6)
    names = [a.name for a in task.vocabulary]
    assert len(names) == 2 * 10 + 6 + 1 and names[0] == "pick(red)" and names[9] == "pick(grey)"
    assert names[20] == "place_at(place0)" and names[-1] == "put_down(table)"
    assert [a.name for a in vocabulary(3)] == [
        "pick(red)", "pick(green)", "pick(blue)", "place_on(red)", "place_on(green)", "place_on(blue)",
        "place_in(slot0)", "place_in(slot1)", "place_in(slot2)", "put_down(table)"]


def test_height_cap_refuses_a_sixth_cube():
    codes = Codes(6, 4)
    tower = {"num_cubes": 6, "num_places": 4, "start": {"towers": [{"place": 0, "cubes": [0, 1, 2, 3, 4]},
                                                                    {"place": 1, "cubes": [5]}]},
             "goal": {"towers": [{"place": 2, "cubes": [5]}]}}
    ep = episode_from_dict(tower)
    sym = transition(RState(ep.start.supports()), get_rearrange_task(6, 4).decode("pick(orange)"), codes)
    task = get_rearrange_task(6, 4)
    assert "taller than 5" in task.inapplicable_reason(sym, "place_on(purple)")
    assert task.inapplicable_reason(sym, "place_on(blue)") is not None  # not clear
    assert task.inapplicable_reason(sym, "place_at(place2)") is None


# ---- the planners ----------------------------------------------------------------------------------
@pytest.mark.parametrize("n,count", [(3, 25), (4, 12)])
def test_move_planner_is_optimal_against_breadth_first_search(n, count):
    for ep in _episodes(n, count, seed=1):
        codes, sym = Codes(n, ep.num_places), RState(ep.start.supports())
        assert MovePlanner(codes, ep.goal_supports).plan_length(sym) == bfs_plan_length(sym, ep.goal_supports, codes)


def test_move_planner_is_optimal_against_full_astar_at_five_and_six():
    for n in (5, 6):
        for ep in _episodes(n, 6, seed=2):
            codes, sym = Codes(n, ep.num_places), RState(ep.start.supports())
            assert MovePlanner(codes, ep.goal_supports).plan_length(sym) == len(astar_plan(sym, ep.goal_supports, codes))


def test_plans_from_a_held_cube_and_their_actions_reach_the_goal():
    for ep in _episodes(7, 10, seed=3):
        task, codes = get_rearrange_task(7, ep.num_places), Codes(7, ep.num_places)
        planner, sym = planner_for(codes, ep.goal_supports), RState(ep.start.supports())
        length = planner.plan_length(sym)
        for step in range(length):
            action = planner.next_action(sym)
            assert task.inapplicable_reason(sym, action) is None
            assert planner.plan_length(sym) == length - step  # every state on the plan keeps its distance
            sym = transition(sym, task.decode(action), codes)
        assert goal_reached(sym, ep.goal_supports, codes) and planner.next_action(sym) is None


def test_greedy_heuristic_is_valid_and_never_beats_the_optimum():
    for n in (6, 10):
        for ep in _episodes(n, 20, seed=4):
            codes = Codes(n, ep.num_places)
            moves = greedy_moves(ep.start.supports(), ep.goal_supports, codes)
            supports = list(ep.start.supports())
            for cube, dest in moves:
                supports[cube] = dest
            assert all(final_flags(supports, ep.goal_supports, codes))
            assert 2 * len(moves) >= planner_for(codes, ep.goal_supports).plan_length(RState(ep.start.supports()))


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_stacking_from_towers_is_a_special_case_with_the_same_optimum(n):
    stack = get_task("stack", n, initial_towers=True)
    for seed in range(6):
        config = stack.sample_config(np.random.RandomState(seed))
        ep = from_stacking_config(config)
        ours = planner_for(Codes(n, ep.num_places), ep.goal_supports).plan_length(RState(ep.start.supports()))
        assert ours == stack.optimal_plan_length(stack.initial_state(config))


def test_success_from_positions_is_the_symbolic_success_along_rollouts():
    import torch

    from policies.core.rearrange_success import geometric_success, shaped_reward, support_relations

    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=8, state="true",
                   failure_probs={"pick": 0.2, "place_on": 0.2, "place_in": 0.2})
    expert, checked = RearrangeExpert(), 0
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        expert.reset()
        c = env.unwrapped.controller
        while True:
            pos, truth = c.positions(), c.truth
            grasped = np.arange(8) == truth.held
            rel = support_relations(pos, c.task.num_places)
            for cube, code in enumerate(truth.supports):
                if cube != truth.held:
                    assert rel[cube, code] and rel[cube, :-1].sum() == 1, (cube, code)
            ours = bool(geometric_success(pos, grasped, c.goal, c.task.num_places))
            assert ours == goal_reached(truth, c.goal, c.task.codes)
            # the shaped reward: cubes whose goal relation holds (held ones: none) plus success, over N + 1
            met = sum(cube != truth.held and (g == c.task.codes.any or s == g)
                      for cube, (s, g) in enumerate(zip(truth.supports, c.goal)))
            assert float(shaped_reward(pos, grasped, c.goal, c.task.num_places, ours)) == pytest.approx((met + ours) / 9)
            assert bool(geometric_success(torch.tensor(pos)[None], torch.tensor(grasped)[None], c.goal,
                                          c.task.num_places)[0]) == ours  # the same code on batched tensors
            checked += 1
            action = expert.act(obs)
            if action is None:
                break
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                assert env.unwrapped.controller.evaluate()["success"] == bool(
                    geometric_success(c.positions(), np.arange(8) == c.truth.held, c.goal, c.task.num_places))
                break
    assert checked > 60


# ---- the camera: occlusion ---------------------------------------------------------------------------
TOWER = {"num_cubes": 4, "num_places": 4,
         "start": {"towers": [{"place": 0, "cubes": ["red", "green", "blue"]}, {"place": None, "cubes": [3]}]},
         "goal": {"towers": [{"place": 2, "cubes": [2, 1, 0]}]}}


def _field(obs, cube, name):
    from policies.core.rearrange_observation import CUBE_TOKEN_DIM, CUBES_START

    token = obs[CUBES_START + cube * CUBE_TOKEN_DIM:CUBES_START + (cube + 1) * CUBE_TOKEN_DIM]
    return token[CUBE_FIELDS[name]]


def test_cubes_inside_a_tower_are_hidden_and_remembered_where_last_seen():
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=4, num_places=4)
    obs, _ = env.reset(seed=0, options={"episode_config": TOWER})
    o = read_observation(obs)
    assert o.seen.tolist() == [False, False, True, True] and o.known.tolist() == [False, False, True, True]
    assert [SUPPORT_KINDS[k] for k in o.support_kind] == ["unknown", "unknown", "cube", "table"]
    assert (o.support_at[:3] == -1).all()  # the camera cannot say which cube is under blue
    assert np.allclose(o.pos[0], 0) and np.isclose(o.pos[2, 2], 0.1, atol=1e-6)  # never seen; blue 2 levels up
    obs, *_ = env.step(env.unwrapped.task.decode("pick(blue)").index)
    obs, *_ = env.step(env.unwrapped.task.decode("put_down(table)").index)
    o = read_observation(obs)
    assert o.seen.tolist() == [False, True, True, True] and SUPPORT_KINDS[o.support_kind[1]] == "cube"
    green_seen_at = o.pos[1].copy()
    obs, *_ = env.step(env.unwrapped.task.decode("pick(yellow)").index)
    obs, *_ = env.step(env.unwrapped.task.decode("place_on(green)").index)  # covers green again
    o = read_observation(obs)
    assert not o.seen[1] and o.known[1] and np.allclose(o.pos[1], green_seen_at)  # last seen, kept
    assert SUPPORT_KINDS[o.support_kind[1]] == "unknown" and _field(obs, 1, "seen")[0] == 0.0


@pytest.mark.parametrize("state, counts", [("camera", [1, 1, 0]), ("true", [0, 0, 0])])
def test_hidden_misplaced_counts_the_buried_cubes_off_their_goal(state, counts):
    """Red under green under blue, the goal the other way up: picking blue uncovers green (seen, so
    not counted), red stays buried off its goal until green is picked. The true state hides nothing."""
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=4, num_places=4, state=state)
    env.reset(seed=0, options={"episode_config": TOWER})
    got = [env.step(env.unwrapped.task.decode(name).index)[4]["hidden_misplaced"]
           for name in ("pick(blue)", "put_down(table)", "pick(green)")]
    assert got == counts


def test_true_state_sees_everything_with_pointers():
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=4, num_places=4, state="true")
    obs, info = env.reset(seed=0, options={"episode_config": TOWER})
    o = read_observation(obs)
    assert o.seen.all() and o.known.all()
    assert [SUPPORT_KINDS[k] for k in o.support_kind] == ["place", "cube", "cube", "table"]
    assert o.support_at[1] == 0 and o.support_at[2] == 1
    truth = env.unwrapped.controller.truth
    assert observed_action_mask(obs).tolist() == env.unwrapped.task.action_mask_of(truth).tolist()


@pytest.mark.parametrize("state,perception", [("camera", "camera"), ("camera", "camera_noise_high"), ("true", "camera")])
def test_the_env_mask_is_the_mask_of_its_observation(state, perception):
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=7, state=state, perception=perception)
    expert = RearrangeExpert()
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        expert.reset()
        for _ in range(12):
            assert info["action_mask"].tolist() == observed_action_mask(obs).tolist()
            if state == "true":
                assert info["action_mask"].tolist() == env.unwrapped.task.action_mask_of(env.unwrapped.controller.truth).tolist()
            action = expert.act(obs)
            if action is None:
                break
            obs, _, terminated, _, info = env.step(action)
            if terminated:
                break


def test_noise_grades_perturb_estimates_and_keep_the_seed():
    def first(perception):
        env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=6, perception=perception)
        return env.reset(seed=5)[0]

    clean, low, high = first("camera"), first("camera_noise_low"), first("camera_noise_high")
    assert not np.array_equal(clean, high) and np.array_equal(high, first("camera_noise_high"))
    seen = read_observation(clean).seen & read_observation(low).seen & read_observation(high).seen
    err_low = np.abs(read_observation(low).pos - read_observation(clean).pos)[seen]
    err_high = np.abs(read_observation(high).pos - read_observation(clean).pos)[seen]
    assert 0 < err_low.max() < 0.02 and err_low.mean() < err_high.mean()


# ---- bad input ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("change,words", [
    ({"num_cubes": 11}, "from 3 to 10"),
    ({"num_cubes": 2}, "from 3 to 10"),
    ({"num_places": 7}, "4, 5, 6"),
    ({"num_cubes": 6, "start": {"towers": [{"place": 0, "cubes": [0, 1, 2, 3, 4, 5]}]}}, "6 cubes; a tower holds 1 to 5"),
    ({"goal": {"towers": [{"place": 4, "cubes": [0]}]}}, "place 4 does not exist"),
    ({"start": {"towers": [{"place": 0, "cubes": [0, 1, 2]}]}}, "missing 3"),
    ({"start": {"towers": [{"place": 0, "cubes": [0, 1, 1, 2, 3]}]}}, "appears twice"),
    ({"goal": {"towers": [{"place": 0, "cubes": ["crimson"]}]}}, "cube 'crimson' does not exist"),
])
def test_bad_structures_give_one_clear_line(change, words):
    with pytest.raises(StructureError) as err:
        episode_from_dict({**TOWER, **change})
    assert words in str(err.value) and "\n" not in str(err.value)


def test_bad_structure_files_and_sizes(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"num_cubes": 4, ')
    with pytest.raises(StructureError, match="is not JSON"):
        load_structure(str(bad))
    with pytest.raises(StructureError, match="No such file"):
        load_structure(str(tmp_path / "missing.json"))
    good = tmp_path / "good.json"
    good.write_text(json.dumps(TOWER))
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=4, num_places=4, structure=str(good))
    assert env.unwrapped.controller.reset(seed=3) is not None
    assert env.unwrapped.controller.episode.to_dict()["start"] == episode_from_dict(TOWER).to_dict()["start"]
    with pytest.raises(StructureError, match="num_cubes must be"):
        gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=12)
    with pytest.raises(StructureError, match="this task 5"):  # a file for 4 cubes in a 5-cube env
        gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=5, num_places=4, structure=str(good))


# ---- the gym id, the expert, the command ------------------------------------------------------------------
@pytest.mark.parametrize("n", NUM_CUBES_RANGE)
def test_gym_make_and_check_env(n):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=n)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=n)
    assert env.observation_space.contains(obs) and env.action_space.n == 2 * n + default_num_places(n) + 1
    assert info["action_mask"].tolist() == env.unwrapped.action_masks().tolist()
    assert env.spec.max_episode_steps == 60 and env.unwrapped.max_macro_steps == 6 * n
    _, _, _, _, info = env.step(int(np.flatnonzero(info["action_mask"])[0]))
    assert {"duration", "success", "fail", "primitive_success", "failure_reason", "macro_action"} <= set(info)


def test_existing_ids_still_work():
    env = gym.make("DTHRL-Stack-v0", backend="symbolic", num_cubes=5, initial_towers=True)
    obs, info = env.reset(seed=0)
    assert env.action_space.n == 16 and info["optimal_plan_length"] > 0


def test_expert_is_optimal_from_the_true_state_and_succeeds_from_the_camera():
    report, records = run_rearrange_expert(10, "symbolic", episodes=15, progress=False, state="true")
    assert report.success_rate == 1.0 and all(r.macro_steps == r.optimal_steps for r in records)
    report, records = run_rearrange_expert(10, "symbolic", episodes=15, progress=False)
    assert report.success_rate == 1.0 and all(r.macro_steps >= r.optimal_steps for r in records)
    report, _ = run_rearrange_expert(8, "symbolic", episodes=15, progress=False, perception="camera_noise_high",
                                     failure_probs={"pick": 0.1, "place_on": 0.1, "place_in": 0.1})
    assert report.success_rate >= 0.9


def test_disturbed_cubes_are_those_a_primitive_moved_but_should_not_have():
    task = get_rearrange_task(4)
    codes, pick_blue, put_down = task.codes, task.decode("pick(blue)"), task.decode("put_down(table)")
    tower = RState((codes.table, codes.on_cube(0), codes.on_cube(1), codes.table))  # blue on green on red
    picked_cleanly = RState(tower.supports[:2] + (codes.held, codes.table), 2)
    assert disturbed_cubes(tower, picked_cleanly, pick_blue) == ()
    brushed = RState((codes.table, codes.table, codes.held, codes.off), 2)  # knocked green down, yellow off the table
    assert disturbed_cubes(tower, brushed, pick_blue) == (1, 3)
    held = RState((codes.held, codes.table, codes.table, codes.on_cube(2)), 0)
    assert disturbed_cubes(held, RState((codes.table,) * 4), put_down) == (3,)  # yellow fell; red was the one put
    assert disturbed_cubes(held, RState((codes.table,) * 3 + (codes.on_cube(2),)), put_down) == ()


def test_injected_failures_are_flagged_and_move_nothing_else():
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=8, disable_env_checker=True,
                   failure_probs={"pick": 0.5, "place_on": 0.5, "place_in": 0.5})
    expert = RearrangeExpert()
    expert.reset()
    obs, _ = env.reset(seed=3)
    flags = []
    for _ in range(30):
        obs, _, terminated, truncated, info = env.step(expert.act(obs))
        flags.append((info["primitive_success"], info["injected"]))
        assert info["disturbed"] == ()
        if terminated or truncated:
            break
    assert (False, True) in flags and all(ok != injected for ok, injected in flags)
    env.close()


def test_expert_digs_when_a_hidden_tower_is_not_what_it_hoped():
    # Buried under orange: purple then yellow, the goal wants yellow then purple; the expert's first,
    # optimistic belief is the goal order, so it builds on it, finds it wrong, and digs.
    d = {"num_cubes": 6, "num_places": 5,
         "start": {"towers": [{"place": 3, "cubes": [1, 2]}, {"place": 0, "cubes": [4, 3, 5]}, {"place": 2, "cubes": [0]}]},
         "goal": {"towers": [{"place": 0, "cubes": [3, 4, 5, 1, 2]}]}}
    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=6, num_places=5, structure=episode_from_dict(d))
    expert = RearrangeExpert()
    record = run_rearrange_episode(env, 110, expert)
    assert record.success and expert.refuted and record.macro_steps > record.optimal_steps


def test_expert_command_prints_success_and_refuses_bad_input(tmp_path, capsys):
    from policies.cli import main

    run = ["expert", "--task", "rearrange", "--backend", "symbolic", "--no-progress"]
    assert main(run + ["--num-cubes", "5", "--episodes", "4", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["success_rate"] == 1.0 and report["num_places"] == 4 and "pick" in report["primitive_attempts"]
    assert main(run + ["--num-cubes", "6", "--episodes", "2"]) == 0
    text = capsys.readouterr().out
    assert "success rate           100.0%" in text and "steps / optimal" in text and "place_on" in text
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({**TOWER, "goal": {"towers": [{"place": 9, "cubes": [0]}]}}))
    for extra, words in ((["--num-cubes", "11"], "from 3 to 10"), (["--num-cubes", "4", "--structure", str(bad)], "place 9")):
        assert main(run + extra) == 2
        out = capsys.readouterr()
        lines = out.err.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and out.out == "", out.err
    assert main(["expert", "--task", "stack", "--backend", "symbolic", "--state", "true"]) == 2
    assert "only for --task rearrange" in capsys.readouterr().err
    assert main(["expert", "--task", "stack", "--backend", "symbolic", "--video", str(tmp_path / "v")]) == 2
    assert "--video: only for --task rearrange" in capsys.readouterr().err
    assert main(run + ["--num-cubes", "4", "--video", str(tmp_path / "v")]) == 2
    assert "the symbolic backend has no control steps" in capsys.readouterr().err and not (tmp_path / "v").exists()
