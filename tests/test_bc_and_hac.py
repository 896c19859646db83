"""The flat behaviour-cloning baselines on a tiny hand-made dataset."""

import numpy as np
import pytest
import torch

from policies.core.state import STATE_DIM
from policies.data.dataset import MacroEpisode, load_dataset, write_dataset


@pytest.fixture
def tiny(tiny_macro_dataset):
    return tiny_macro_dataset


def test_filtered_bc_keeps_the_best_episodes_by_return_then_length(tiny):
    from policies.methods.bc import step_pairs, top_episodes

    d = load_dataset(tiny)
    assert top_episodes(d, 1.0).tolist() == [0, 1, 2, 3]
    assert top_episodes(d, 0.5).tolist() == [0, 3]  # the two shortest successes
    assert top_episodes(d, 0.75).tolist() == [0, 1, 3]  # a failure ranks below every success
    assert top_episodes(d, 0.01).tolist() == [0]
    states, actions = step_pairs([d.episode(0), d.episode(3)])
    assert states.shape == (9, STATE_DIM) and actions.tolist() == [1] * 4 + [4] * 5


def test_bc_clones_the_data_and_plugs_into_the_evaluation(tiny, tmp_path):
    from policies.evaluation.runner import load_macro_policy
    from policies.methods.bc import BCConfig, train_bc

    r = train_bc(BCConfig(filter_fraction=0.25, hidden=32, steps=200, batch_size=16, dropout=0.0), str(tmp_path / "bc"),
                 tiny, progress=False)
    assert r["episodes_used"] == 1 and r["pairs"] == 4 and r["final_loss"] < 0.05
    policy = load_macro_policy(str(tmp_path / "bc" / "ckpt.pt"))
    policy.reset()
    state = np.zeros(STATE_DIM, np.float32)
    state[0], state[2] = 1.0, 2.0
    assert policy.act(state) == 1  # the only episode kept always picked macro-action 1
    with pytest.raises(ValueError):
        BCConfig(filter_fraction=0.0)
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a checkpoint"):
        load_macro_policy(str(tmp_path / "other.pt"))


# ---- HAC -----------------------------------------------------------------------------------------

def _stack_scene():
    from policies.core import geometry as g
    from policies.core.state import STATE_SLICES
    from policies.core.tasks import get_task
    from tests.conftest import stack_config, state_with

    s0 = get_task("stack").initial_state(stack_config(order=(0, 1, 2))).astype(np.float32)  # red, green, blue up
    red = s0[STATE_SLICES["cubes"]].reshape(3, 5)[0, :3]
    return s0, red, state_with, g


def test_hac_hindsight_action_and_subgoal_testing_penalty():
    from policies.core.macro_actions import decode
    from policies.core.tasks import symbolic_state
    from policies.methods.hac import HORIZON, HACConfig, episode_transitions, hindsight_action

    s0, red, moved, g = _stack_scene()
    pick_green, place_on_red, put_down = (decode(n).index for n in ("pick(green)", "place_on(red)", "put_down(table)"))
    green_held = moved(s0, held=1, cube=1, xyz=red + [0.0, 0.1, 0.1])
    green_dropped = moved(s0, cube=1, xyz=red + [0.0, 0.2, 0.0])  # place_on(red) failed: green on the table
    green_on_red = moved(s0, cube=1, xyz=red + [0.0, 0.0, 2 * g.CUBE_HALF_SIZE])
    sym = symbolic_state
    assert hindsight_action("stack", sym(s0), pick_green, sym(green_held)) == pick_green
    assert hindsight_action("stack", sym(green_held), place_on_red, sym(green_dropped)) == put_down
    assert hindsight_action("stack", sym(s0), place_on_red, sym(s0)) is None  # inapplicable: nothing happened

    cfg = HACConfig(her_future=0, gamma=0.5)
    # pick(green) fine; place_on(red) failed (green ended on the table); place_on(red) while empty-handed
    t = episode_transitions(np.stack([s0, green_held, green_dropped, green_dropped]),
                            np.array([pick_green, place_on_red, place_on_red]), cfg, np.random.default_rng(0))
    assert t.actions.tolist() == [pick_green, place_on_red, put_down, place_on_red]
    assert t.rewards.tolist() == [-1.0, -HORIZON, -1.0, -HORIZON]  # the failed tests are penalised with -H ...
    assert t.discounts.tolist() == [0.5, 0.0, 0.5, 0.0]  # ... and not bootstrapped
    assert np.array_equal(t.states[2], green_held) and np.array_equal(t.next_states[2], green_dropped)

    # hindsight goals: green on red was achieved at the end; relabelled, that last step reaches its goal
    t = episode_transitions(np.stack([s0, green_held, green_on_red]), np.array([pick_green, place_on_red]),
                            HACConfig(her_future=4), np.random.default_rng(0))
    assert len(t) == 2 + 1 + 1  # two real transitions, each also with the goal achieved in s2 (s1 holds a cube: no goal)
    relabelled_last = [i for i in range(len(t)) if t.actions[i] == place_on_red and t.rewards[i] == 0.0]
    assert relabelled_last and all(t.discounts[i] == 0.0 for i in relabelled_last)
    assert all(r == -1.0 for r in t.rewards[:2])  # the true goal (the full tower) is not reached


def test_bc_with_relabelling_clones_a_failed_episode_towards_the_goal_it_achieved(tmp_path):
    from policies.core.macro_actions import decode
    from policies.core.tasks import symbolic_state
    from policies.data.sequences import achieved_goal
    from policies.methods.bc import BCConfig, training_episodes

    s0, red, moved, g = _stack_scene()
    pick_green, place_on_red = (decode(n).index for n in ("pick(green)", "place_on(red)"))
    green_on_red = moved(s0, cube=1, xyz=red + [0.0, 0.0, 2 * g.CUBE_HALF_SIZE])
    states = np.stack([s0, moved(s0, held=1, cube=1, xyz=red + [0.0, 0.1, 0.1]), green_on_red, green_on_red])
    # a failed episode (the tower is not complete) that put green on red, then wasted a step
    failed = MacroEpisode("stack", 0, states, np.array([pick_green, place_on_red, pick_green]), np.full(3, 40, np.int32),
                          np.zeros(3, np.float32), np.ones(3, bool), "random", False, 4, 0, "maniskill")
    path = str(tmp_path / "failed.h5")
    write_dataset(path, [failed])
    d = load_dataset(path)
    assert [ep.length for ep in training_episodes(d, BCConfig())] == [3]  # plain BC clones it as it is
    relabelled = training_episodes(d, BCConfig(relabel=True))
    assert len(relabelled) == 1 and relabelled[0].success and relabelled[0].length == 2  # cut where its goal holds
    assert relabelled[0].actions.tolist() == [pick_green, place_on_red]
    goal = achieved_goal(symbolic_state(green_on_red))
    from policies.methods.hac import _goal_of

    assert _goal_of(relabelled[0].states[0]) == goal


def test_hac_learns_from_transitions_and_plugs_into_the_evaluation(tmp_path):
    import torch

    from policies.evaluation.runner import load_macro_policy
    from policies.methods.hac import HORIZON, HACConfig, HACLearner, Transitions, save_hac_checkpoint

    # one state, two actions: action 3 reaches the goal (0), action 5 is a failed test (-H)
    s = np.zeros((2, STATE_DIM), np.float32)
    batch = Transitions(s, np.array([3, 5]), np.array([0.0, -HORIZON], np.float32), s, np.zeros(2, np.float32))
    learner = HACLearner(HACConfig(hidden=32, lr=1e-2))
    for _ in range(300):
        learner.update(batch)
    q = learner.q(torch.as_tensor(s[:1]))[0]
    assert q[3] > -0.5 and q[5] < -HORIZON + 0.5 and torch.all(q <= 0)
    save_hac_checkpoint(str(tmp_path), learner, "offline", None, {})
    assert load_macro_policy(str(tmp_path / "ckpt.pt")).act(s[0]) == 3


def test_hac_hindsight_goals_stay_in_the_tasks_goal_space():
    """Sorting goals name only the cubes that go into a container: its hindsight goals do too
    (``her_goals="task"``), and a state with no cube in a container is no sorting goal; ``full``
    names every cube's support, as the first version did."""
    from policies.core import geometry as g
    from policies.core.tasks import SymbolicState
    from policies.methods.hac import hindsight_goal

    red_in_slot_1 = SymbolicState((g.SUPPORT_IN_SLOT + 1, g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE + 1), -1)
    any_ = g.SUPPORT_ANY
    assert hindsight_goal("sort", red_in_slot_1) == (g.SUPPORT_IN_SLOT + 1, any_, any_)
    assert hindsight_goal("sort", red_in_slot_1, "full") == (g.SUPPORT_IN_SLOT + 1, g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE + 1)
    on_table = SymbolicState((g.SUPPORT_TABLE,) * 3, -1)
    assert hindsight_goal("sort", on_table) is None and hindsight_goal("sort", on_table, "full") == (g.SUPPORT_TABLE,) * 3
    assert hindsight_goal("stack", on_table) == (g.SUPPORT_TABLE,) * 3  # stacking goals name every cube
    holding = SymbolicState((g.SUPPORT_HELD, g.SUPPORT_TABLE, g.SUPPORT_TABLE), 0)
    assert hindsight_goal("stack", holding) is None


def test_hac_n_step_returns_sum_the_rewards_then_bootstrap():
    from policies.core.macro_actions import decode
    from policies.methods.hac import HACConfig, episode_transitions

    s0, red, moved, g = _stack_scene()
    pick_green, place_on_red = (decode(n).index for n in ("pick(green)", "place_on(red)"))
    green_held = moved(s0, held=1, cube=1, xyz=red + [0.0, 0.1, 0.1])
    green_on_red = moved(s0, cube=1, xyz=red + [0.0, 0.0, 2 * g.CUBE_HALF_SIZE])
    states, actions = np.stack([s0, green_held, green_on_red]), np.array([pick_green, place_on_red])
    t = episode_transitions(states, actions, HACConfig(her_future=0, gamma=0.5, n_step=2), np.random.default_rng(0))
    # the true goal (the whole tower) is not reached: step 0 sums two rewards and bootstraps from s2 with gamma^2;
    # step 1 has one step left in the episode
    assert t.rewards.tolist() == [-1.5, -1.0] and t.discounts.tolist() == [0.25, 0.5]
    assert np.array_equal(t.next_states[0], green_on_red) and np.array_equal(t.states[0], s0)
    # under the goal achieved at the end, the window stops where it holds: no bootstrapping
    t = episode_transitions(states, actions, HACConfig(her_future=4, gamma=0.5, n_step=2), np.random.default_rng(0))
    relabelled = [i for i in range(len(t)) if t.discounts[i] == 0.0]
    assert sorted(t.rewards[relabelled].tolist()) == [-1.0, 0.0]  # step 0: -1 then 0 at the goal; step 1: 0


class _Crash(Exception):
    """Raised by ``_crashing_curve`` to cut a training run short."""


def _q_mean_curve(q, step):
    """A learning-curve point of HAC's critic that needs no simulator: its mean value at the zero state."""
    import torch

    return {"q_mean": float(q(torch.zeros(1, 66)).mean().detach())}


def _crashing_curve(at_step: int):
    """``_q_mean_curve`` that crashes the run at its first point at or after ``at_step``."""
    def curve(q, step):
        if step >= at_step:
            raise _Crash
        return _q_mean_curve(q, step)
    return curve


def test_hac_online_interrupted_and_resumed_ends_as_if_never_stopped(tmp_path):
    """A crash after a learning-curve point (the snapshot it wrote) and ``resume=True`` give the
    same critic, counters and curve as one uninterrupted run (symbolic backend, bitwise)."""
    import pytest
    import torch

    from policies.methods.checkpoint import load_checkpoint
    from policies.methods.hac import SNAPSHOT_NAME, HACConfig, train_hac_online

    cfg = HACConfig(hidden=16, env_steps=120, learning_starts=20, eval_every=40, batch_size=32, buffer_size=150)

    curve, crash_at_second_point, Crash = _q_mean_curve, _crashing_curve(80), _Crash
    whole = train_hac_online(cfg, str(tmp_path / "whole"), backend="symbolic", progress=False, evaluate_fn=curve)

    out = tmp_path / "cut"
    with pytest.raises(Crash):
        train_hac_online(cfg, str(out), backend="symbolic", progress=False, evaluate_fn=crash_at_second_point)
    assert (out / SNAPSHOT_NAME).exists() and not (out / "ckpt.pt").exists()
    resumed = train_hac_online(cfg, str(out), backend="symbolic", progress=False, evaluate_fn=curve, resume=True)
    assert not (out / SNAPSHOT_NAME).exists()  # finished: only the checkpoint stays
    for key in ("env_steps", "control_steps", "episodes", "train_success_rate", "updates", "history"):
        assert resumed[key] == whole[key], key
    a, b = load_checkpoint(str(tmp_path / "whole" / "ckpt.pt")), load_checkpoint(str(out / "ckpt.pt"))
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert len((out / "history.jsonl").read_text().splitlines()) == len(whole["history"]) == 3
    # a snapshot of other settings is refused, not silently mixed in
    with pytest.raises(Crash):
        train_hac_online(cfg, str(out), backend="symbolic", progress=False, evaluate_fn=crash_at_second_point)
    with pytest.raises(ValueError, match="another configuration"):
        train_hac_online(HACConfig(**{**vars(cfg), "lr": 1e-4}), str(out), backend="symbolic", progress=False, resume=True)


def test_hac_legal_steps_bootstrap_above_the_failed_test_penalty():
    """A critic that believes the next state hopeless (every Q at -H) must still value a legal
    step above an inapplicable one (the penalty -H): with the floor the target is
    -1 + gamma * legal_floor; without it (the first version) both are -H and the greedy action is a
    coin toss between a legal step and a loop."""
    import numpy as np
    import pytest
    import torch

    from policies.methods.hac import HORIZON, HACConfig, HACLearner, Transitions, legal_floor

    assert legal_floor(0.98) == pytest.approx(-16.62, abs=0.01)
    s = np.zeros((2, 66), np.float32)
    batch = Transitions(s, np.array([0, 1]), np.array([-1.0, -HORIZON], np.float32), s, np.array([0.98, 0.0], np.float32))
    targets = {}
    for floor in ("legal", "horizon"):
        learner = HACLearner(HACConfig(hidden=8, value_floor=floor))
        with torch.no_grad():
            learner.target.net[-1].bias.fill_(1e3)  # every Q of the next state far below the bound
        targets[floor] = learner.targets(batch).tolist()
    assert targets["legal"] == pytest.approx([-1 + 0.98 * legal_floor(0.98), -HORIZON])
    assert targets["horizon"] == pytest.approx([-HORIZON, -HORIZON])


def test_hac_online_with_two_actors_gives_the_same_records_for_the_same_seed(tmp_path):
    """Two actor processes collecting in rounds (symbolic backend): the same seed and actor count give
    the same critic bitwise, whichever process ran which episode; the budget is met exactly; a resumed
    run ends as one that never stopped. One comparison shows both: the interrupted run is a second run
    of the seed (its rounds in two pools of their own, one before the crash and one after), and it
    ends bitwise where the whole run ends."""
    import pytest
    import torch

    from policies.methods.checkpoint import load_checkpoint
    from policies.methods.hac import HACConfig, train_hac_online

    cfg = HACConfig(hidden=16, env_steps=150, learning_starts=20, eval_every=50, batch_size=32, buffer_size=300, actors=2)

    curve, crash_at_second_point, Crash = _q_mean_curve, _crashing_curve(100), _Crash
    whole = train_hac_online(cfg, str(tmp_path / "whole"), backend="symbolic", progress=False, evaluate_fn=curve)
    assert whole["env_steps"] == 150 and whole["episodes"] >= 2 and whole["updates"] > 0
    assert len(whole["history"]) == 3

    with pytest.raises(Crash):
        train_hac_online(cfg, str(tmp_path / "cut"), backend="symbolic", progress=False, evaluate_fn=crash_at_second_point)
    resumed = train_hac_online(cfg, str(tmp_path / "cut"), backend="symbolic", progress=False, evaluate_fn=curve,
                               resume=True)
    for key in ("env_steps", "control_steps", "episodes", "updates", "history"):
        assert resumed[key] == whole[key], key
    a, d = (load_checkpoint(str(tmp_path / name / "ckpt.pt"))["model"] for name in ("whole", "cut"))
    assert all(torch.equal(a[k], d[k]) for k in a)


def _expert_stack_with_failed_steps(seed: int = 5) -> MacroEpisode:
    """A symbolic 3-cube stacking episode whose first three steps fail: a macro-action whose
    preconditions do not hold (the choice's fault), an applicable grasp off every shortest plan
    whose primitive fails (a wrong choice, unlucky too), the optimal plan's first grasp failing
    once (the state stays, the same macro-action is taken again: the primitive's luck); then the
    optimal plan, as the data records them."""
    from conftest import rollout_episode

    from policies.core.symbolic_backend import SymbolicPrimitiveController
    from policies.core.tasks import get_task

    spec = get_task("stack")
    controller = SymbolicPrimitiveController(spec)
    states, actions = [controller.reset(seed=seed)], []
    plan = [int(a) for a in spec.optimal_plan(states[0])]
    wrong = next(a for a in range(spec.num_actions) if spec.inapplicable_reason(states[0], a) is not None)
    astray = next(a for a in range(spec.num_actions) if a != plan[0] and spec.inapplicable_reason(states[0], a) is None)
    for i, a in enumerate([wrong, astray, plan[0]] + plan):  # the first plan step twice: it failed the first time
        actions.append(a)
        if i > 2:
            controller.execute(a)
        states.append(controller.abstract_state())
    ep = rollout_episode("stack", spec, states, actions, seed, "expert")
    ep.primitive_success[:3] = False
    return ep


def test_a_failed_primitive_is_charged_as_realised_nothing_or_as_intended_by_the_three_rules(tmp_path):
    from policies.data.sequences import DataDistances, PlanLengths, build_sequences, detours, episode_detours, failed_steps
    from policies.methods.bc import BCConfig, training_pairs

    ep = _expert_stack_with_failed_steps()
    assert ep.success and not ep.primitive_success[:3].any() and ep.primitive_success[3:].all()
    charged = episode_detours(ep, PlanLengths(), "charge")
    assert np.array_equal(charged, detours(ep.states, PlanLengths()))
    assert charged[:3].tolist() == [1.0, 1.0, 1.0] and (charged[3:] == 0).all()  # every failed step wasted one
    assert failed_steps(ep, "free").tolist() == [False, True, True] + [False] * (ep.length - 3)  # step 0: the choice's fault
    free = episode_detours(ep, PlanLengths(), "free")
    assert free[0] == 1.0 and (free[1:] == 0).all()  # the wrong grasp goes free too: the flaw of free
    intended = episode_detours(ep, PlanLengths(), "intended")
    assert intended[:3].tolist() == [1.0, 2.0, 0.0] and (intended[3:] == 0).all()  # astray: a cube held off the plan
    # the data distance knows an effect only where the data show it: the right grasp worked later
    # from the same state, the wrong one never did, so it is charged as it happened
    assert episode_detours(ep, DataDistances([ep]), "intended")[:3].tolist() == [1.0, 1.0, 0.0]
    with pytest.raises(ValueError, match="unknown failure rule 'sometimes'"):
        failed_steps(ep, "sometimes")
    path = str(tmp_path / "failed_grasp.h5")
    write_dataset(path, [ep])
    for failures, expected, cloned in (("charge", charged, ep.length - 3), ("free", free, ep.length - 1),
                                       ("intended", intended, ep.length - 2)):
        seq = build_sequences(load_dataset(path), failures=failures)  # MTGC-DT's sequences
        assert np.array_equal(seq.detour[0, :ep.length], expected)
        pairs, info = training_pairs(BCConfig(step_filter=True, relabel=True, pel_failures=failures), path)  # step-filtered BC
        assert info["pairs"] == cloned  # the unlucky right grasp is kept unless charged; the wrong one only when free
