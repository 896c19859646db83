"""The results issue's equal-information pieces, on hand-made scenes (no simulator): the data-only
distance, the oracle-equal baselines (step-filtered BC, MLP + PEL, HAC with the detour reward),
per-task filtering, the goal-seeing ``rtg`` and HAC's replay buffer and critic."""

import numpy as np
import pytest
import torch

from policies.core import geometry as g
from policies.core.macro_actions import decode
from policies.core.state import STATE_SLICES
from policies.data.dataset import MacroEpisode, load_dataset, write_dataset

PICK_GREEN, PICK_BLUE, PLACE_ON_RED, PLACE_ON_GREEN, PUT_DOWN = (
    decode(n).index for n in ("pick(green)", "pick(blue)", "place_on(red)", "place_on(green)", "put_down(table)"))


def _episode(states, actions, success, quality="random"):
    n = len(actions)
    return MacroEpisode("stack", 0, np.stack(states).astype(np.float32), np.array(actions), np.full(n, 40, np.int32),
                        np.zeros(n, np.float32), np.ones(n, bool), quality, success, 4, 0, "maniskill")


@pytest.fixture
def scene():
    """Stacking, goal red-green-blue bottom to top: an expert episode and a wandering one."""
    from policies.core.tasks import get_task
    from tests.conftest import stack_config, state_with

    s0 = get_task("stack").initial_state(stack_config(order=(0, 1, 2))).astype(np.float32)
    red = s0[STATE_SLICES["cubes"]].reshape(3, 5)[0, :3]
    up = red + [0.0, 0.1, 0.1]
    green_held = state_with(s0, held=1, cube=1, xyz=up)
    green_on_red = state_with(s0, cube=1, xyz=red + [0.0, 0.0, 2 * g.CUBE_HALF_SIZE])
    blue_held = state_with(green_on_red, held=2, cube=2, xyz=up)
    tower = state_with(green_on_red, cube=2, xyz=red + [0.0, 0.0, 4 * g.CUBE_HALF_SIZE])
    green_moved = state_with(s0, cube=1, xyz=red + [0.0, 0.2, 0.0])
    expert = _episode([s0, green_held, green_on_red, blue_held, tower],
                      [PICK_GREEN, PLACE_ON_RED, PICK_BLUE, PLACE_ON_GREEN], True, "expert")
    # pick(green); pick(green) again (inapplicable: a wasted step); put it back on the table
    wander = _episode([s0, green_held, green_held, green_moved], [PICK_GREEN, PICK_GREEN, PUT_DOWN], False)
    return {"s0": s0, "green_held": green_held, "green_on_red": green_on_red, "blue_held": blue_held,
            "expert": expert, "wander": wander, "blue_from_table": state_with(s0, held=2, cube=2, xyz=up)}


def test_data_distance_follows_observed_transitions_only(scene):
    from policies.data.sequences import UNREACHABLE_DISTANCE, DataDistances, PlanLengths, detours, step_distances, with_goal

    oracle, data = PlanLengths(), DataDistances([scene["expert"], scene["wander"]])
    for state in scene["expert"].states:
        assert data(state) == oracle(state)  # along the expert's path the data know the shortest way
    assert [data(s) for s in scene["expert"].states] == [4, 3, 2, 1, 0]
    assert detours(scene["wander"].states, data).tolist() == detours(scene["wander"].states, oracle).tolist() == [0, 1, 2]
    # holding blue with green still on the table: 5 steps for the planner, but no episode went on from there
    assert oracle(scene["blue_from_table"]) == 5 and data(scene["blue_from_table"]) == UNREACHABLE_DISTANCE
    # another goal (green on red, the rest on the table): the same graph, searched from where that goal holds
    goal = (g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE + 0, g.SUPPORT_TABLE)
    assert [data(s) for s in with_goal(scene["expert"].states[:3], goal)] == [2, 1, 0]
    with pytest.raises(ValueError, match="unknown PEL distance"):
        step_distances("planner", [])


def _write(tmp_path, *episodes):
    path = str(tmp_path / "data.h5")
    write_dataset(path, list(episodes))
    return path


def test_step_filtered_bc_clones_only_detour_free_steps(scene, tmp_path):
    from policies.methods.bc import BCConfig, train_bc

    path = _write(tmp_path, scene["expert"], scene["wander"])
    tiny = dict(hidden=16, steps=5, batch_size=4)
    assert train_bc(BCConfig(**tiny), str(tmp_path / "bc"), path, progress=False)["pairs"] == 7
    for distance in ("oracle", "data"):  # the expert's 4 steps and the wanderer's first pick
        r = train_bc(BCConfig(step_filter=True, pel_distance=distance, **tiny), str(tmp_path / distance), path, progress=False)
        assert r["pairs"] == 5


def test_mlp_with_pel_prefers_the_step_on_the_shortest_path(scene, tmp_path):
    from policies.methods.bc import METHOD, BCConfig, BCNet, train_bc
    from policies.methods.checkpoint import load_checkpoint

    # at "green held" the data show place_on(red) (detour 0), pick(green) (1) and put_down (2) once each
    path = _write(tmp_path, scene["expert"], scene["wander"])
    probs = {}
    for name, pel in (("bc", 0.0), ("pel", 10.0)):
        cfg = BCConfig(pel_coef=pel, hidden=32, steps=300, batch_size=8, dropout=0.0, lr=3e-3)
        train_bc(cfg, str(tmp_path / name), path, progress=False)
        net = BCNet(METHOD.config_from_dict(load_checkpoint(str(tmp_path / name / "ckpt.pt"))["config"]))
        net.load_state_dict(load_checkpoint(str(tmp_path / name / "ckpt.pt"))["model"])
        probs[name] = net.eval()(torch.as_tensor(scene["green_held"][None]))[0].softmax(-1)[PLACE_ON_RED].item()
    assert probs["bc"] < 0.5 < 0.9 < probs["pel"]


def test_filtered_bc_ranks_within_each_task(tmp_path):
    from policies.methods.bc import top_episodes
    from tests.conftest import macro_episode

    def sort_episode(length, success):
        ep = macro_episode(length, success, "random", 0)
        ep.states[:, :2] = [0.0, 1.0]
        return MacroEpisode("sort", 1, ep.states, ep.actions, ep.durations, ep.rewards, ep.primitive_success,
                            ep.quality, success, 2, 0, "maniskill")

    # stacking episodes are all longer than the sorting ones: ranked together, none would be kept
    eps = [macro_episode(8, True, "expert", 0), macro_episode(6, True, "expert", 0), macro_episode(9, False, "random", 0),
           sort_episode(2, True), sort_episode(3, True), sort_episode(4, False)]
    d = load_dataset(_write(tmp_path, *eps))
    assert top_episodes(d, 1 / 3).tolist() == [1, 3]  # the best of each task
    assert top_episodes(d, 0.5).tolist() == [0, 1, 3, 4]


def test_hac_detour_reward_and_its_distance(scene, tmp_path):
    from policies.data.sequences import PlanLengths
    from policies.methods.hac import HORIZON, HACConfig, _distance, episode_transitions, train_hac_online

    rng = np.random.default_rng(0)
    cfg = HACConfig(reward="detour", her_future=0)
    expert = episode_transitions(scene["expert"].states, scene["expert"].actions, cfg, rng, PlanLengths())
    assert expert.rewards.tolist() == [0.0] * 4  # every step on a shortest path costs nothing
    wander = episode_transitions(scene["wander"].states, scene["wander"].actions, cfg, rng, PlanLengths())
    assert wander.rewards.tolist() == [0.0, -HORIZON, -2.0]  # the failed test keeps HAC's penalty
    sparse = episode_transitions(scene["wander"].states, scene["wander"].actions, HACConfig(her_future=0), rng)
    assert sparse.rewards.tolist() == [-1.0, -HORIZON, -1.0]
    with pytest.raises(ValueError, match="needs a distance"):
        episode_transitions(scene["wander"].states, scene["wander"].actions, cfg, rng)
    with pytest.raises(ValueError, match="pass --dataset"):
        _distance(HACConfig(reward="detour", pel_distance="data"), None)
    with pytest.raises(ValueError, match="pass --dataset"):
        train_hac_online(HACConfig(demos=True), str(tmp_path / "online"), None, backend="symbolic", progress=False)


def test_hac_replay_buffer_is_a_ring():
    from policies.methods.hac import ReplayBuffer, Transitions

    def batch(first, n):
        ids = np.arange(first, first + n)
        s = np.repeat(ids[:, None], 66, 1).astype(np.float32)
        return Transitions(s, ids, -np.ones(n, np.float32), s, np.zeros(n, np.float32))

    buffer = ReplayBuffer(5)
    buffer.add(batch(0, 3))
    assert len(buffer) == 3 and set(buffer.sample(np.random.default_rng(0), 50).actions) == {0, 1, 2}
    buffer.add(batch(3, 4))  # 7 added: the oldest 2 overwritten
    assert len(buffer) == 5 and set(buffer.sample(np.random.default_rng(0), 200).actions) == {2, 3, 4, 5, 6}
    buffer.add(batch(10, 8))  # more than it holds at once: the newest 5
    assert set(buffer.sample(np.random.default_rng(0), 200).actions) == {13, 14, 15, 16, 17}


def test_hac_checkpoints_from_before_the_critic_options_load_as_they_were(tmp_path):
    from policies.evaluation.runner import load_macro_policy
    from policies.methods.checkpoint import make_checkpoint, save_checkpoint
    from policies.methods.hac import HORIZON, HACConfig, QNet

    old = QNet(HACConfig(hidden=16, critic="sigmoid", normalized=False))
    config = {k: v for k, v in vars(HACConfig(hidden=16)).items() if k not in ("critic", "normalized", "reward",
                                                                             "pel_distance", "demos")}
    save_checkpoint(str(tmp_path / "ckpt.pt"), make_checkpoint("hac_offline", config, old.state_dict(), None))
    state = torch.randn(4, 66)
    policy = load_macro_policy(str(tmp_path / "ckpt.pt"))
    q = policy.net(state)
    assert torch.allclose(q, old(state)) and bool((q <= 0).all() and (q >= -HORIZON).all())
    new = QNet(HACConfig(hidden=16))
    assert not new.bounded and isinstance(new.net[0], torch.nn.Module) and type(new.net[0]).__name__ == "LengthScale"


def test_rtg_variant_sees_the_goal_block():
    from policies.methods.mtgc_dt import TrainConfig
    from policies.models.mtgc_dt import MTGCDT, ModelConfig

    torch.manual_seed(0)
    states = torch.rand(1, 3, 66)
    other_goal = states.clone()
    other_goal[..., STATE_SLICES["goal"]] = torch.rand(1, 3, 24)
    args = (torch.zeros(1, 3, dtype=torch.long), torch.arange(3)[None], torch.ones(1, 3, dtype=torch.bool),
            torch.ones(1, 3))
    assert TrainConfig(variant="rtg").model_config(8).rtg_sees_goal
    for sees, differs in ((True, True), (False, False)):  # False: checkpoints made before (goal-blind)
        model = MTGCDT(ModelConfig("rtg", embed_dim=16, layers=1, heads=2, max_steps=8, rtg_sees_goal=sees)).eval()
        assert (not torch.allclose(model(states, *args), model(other_goal, *args))) == differs


def test_bootstrap_interval_over_training_seeds():
    from policies.evaluation.stats import paired_difference, seed_interval

    ci = seed_interval([0.9, 1.0, 0.8, 0.95, 0.85])
    assert ci.mean == pytest.approx(0.9) and ci.low < 0.9 < ci.high and 0.8 <= ci.low and ci.high <= 1.0
    assert ci == seed_interval([0.9, 1.0, 0.8, 0.95, 0.85])  # deterministic
    same = seed_interval([0.7, 0.7, 0.7])
    assert (same.low, same.mean, same.high, same.seeds) == (pytest.approx(0.7),) * 3 + (3,)
    one = seed_interval([0.5])
    assert (one.low, one.high, one.seeds) == (0.5, 0.5, 1)  # one seed: no spread to speak of
    wide, narrow = seed_interval([0.2, 1.0, 0.6]), seed_interval([0.55, 0.65, 0.6])
    assert wide.high - wide.low > narrow.high - narrow.low
    assert ci.format() == f"90.0 [{100 * ci.low:.1f}, {100 * ci.high:.1f}]"
    # paired: b is a's per-seed value minus 0.1 on four seeds, tied on one
    d = paired_difference([0.9, 1.0, 0.8, 0.95, 0.85], [0.8, 0.9, 0.7, 0.85, 0.85])
    assert d.difference.mean == pytest.approx(0.08) and (d.a_better, d.b_better, d.ties) == (4, 0, 1)
    assert d.difference.low > 0
    with pytest.raises(ValueError, match="same seeds"):
        paired_difference([1.0, 0.5], [1.0])
    with pytest.raises(ValueError, match="non-empty"):
        seed_interval([])


def test_learning_curves_over_seeds_keep_the_steps_every_seed_has():
    from experiments.seeded import summarize_curves

    def point(step, stack, sort):
        return {"step": step, "stack_success": stack, "sort_success": sort}

    seed0 = [point(500, 0.2, 0.4), point(1000, 0.6, 0.8), point(1500, 1.0, 1.0)]
    seed1 = [point(500, 0.4, 0.6), point(1000, 0.8, 1.0)]  # cut short: its curve ends at 1000
    curve = summarize_curves([seed0, seed1])
    assert curve["steps"] == [500, 1000] and curve["seeds"] == 2
    assert [c["mean"] for c in curve["stack"]] == pytest.approx([0.3, 0.7])
    assert [c["mean"] for c in curve["both"]] == pytest.approx([0.4, 0.8])
    assert curve["stack"][0]["low"] == pytest.approx(0.2) and curve["stack"][0]["high"] == pytest.approx(0.4)


def test_hac_online_curves_whose_points_fall_at_other_steps_are_matched_by_order():
    """HAC online's k-th point falls wherever an actors' round ends past k/points of the budget, so two
    seeds share only the last step; matched by step they would give a one-point band."""
    from experiments.seeded import summarize_curves

    def point(step, stack, sort):
        return {"step": step, "stack_success": stack, "sort_success": sort}

    seed0 = [point(10016, 0.2, 0.4), point(20020, 0.6, 0.8), point(30000, 1.0, 1.0)]
    seed1 = [point(10031, 0.4, 0.6), point(20000, 0.8, 1.0), point(30000, 1.0, 0.8)]
    assert summarize_curves([seed0, seed1])["steps"] == [30000]
    curve = summarize_curves([seed0, seed1], by_order=True)
    assert curve["steps"] == [10024, 20010, 30000] and curve["seeds"] == 2
    assert [c["mean"] for c in curve["stack"]] == pytest.approx([0.3, 0.7, 1.0])
    assert [c["mean"] for c in curve["sort"]] == pytest.approx([0.5, 0.9, 0.9])
    with pytest.raises(ValueError, match="one length"):
        summarize_curves([seed0, seed1[:2]], by_order=True)


def test_a_curve_still_rising_at_its_end_is_told_from_a_flat_one():
    from experiments.report import _rise_verdict
    from experiments.seeded import late_rise

    def curve(values):  # a point every 10000 steps, both tasks alike
        return [{"step": 10_000 * (i + 1), "stack_success": v, "sort_success": v} for i, v in enumerate(values)]

    flat = [curve([0.2, 0.5, 0.8, 0.9, 0.95, 0.95, 0.96, 0.95, 0.96, 0.95]),
            curve([0.3, 0.6, 0.7, 0.9, 0.9, 0.94, 0.95, 0.94, 0.95, 0.95])]
    rising = [curve([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]),
              curve([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])]
    r = late_rise(rising)  # last 20 % (80k-100k: 3 points) against 60k-80k (2 points)
    assert r["difference"]["mean"] == pytest.approx((0.9 - 0.65 + 0.8 - 0.55) / 2) and r["a_better"] == 2
    assert _rise_verdict(r["difference"]).startswith("still rising")
    assert _rise_verdict(late_rise(flat)["difference"]).startswith("flat")
    assert late_rise([curve([0.5])]) is None  # one point: no window before the last 20 %


def test_every_policy_samples_at_a_temperature_reproducibly(scene):
    from policies.models.policy import DTPolicy, GreedyStatePolicy, with_temperature

    class Scores(torch.nn.Module):  # fixed scores: action 3 best, 5 close behind, the rest far
        def forward(self, states):
            out = torch.full((len(states), 10), -10.0)
            out[:, 3], out[:, 5] = 1.0, 0.5
            return out

    greedy = GreedyStatePolicy(Scores())
    assert {greedy.act(scene["s0"]) for _ in range(20)} == {3}
    sampled = with_temperature(GreedyStatePolicy(Scores()), 1.0)
    sampled.seed_episode(7)
    first = [sampled.act(scene["s0"]) for _ in range(200)]
    assert set(first) <= {3, 5} and 0.5 < first.count(3) / 200 < 0.8  # softmax(1, 0.5): 0.62 for action 3
    sampled.seed_episode(7)
    assert [sampled.act(scene["s0"]) for _ in range(200)] == first  # a function of the episode's seed
    with pytest.raises(ValueError, match=">= 0"):
        with_temperature(greedy, -1.0)

    class Own:
        def reset(self):
            pass

        def act(self, state):
            return 0

    with pytest.raises(ValueError, match="cannot sample"):
        with_temperature(Own(), 1.0)
    assert with_temperature(Own(), 0.0).act(None) == 0
    assert issubclass(DTPolicy, type(sampled).__mro__[1])  # the MTGC-DT policy shares the rule


def test_seed_intervals_agree_with_rliable_and_its_aggregates_are_sane():
    """``seed_interval`` is rliable's stratified bootstrap with one task (vectorised): the two agree
    within Monte-Carlo error; rliable's IQM and probability of improvement behave as stated."""
    import numpy as np
    from rliable import library, metrics

    from policies.evaluation.stats import improvement_probability, iqm_interval, seed_interval

    per_seed = [0.62, 0.9, 0.78, 0.98, 0.7]
    ours = seed_interval(per_seed)
    _, ci = library.get_interval_estimates({"x": np.array(per_seed)[:, None]}, lambda s: np.array([metrics.aggregate_mean(s)]),
                                           reps=10_000, random_state=np.random.RandomState(1))
    assert abs(ours.low - ci["x"][0, 0]) < 0.02 and abs(ours.high - ci["x"][1, 0]) < 0.02
    iqm = iqm_interval([[1.0, 0.9], [0.0, 0.95], [1.0, 1.0], [0.95, 0.9], [1.0, 0.85]])  # the 0.0 seed is trimmed
    assert iqm.seeds == 5 and iqm.low <= iqm.mean <= iqm.high and iqm.mean > 0.9
    better = improvement_probability([[0.9, 0.95]] * 4 + [[1.0, 1.0]], [[0.5, 0.6]] * 5)
    assert better.mean == 1.0 and improvement_probability([[0.5, 0.5]] * 3, [[0.5, 0.5]] * 3).mean == 0.5


def test_iqm_and_improvement_intervals_are_rliables_numbers():
    """``iqm_interval`` and ``improvement_probability`` repeat rliable's draws and vectorise its
    statistic: the same point and interval as rliable's ``get_interval_estimates`` (seeded as ours
    is) to 1e-12, on scores with ties, equal task columns, unequal run counts and up to 9 tasks."""
    import warnings

    import numpy as np
    from rliable import library, metrics

    from policies.evaluation import stats

    warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)

    def rliables(scores, func, reps):
        with stats._numpy_global_seed():
            point, ci = library.get_interval_estimates({"k": scores}, func, reps=reps, confidence_interval_size=stats.CONFIDENCE,
                                                       random_state=np.random.RandomState(0))
        return np.array([point["k"][0], ci["k"][0, 0], ci["k"][1, 0]])

    def ours(interval):
        return np.array([interval.mean, interval.low, interval.high])

    rng = np.random.default_rng(3)
    shapes = [(5, 2, 5), (3, 1, 4), (6, 9, 6), (2, 3, 7), (10, 2, 10)]  # runs of x, tasks, runs of y
    for i, (runs_x, tasks, runs_y) in enumerate(shapes):
        levels = 4 if i % 2 else 50  # few levels: many ties
        x, y = rng.integers(0, levels + 1, (runs_x, tasks)) / levels, rng.integers(0, levels + 1, (runs_y, tasks)) / levels
        if runs_x == runs_y:
            y[:, 0] = x[:, 0]  # a task on which the two are equal: rliable's 0.5
        iqm = rliables(x, lambda s: np.array([metrics.aggregate_iqm(s)]), 40)
        np.testing.assert_allclose(ours(stats._iqm_interval(x, 40)), iqm, rtol=0, atol=1e-12)
        better = rliables([x, y], lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), 40)
        np.testing.assert_allclose(ours(stats._improvement_probability(x, y, 40)), better, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="without NaN"):
        stats._improvement_probability(np.array([[np.nan, 1.0]]), np.ones((1, 2)), 10)


def test_rliable_intervals_are_remembered_by_their_inputs():
    """Asked again for the same scores (a rebuild asks for most twice), the interval is the one
    computed, unchanged; other scores, even of the same shape, or the pair the other way round,
    are computed afresh."""
    import numpy as np

    from policies.evaluation import stats

    x, y = np.array([[1.0, 0.9], [0.4, 0.95], [1.0, 1.0]]), np.array([[0.5, 0.6], [0.9, 0.4], [0.7, 0.7]])
    first = stats.iqm_interval(x, reps=200)
    assert stats.iqm_interval(x.copy(), reps=200) is first and first == stats._iqm_interval(x, 200)
    assert stats.iqm_interval(y, reps=200) != first
    better = stats.improvement_probability(x, y, reps=200)
    assert better == stats._improvement_probability(x, y, 200)
    assert stats.improvement_probability(y, x, reps=200).mean == pytest.approx(1 - better.mean)


def test_a_ceiling_cell_states_the_exact_interval_it_still_allows():
    """[100, 100] from a bootstrap is not certainty: the page states the Clopper-Pearson lower end for
    the pooled episodes, which is the Beta(n, 1) quantile at alpha / 2."""
    from scipy.stats import beta

    from experiments.report import all_success_lower_bound

    for n in (1, 50, 250):
        assert all_success_lower_bound(n) == pytest.approx(beta.ppf(0.025, n, 1))
    assert 0.985 < all_success_lower_bound(250) < 0.986
