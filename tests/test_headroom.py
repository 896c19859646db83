"""The settings with headroom: held-out goals (the split, the subsets, the evaluation seeds),
injected primitive failures in the simulators (the same as the symbolic model's), low data."""

import numpy as np
import pytest

from policies.core.controller import checked_failure_probs, injected_failures, make_controller
from policies.core.state import decode_state
from policies.data.subsets import all_goals, episode_goal_split, goal_split, held_out_goals, subset_episodes
from policies.evaluation.runner import episode_seeds


def test_goal_split_holds_out_two_stacking_orders_and_a_third_of_the_sorting_goals():
    assert len(all_goals("stack")) == 6 and len(held_out_goals("stack")) == 2
    sort = all_goals("sort")
    assert len(held_out_goals("sort")) == len(sort) // 3 and held_out_goals("sort") < set(sort)
    # order 0-2-1 (red bottom, blue on red, green on blue) is held out, 0-1-2 is not
    assert goal_split("stack", (0, 3, 1)) == "held_out" and goal_split("stack", (0, 1, 2)) == "seen"


def test_episode_seeds_with_a_goal_split_keep_only_that_split():
    plain = episode_seeds("stack", 2, 3, 1000)
    assert plain == [[1000, 1001, 1002], [2000, 2001, 2002]]
    for task in ("stack", "sort"):
        runs = episode_seeds(task, 2, 4, 3_000_000, goals="held_out")
        model = make_controller("symbolic", task)
        for k, run in enumerate(runs):
            assert len(run) == 4 and run == sorted(run) and all(3_000_000 + 1000 * k <= s < 3_001_000 + 1000 * k for s in run)
            for seed in run:
                assert goal_split(task, decode_state(model.reset(seed=seed)).goal_supports) == "held_out"
        # the seeds skipped in between are the other split's
        skipped = [s for s in range(runs[0][0], runs[0][-1]) if s not in runs[0]]
        assert all(goal_split(task, decode_state(model.reset(seed=s)).goal_supports) == "seen" for s in skipped)
    with pytest.raises(ValueError, match="goals must be one of"):
        episode_seeds("stack", 1, 1, 0, goals="unseen")


def _episodes(task, seeds):
    """Symbolic expert episodes as MacroEpisodes (no simulator); only their first state matters here."""
    import gymnasium as gym

    from policies.core.expert import run_expert_episode
    from policies.core.tasks import get_task
    from policies.data.dataset import MacroEpisode

    env = gym.make(get_task(task).gym_id, backend="symbolic", disable_env_checker=True)
    out = []
    for seed in seeds:
        first, _ = env.reset(seed=seed)
        rec = run_expert_episode(env, seed)
        n = rec.macro_steps
        out.append(MacroEpisode(task, get_task(task).task_id, np.stack([first] * (n + 1)), np.array(rec.actions),
                                np.array(rec.durations), np.zeros(n, np.float32), np.ones(n, bool), "expert",
                                rec.success, n, seed, "maniskill"))
    env.close()
    return out


def test_subsets_keep_the_split_and_the_first_episodes_per_task():
    episodes = _episodes("stack", range(12)) + _episodes("sort", range(12))
    splits = [episode_goal_split(e) for e in episodes]
    assert "held_out" in splits and "seen" in splits
    seen = subset_episodes(episodes, goals="seen")
    assert [e.seed for e in seen] == [e.seed for e, s in zip(episodes, splits) if s == "seen"]
    few = subset_episodes(episodes, per_task=3)
    assert [(e.task, e.seed) for e in few] == [("stack", 0), ("stack", 1), ("stack", 2), ("sort", 0), ("sort", 1), ("sort", 2)]
    both = subset_episodes(episodes, per_task=2, goals="held_out")
    assert len(both) == 4 and all(episode_goal_split(e) == "held_out" for e in both)
    with pytest.raises(ValueError, match="positive"):
        subset_episodes(episodes, per_task=0)


def test_injected_failures_are_grasps_and_placements_and_refuse_bad_values():
    assert injected_failures(0.1) == {"pick": 0.1, "place_on": 0.1, "place_in": 0.1, "put_down": 0.0}
    with pytest.raises(ValueError, match="unknown primitives"):
        checked_failure_probs({"grasp": 0.1})
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        injected_failures(1.5)


@pytest.mark.sim
def test_injected_failures_in_maniskill_fail_what_the_symbolic_model_fails():
    """The same seeds fail the same primitives in ManiSkill as in the symbolic backend (which
    samples each seed's scene as ManiSkill does; the failures are drawn from the episode seed),
    with the same reasons and effects: a missed grasp leaves the cube where it was, a missed
    placement puts the cube on the table."""
    backend = "maniskill"
    import gymnasium as gym

    from policies.core.expert import run_expert_episode
    from policies.core.tasks import get_task

    for task in ("stack", "sort"):
        envs = {b: gym.make(get_task(task).gym_id, backend=b, disable_env_checker=True, failure_probs=injected_failures(0.3))
                for b in (backend, "symbolic")}
        try:
            seeds = (1, 4)
            for seed in seeds:
                sim, sym = (run_expert_episode(envs[b], seed) for b in (backend, "symbolic"))
                assert sim.success and sim.actions == sym.actions, (task, seed)
                assert sim.primitive_failures == sym.primitive_failures
            assert any(run_expert_episode(envs["symbolic"], s).primitive_failures for s in seeds)
        finally:
            for env in envs.values():
                env.close()


@pytest.mark.sim
def test_a_missed_grasp_and_a_missed_placement_in_maniskill():
    from policies.core import geometry as g
    from policies.core.tasks import symbolic_state

    c = make_controller("maniskill", "stack", failure_probs={"pick": 1.0})
    try:
        before = c.reset(seed=2)
        result = c.execute("pick(red)")
        after = c.abstract_state()
        assert not result.success and result.reason == "grasp missed" and result.steps > 0
        assert symbolic_state(after).held == -1
        np.testing.assert_allclose(decode_state(after).cube_pos, decode_state(before).cube_pos, atol=0.005)
    finally:
        c.close()
    c = make_controller("maniskill", "stack", failure_probs={"place_on": 1.0})
    try:
        c.reset(seed=2)
        assert c.execute("pick(red)").success
        result = c.execute("place_on(green)")
        assert not result.success and result.reason == "placement missed"
        assert symbolic_state(c.abstract_state()).supports[0] == g.SUPPORT_TABLE
    finally:
        c.close()


@pytest.mark.sim
def test_injected_failures_in_robosuite_are_a_function_of_the_seed():
    """robosuite samples its own scenes, so its episodes are not the symbolic model's; the same
    seed fails the same primitives, the expert still succeeds, and the failures are the
    injected kinds."""
    import gymnasium as gym

    from policies.core.expert import run_expert_episode

    env = gym.make("DTHRL-Stack-v0", backend="robosuite", disable_env_checker=True, failure_probs=injected_failures(0.3))
    try:
        first, again = run_expert_episode(env, 1), run_expert_episode(env, 1)
        assert first.success and first.primitive_failures and first.primitive_failures == again.primitive_failures
        assert first.actions == again.actions
        assert {f.split(": ")[1] for f in first.primitive_failures} <= {"grasp missed", "placement missed"}
    finally:
        env.close()


def test_the_goal_split_of_an_object_layout_episode():
    """A 3-cube episode has the same split in either layout; a larger scene is never held out
    (the held-out goals are 3-cube goals), so the mixture's subset keeps all of it."""
    from dataclasses import replace

    from policies.core.objects import from_vector

    episodes = _episodes("stack", range(12)) + _episodes("sort", range(12))
    as_objects = [replace(e, states=np.stack([from_vector(s) for s in e.states])) for e in episodes]
    assert [episode_goal_split(e) for e in as_objects] == [episode_goal_split(e) for e in episodes]
    assert "held_out" in [episode_goal_split(e) for e in as_objects]

    import gymnasium as gym

    from policies.core.tasks import get_task
    from policies.data.dataset import MacroEpisode

    env = gym.make(get_task("stack").gym_id, backend="symbolic", num_cubes=4, disable_env_checker=True)
    first, _ = env.reset(seed=0)
    env.close()
    four = MacroEpisode("stack", 0, first[None], np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.float32),
                        np.zeros(0, bool), "random", False, 6, 0, "maniskill")
    assert four.num_cubes == 4 and episode_goal_split(four) == "seen"
    assert subset_episodes(as_objects + [four], goals="seen")[-1] is four
