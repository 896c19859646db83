"""Learning in the rearrangement family (symbolic backend): its mixed-quality training datasets
(``dthrl collect --task rearrange``), the object-centric MTGC-DT reading its token layout (output
size by N and P, equivariance to relisting the cubes), a tiny model trained and evaluated end to
end, and the one-line refusal of a checkpoint of another layout. Tiny models, seconds."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import policies  # noqa: F401 (registers the ids)
from policies.cli import main
from policies.core.objects import permute_tokens
from policies.core.rearrange_observation import (
    CUBE_FIELDS,
    CUBE_TOKEN_DIM,
    CUBES_START,
    MAX_CUBES,
    MAX_PLACES,
    REARRANGE_LAYOUT,
    REARRANGE_STATE_DIM,
    observed_action_mask,
    true_symbolic_state,
)
from policies.data.dataset import load_dataset
from policies.data.sequences import build_sequences
from policies.models.object_dt import ObjectDT, ObjectModelConfig
from policies.models.policy import ObjectDTPolicy

TINY = dict(embed_dim=16, set_layers=1, layers=1, heads=2, dropout=0.0)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """24 episodes at N = 3 and 4 with a detour-heavy mix, through the command."""
    out = str(tmp_path_factory.mktemp("rearrange") / "data.h5")
    assert main(["collect", "--task", "rearrange", "--backend", "symbolic", "--num-cubes", "3-4", "--episodes", "24",
                 "--expert-fraction", "0.25", "--suboptimal-fraction", "0.5", "--out", out, "--no-progress"]) == 0
    return out


def test_the_dataset_round_trip_keeps_camera_states_true_states_and_legal_masks(dataset):
    data = load_dataset(dataset)
    assert data.state_layout == "rearrange" and data.states.shape[1] == REARRANGE_STATE_DIM
    assert data.true_states is not None and data.true_states.shape == data.states.shape
    assert sorted(set(data.num_cubes.tolist())) == [3, 4] and set(data.num_places.tolist()) == {4}
    qualities = {e.quality for e in data.episodes()}
    assert qualities == {"expert", "suboptimal", "random"}
    hidden = 0
    for ep in data.episodes():
        assert ep.task == "rearrange" and ep.backend == "symbolic" and ep.true_states.shape == ep.states.shape
        assert ep.action_masks.shape == (ep.length, 2 * ep.num_cubes + ep.num_places + 1)
        for t in range(ep.length):  # the recorded mask is the observed one, and the action taken obeys it
            np.testing.assert_array_equal(ep.action_masks[t], observed_action_mask(ep.states[t]))
            assert ep.action_masks[t, ep.actions[t]]
        for true in ep.true_states:
            true_symbolic_state(true)  # every support stated exactly
        cubes = ep.states[:, CUBES_START:CUBES_START + MAX_CUBES * CUBE_TOKEN_DIM].reshape(len(ep.states), MAX_CUBES, -1)
        seen = cubes[:, : ep.num_cubes, CUBE_FIELDS["seen"].start]
        hidden += int((seen < 0.5).sum())
    assert hidden > 0  # the states are the camera's: cubes inside towers are hidden
    assert data.episode(0).success == bool(data.success[0])


def test_sequences_relabel_failed_episodes_and_keep_their_camera_states(dataset):
    data = load_dataset(dataset)
    seq = build_sequences(data)
    assert seq.relabelled.any() and (~seq.relabelled).any()
    assert seq.states.shape[2] == REARRANGE_STATE_DIM
    assert (seq.detour[seq.mask] >= 0).all() and seq.detour[seq.mask].max() > 0


def _observation(num_cubes: int, num_places: int, seed: int = 0, steps: int = 3) -> np.ndarray:
    """A camera frame a few expert steps into an episode (something held or moved)."""
    from policies.core.rearrange_expert import RearrangeExpert

    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=num_cubes, num_places=num_places)
    expert = RearrangeExpert()
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, *_ = env.step(expert.act(obs))
    return obs


@pytest.mark.parametrize("num_cubes,num_places", [(3, 4), (6, 5), (8, 6), (10, 6)])
def test_the_action_head_tracks_the_scene_size(num_cubes, num_places):
    torch.manual_seed(0)
    model = ObjectDT(ObjectModelConfig(layout="rearrange", **TINY)).eval()
    obs = torch.as_tensor(_observation(num_cubes, num_places))[None, None]
    zeros = torch.zeros(1, 1, dtype=torch.long)
    logits = model(obs, zeros, zeros, torch.ones(1, 1, dtype=torch.bool))[0, 0]
    assert logits.shape == (REARRANGE_LAYOUT.num_actions,) == (2 * MAX_CUBES + MAX_PLACES + 1,)
    assert int(torch.isfinite(logits).sum()) == 2 * num_cubes + num_places + 1
    policy = ObjectDTPolicy(model)
    action = policy.act(obs[0, 0].numpy())
    assert 0 <= action < 2 * num_cubes + num_places + 1
    # the policy scores the scene's own vocabulary: pick 0..N-1, place_on 0..N-1, place_at 0..P-1, put_down
    torch.testing.assert_close(policy.last_scores, logits[torch.isfinite(logits)])


@pytest.mark.parametrize("options", [{}, {"reverse_relations": True, "action_mask": True}], ids=["default", "reverse"])
def test_relisting_the_cubes_relists_the_pick_and_place_on_logits(options):
    torch.manual_seed(1)
    model = ObjectDT(ObjectModelConfig(layout="rearrange", **TINY, **options)).eval()
    n, p = 7, 5
    frames = [_observation(n, p, seed=2, steps=k) for k in (1, 2, 3)]
    order = np.random.default_rng(0).permutation(MAX_CUBES)  # new token i is old token order[i]
    moved = [permute_tokens(f, REARRANGE_LAYOUT, order) for f in frames]
    actions = torch.tensor([[0, MAX_CUBES + 1, 2]])  # pick 0, place_on 1, pick 2 (padded layout)
    inverse = np.argsort(order)  # old token j is new token inverse[j]
    moved_actions = torch.tensor([[int(inverse[0]), MAX_CUBES + int(inverse[1]), int(inverse[2])]])
    timesteps, mask = torch.arange(3)[None], torch.ones(1, 3, dtype=torch.bool)
    with torch.no_grad():
        before = model(torch.as_tensor(np.stack(frames))[None], actions, timesteps, mask)[0]
        after = model(torch.as_tensor(np.stack(moved))[None], moved_actions, timesteps, mask)[0]
    c = MAX_CUBES
    for block in (0, 1):  # pick, place_on: per cube token
        torch.testing.assert_close(after[:, block * c:(block + 1) * c], before[:, block * c + order], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(after[:, 2 * c:], before[:, 2 * c:], rtol=1e-5, atol=1e-5)  # place_at, put_down


def test_a_tiny_model_trains_and_acts_at_sizes_it_never_saw(dataset, tmp_path):
    from policies.evaluation.runner import evaluate_checkpoint
    from policies.methods.checkpoint import load_checkpoint
    from policies.methods.mtgc_dt import TrainConfig, train

    cfg = TrainConfig(architecture="objects", embed_dim=16, set_layers=1, layers=1, heads=2, steps=3, batch_size=4,
                      warmup_steps=1)
    summary = train(cfg, str(tmp_path / "run"), dataset, progress=False)
    assert summary["steps"] == 3 and np.isfinite(summary["final_loss"])
    ckpt = str(tmp_path / "run" / "ckpt.pt")
    assert load_checkpoint(ckpt)["meta"]["model_config"]["layout"] == "rearrange"
    for n in (4, 10):  # trained on 3 and 4 cubes; 10 is zero-shot
        report = evaluate_checkpoint(ckpt, "rearrange", "symbolic", episodes=2, seeds=1, base_seed=0, progress=False,
                                     controller_kwargs={"num_cubes": n})
        assert report.episodes == 2 and report.seeds == 1
    assert main(["eval", "--checkpoint", ckpt, "--task", "rearrange", "--backend", "symbolic", "--num-cubes", "6",
                 "--seeds", "1", "--episodes", "1", "--no-progress", "--json"]) == 0


@pytest.mark.parametrize("checkpoint", ["objects", "default"])
def test_a_checkpoint_of_another_layout_is_refused_in_one_line(checkpoint, capsys):
    status = main(["eval", "--checkpoint", checkpoint, "--task", "rearrange", "--backend", "symbolic", "--num-cubes",
                   "6", "--seeds", "1", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1
    assert err.startswith("dthrl eval: error: ") and "cannot act in this task" in err


def test_a_rearrange_checkpoint_is_refused_in_the_stacking_task(dataset, tmp_path, capsys):
    from policies.methods.mtgc_dt import TrainConfig, train

    train(TrainConfig(architecture="objects", steps=1, batch_size=2, warmup_steps=1, **TINY),
          str(tmp_path / "run"), dataset, progress=False)
    status = main(["eval", "--checkpoint", str(tmp_path / "run" / "ckpt.pt"), "--task", "stack", "--backend",
                   "symbolic", "--seeds", "1", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "--task rearrange only" in err


@pytest.mark.parametrize("option", [["--workers", "2"], ["--executor", "ray"], ["--initial-towers"]])
def test_collect_refuses_the_options_rearrange_does_not_use_in_one_line(option, tmp_path, capsys):
    out = tmp_path / "data.h5"
    status = main(["collect", "--task", "rearrange", "--backend", "symbolic", "--num-cubes", "3", "--episodes", "2",
                   "--out", str(out), "--no-progress", *option])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1
    assert option[0] in err and "not for --task rearrange" in err
    assert not out.exists()  # nothing written


@pytest.mark.parametrize("history", [True, False], ids=["history", "memoryless"])
def test_the_memoryless_twin_decides_from_the_current_camera_frame_only(history):
    """``history=False``: the same set encoder and head, no Transformer over time, no previous
    action, no timestep: another past before the same last frame gives the same last logits
    (the model with history reads that past, so its logits move)."""
    torch.manual_seed(2)
    model = ObjectDT(ObjectModelConfig(layout="rearrange", history=history, **TINY)).eval()
    past = [_observation(6, 5, seed=4, steps=k) for k in (1, 2)]
    other_past = [_observation(6, 5, seed=5, steps=k) for k in (2, 4)]
    last = _observation(6, 5, seed=4, steps=3)
    timesteps, mask = torch.arange(3)[None], torch.ones(1, 3, dtype=torch.bool)
    with torch.no_grad():
        a = model(torch.as_tensor(np.stack(past + [last]))[None], torch.tensor([[0, MAX_CUBES + 1, 2]]), timesteps, mask)
        b = model(torch.as_tensor(np.stack(other_past + [last]))[None], torch.tensor([[3, 2 * MAX_CUBES, 1]]), timesteps,
                  mask)
    finite = torch.isfinite(a[0, -1])
    assert history == (not torch.allclose(a[0, -1, finite], b[0, -1, finite]))
    assert bool(model.blocks) == history


def test_the_memoryless_twin_trains_on_the_same_data_through_the_command(dataset, tmp_path):
    from policies.methods.checkpoint import load_checkpoint

    out = tmp_path / "memoryless"
    assert main(["train", "--method", "mtgc_dt", "--architecture", "objects", "--no-history", "--dataset", dataset,
                 "--out", str(out), "--embed-dim", "16", "--set-layers", "1", "--heads", "2", "--steps", "2",
                 "--batch-size", "4", "--warmup-steps", "1", "--no-progress", "--json"]) == 0
    config = load_checkpoint(str(out / "ckpt.pt"))["meta"]["model_config"]
    assert config["layout"] == "rearrange" and config["history"] is False
    assert main(["eval", "--checkpoint", str(out / "ckpt.pt"), "--task", "rearrange", "--backend", "symbolic",
                 "--num-cubes", "8", "--seeds", "1", "--episodes", "1", "--no-progress", "--json"]) == 0


@pytest.mark.parametrize("backend,suffix", [("maniskill", ".h5"), ("robosuite", ".hdf5")])
@pytest.mark.parametrize("option,message", [(["--workers", "2"], "--workers: not for --task rearrange"),
                                            (["--resume"], "--resume: not for --task rearrange"),
                                            (["--num-cubes", "3-4"], "one size per"),
                                            (["--num-cubes", "11"], "num_cubes"),
                                            (["--wrong-suffix"], "demo files end in")],
                         ids=["workers", "resume", "range", "size", "suffix"])
def test_collect_in_a_simulator_refuses_bad_options_in_one_line_and_writes_nothing(backend, suffix, option, message,
                                                                                 tmp_path, capsys):
    """The simulators' native collection (``demos.rearrange``) refuses before any simulator starts."""
    out = tmp_path / ("data.json" if option == ["--wrong-suffix"] else f"data{suffix}")
    option = [] if option == ["--wrong-suffix"] else option
    status = main(["collect", "--task", "rearrange", "--backend", backend, "--episodes", "2", "--out", str(out),
                   "--no-progress", *option])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and message in err, err
    assert list(tmp_path.iterdir()) == []  # nothing written, no parts folder


@pytest.mark.parametrize("backend,suffix", [("maniskill", ".h5"), ("robosuite", ".hdf5")])
def test_collect_in_a_simulator_refuses_an_existing_file_unless_overwrite(backend, suffix, tmp_path, capsys):
    out = tmp_path / f"data{suffix}"
    out.write_bytes(b"kept")
    status = main(["collect", "--task", "rearrange", "--backend", backend, "--episodes", "2", "--out", str(out),
                   "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "--overwrite" in err
    assert out.read_bytes() == b"kept" and sorted(p.name for p in tmp_path.iterdir()) == [out.name]


# ---- the data distance (issue 51's equal information) ----------------------------------------------
def _true_setting_episode(actions_or_expert, num_cubes: int = 3, seed: int = 0):
    """A MacroEpisode played in the true setting (its states are its true states): the expert's
    moves to the goal (``"expert"``) or the given macro-actions."""
    from policies.core.rearrange_expert import RearrangeExpert
    from policies.data.dataset import MacroEpisode

    env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=num_cubes, state="true", disable_env_checker=True)
    obs, info = env.reset(seed=seed)
    expert, states, actions, ok = RearrangeExpert(), [obs], [], []
    done = False
    while not done:
        action = expert.act(obs) if actions_or_expert == "expert" else actions_or_expert[len(actions)]
        obs, _, terminated, truncated, info = env.step(action)
        states.append(obs)
        actions.append(action)
        ok.append(info["primitive_success"])
        done = terminated or truncated or (actions_or_expert != "expert" and len(actions) == len(actions_or_expert))
    m, task = len(actions), env.unwrapped.task
    env.close()
    states = np.stack(states).astype(np.float32)
    return MacroEpisode(task.name, task.task_id, states, np.array(actions), np.ones(m, np.int64), np.zeros(m, np.float32),
                        np.array(ok, bool), "random", bool(info.get("success", False)), -1, seed, "symbolic",
                        true_states=states.copy())


def test_the_data_distance_equals_the_planners_along_the_experts_paths(tmp_path):
    """Expert episodes from the true state follow optimal plans: along them the data know the
    shortest way, so the data distance is the plan length, counting down to 0 at the goal."""
    from policies.data.sequences import RearrangeDataDistances, RearrangePlanLengths

    out = str(tmp_path / "expert.h5")
    assert main(["collect", "--task", "rearrange", "--backend", "symbolic", "--num-cubes", "3-4", "--episodes", "6",
                 "--expert-fraction", "1", "--suboptimal-fraction", "0", "--state", "true", "--out", out,
                 "--no-progress"]) == 0
    episodes = load_dataset(out).episodes()
    data, oracle = RearrangeDataDistances(episodes), RearrangePlanLengths()
    for ep in episodes:
        assert ep.success and ep.length > 0
        distances = [data(s) for s in ep.true_states]
        assert distances == [oracle(s) for s in ep.true_states] == list(range(ep.length, -1, -1))


def test_the_data_distance_is_unreachable_where_the_data_never_go_on_towards_the_goal():
    from policies.data.sequences import (
        REARRANGE_UNREACHABLE_DISTANCE,
        RearrangeDataDistances,
        RearrangePlanLengths,
        rearrange_detours,
    )

    expert = _true_setting_episode("expert", seed=2)  # 3 cubes, a 6-step plan, two cubes clear at the start
    clear = np.flatnonzero(observed_action_mask(expert.true_states[0])[:3])
    other = int(next(c for c in clear if c != int(expert.actions[0])))  # pick another: a state the expert never saw
    wander = _true_setting_episode([other], seed=2)
    assert true_symbolic_state(wander.true_states[1]) not in {true_symbolic_state(s) for s in expert.true_states}
    data, oracle = RearrangeDataDistances([expert, wander]), RearrangePlanLengths()
    assert data(wander.true_states[0]) == oracle(wander.true_states[0]) == expert.length
    assert oracle(wander.true_states[1]) < REARRANGE_UNREACHABLE_DISTANCE
    assert data(wander.true_states[1]) == REARRANGE_UNREACHABLE_DISTANCE  # no episode went on from there
    assert rearrange_detours(wander, data).tolist() == [4.0]  # the largest detour (MAX_DETOUR)
    assert rearrange_detours(wander, oracle).tolist() == [2.0]  # one step away from the goal
    # another goal (where the expert stood two steps in, every support as it was there): the same
    # graph, searched backwards from where that goal holds
    from policies.core.rearrange_observation import with_goal_supports

    goal = true_symbolic_state(expert.true_states[2]).supports
    assert [data(with_goal_supports(s, goal)) for s in expert.true_states[:3]] == [2, 1, 0]


@pytest.mark.parametrize("failure_rate", ["0", "0.3"])
def test_the_data_distance_is_never_below_the_planners(tmp_path, failure_rate):
    """Every true state of a mixed-quality dataset, with its own goal and relabelled: the data
    distance is at least the plan length (the data hold only transitions of the model, failed
    placements included), and strictly more somewhere (the data miss shorter ways)."""
    from policies.data.sequences import RearrangeDataDistances, RearrangePlanLengths, rearrange_hindsight

    out = str(tmp_path / "mix.h5")
    assert main(["collect", "--task", "rearrange", "--backend", "symbolic", "--num-cubes", "3-4", "--episodes", "16",
                 "--failure-rate", failure_rate, "--seed", "3", "--out", out, "--no-progress"]) == 0
    episodes = load_dataset(out).episodes()
    data, oracle = RearrangeDataDistances(episodes), RearrangePlanLengths()
    pairs = [(data(s), oracle(s)) for ep in episodes for e in (ep, rearrange_hindsight(ep)) if e is not None
             for s in e.true_states]
    assert all(d >= o for d, o in pairs)
    assert any(d > o for d, o in pairs) and any(d == o > 0 for d, o in pairs)


def test_the_training_command_runs_with_the_data_distance(dataset, tmp_path):
    from policies.methods.checkpoint import load_checkpoint

    data = load_dataset(dataset)
    oracle, own = build_sequences(data), build_sequences(data, distance="data")
    for name in ("states", "actions", "mask", "rtg", "relabelled"):  # the same sequences, other detours
        np.testing.assert_array_equal(getattr(own, name), getattr(oracle, name))
    assert (own.detour[own.mask] != oracle.detour[oracle.mask]).any()
    out = tmp_path / "data_distance"
    assert main(["train", "--method", "mtgc_dt", "--architecture", "objects", "--dataset", dataset, "--pel-distance",
                 "data", "--out", str(out), "--embed-dim", "16", "--set-layers", "1", "--layers", "1", "--heads", "2",
                 "--steps", "2", "--batch-size", "4", "--warmup-steps", "1", "--no-progress", "--json"]) == 0
    assert load_checkpoint(str(out / "ckpt.pt"))["config"]["pel_distance"] == "data"
    with pytest.raises(ValueError, match="charge rule only"):
        build_sequences(data, distance="data", failures="free")


def _padded_mask(obs: np.ndarray) -> np.ndarray:
    """``observed_action_mask`` of ``obs`` in the padded layout (absent objects' actions False)."""
    mask = observed_action_mask(obs)
    n, p = REARRANGE_LAYOUT.scene_size(obs)
    out = np.zeros(REARRANGE_LAYOUT.num_actions, bool)
    out[REARRANGE_LAYOUT.padded_table(n, p)] = mask
    return out


def test_the_models_observed_mask_is_the_cameras_rule_on_every_recorded_state(dataset):
    """``observed_available`` (batched torch) against ``observed_action_mask`` (the one definition),
    on every camera and true state of the dataset and on frames of larger scenes, holding and not."""
    from policies.models.object_dt import observed_available

    data = load_dataset(dataset)
    frames = [*data.states, *data.true_states]
    frames += [_observation(n, p, seed=s, steps=k) for n, p in ((8, 6), (10, 6)) for s in (0, 1) for k in (1, 2, 5, 8)]
    frames = np.stack(frames).astype(np.float32)
    lifted = frames.copy()  # every cube at the top level of the tallest tower allowed: nothing to place on
    cubes = lifted[:, CUBES_START:CUBES_START + MAX_CUBES * CUBE_TOKEN_DIM].reshape(len(lifted), MAX_CUBES, -1)
    cubes[:, :, CUBE_FIELDS["pose"].start + 2] = 0.02 + 4 * 0.04
    frames = np.concatenate([frames, lifted])
    ours = observed_available(torch.as_tensor(frames), REARRANGE_LAYOUT).numpy()
    expected = np.stack([_padded_mask(f) for f in frames])
    holding = frames[:, REARRANGE_LAYOUT.header_fields["holding"].start] > 0.5
    assert holding.any() and (~holding).any() and (~expected[:, : 2 * MAX_CUBES]).any()
    np.testing.assert_array_equal(ours, expected)


def test_with_the_action_mask_the_model_never_scores_what_the_camera_rules_out(dataset, tmp_path):
    """``--action-mask``: trained through the command; its logits are finite exactly where the
    observed preconditions hold (training and decoding read the same rule), and the policy chooses
    only those; the default model scores every action of the scene."""
    from policies.methods.mtgc_dt import load_policy_model

    out = tmp_path / "masked"
    assert main(["train", "--method", "mtgc_dt", "--architecture", "objects", "--action-mask", "--dataset", dataset,
                 "--out", str(out), "--embed-dim", "16", "--set-layers", "1", "--layers", "1", "--heads", "2",
                 "--steps", "2", "--batch-size", "4", "--warmup-steps", "1", "--no-progress", "--json"]) == 0
    model, ckpt = load_policy_model(str(out / "ckpt.pt"))
    assert ckpt["meta"]["model_config"]["action_mask"] is True
    episode = load_dataset(dataset).episode(0)
    states = torch.as_tensor(episode.states[: episode.length])[None]
    steps = torch.arange(episode.length)[None]
    with torch.no_grad():
        logits = model(states, torch.zeros_like(steps), steps, torch.ones_like(steps, dtype=torch.bool))[0]
    expected = np.stack([_padded_mask(s) for s in episode.states[: episode.length]])
    np.testing.assert_array_equal(torch.isfinite(logits).numpy(), expected)
    policy = ObjectDTPolicy(model)
    for state in episode.states[: episode.length]:
        assert observed_action_mask(state)[policy.act(state)]
    unmasked = ObjectDT(ObjectModelConfig(layout="rearrange", **TINY)).eval()
    with torch.no_grad():
        finite = torch.isfinite(unmasked(states, torch.zeros_like(steps), steps, torch.ones_like(steps, dtype=torch.bool))[0])
    assert (finite.numpy() & ~expected).any()


def test_the_action_mask_is_refused_for_the_stacking_layout_in_one_line(tmp_path, capsys):
    with pytest.raises(ValueError, match="rearrange layout"):
        ObjectModelConfig(layout="objects", action_mask=True)
    with pytest.raises(ValueError, match="objects architecture"):
        from policies.methods.mtgc_dt import TrainConfig

        TrainConfig(action_mask=True).model_config(32)


@pytest.mark.parametrize("reverse", [False, True], ids=["default", "reverse_relations"])
def test_with_reverse_relations_a_place_reads_the_cubes_whose_goal_it_is(reverse):
    """``reverse_relations``: a place token's input changes when a cube's goal moves onto it (and
    only that place's and the old one's); without the option no place token reads any goal."""
    from policies.core.rearrange_observation import with_goal_supports

    torch.manual_seed(3)
    model = ObjectDT(ObjectModelConfig(layout="rearrange", reverse_relations=reverse, **TINY)).eval()
    n, p = 5, 5
    frame = _observation(n, p, seed=6, steps=0)
    goal = list(read_goal(frame))
    at = [1 + n + k for k in range(p)]  # the place codes
    free = next(k for k in range(p) if at[k] not in goal)
    moved = next(c for c, code in enumerate(goal) if code in at)  # a cube whose goal is a place
    old_place = at.index(goal[moved])
    goal[moved] = at[free]
    other = with_goal_supports(frame, tuple(goal))
    prev = torch.full((1, 1), -1)
    with torch.no_grad():
        a = model._tokens(torch.as_tensor(frame)[None, None], prev)[0][0, 0, 1 + MAX_CUBES:]
        b = model._tokens(torch.as_tensor(other)[None, None], prev)[0][0, 0, 1 + MAX_CUBES:]
    changed = [k for k in range(MAX_PLACES) if not torch.allclose(a[k], b[k])]
    assert changed == (sorted([old_place, free]) if reverse else [])
    assert hasattr(model, "goal_rev") == reverse


def read_goal(frame: np.ndarray) -> tuple:
    from policies.core.rearrange_observation import read_observation

    return read_observation(frame).goal


def test_settled_flags_read_the_rearrangement_layout_as_the_symbolic_state_says(dataset):
    """``settled_cubes`` on the ``rearrange`` layout (``--settled``): a cube is settled where its goal
    is ``any``, or it rests on its goal support and, if that is a cube, that cube is settled; on
    every recorded true state, against the symbolic state."""
    from policies.core.rearrange import Codes
    from policies.core.rearrange_observation import read_observation
    from policies.models.object_dt import settled_cubes

    data = load_dataset(dataset)
    states = data.true_states
    cubes = states[:, CUBES_START:CUBES_START + MAX_CUBES * CUBE_TOKEN_DIM].reshape(len(states), MAX_CUBES, -1)
    flags = settled_cubes(torch.as_tensor(cubes), REARRANGE_LAYOUT).numpy()
    counts = [0, 0]
    for state, row in zip(states, flags):
        o, sym = read_observation(state), true_symbolic_state(state)
        codes = Codes(o.num_cubes, o.num_places)

        def settled(c: int) -> bool:
            if o.goal[c] == codes.any:
                return True
            if sym.supports[c] != o.goal[c]:
                return False
            below = codes.cube_of(o.goal[c])
            return below < 0 or settled(below)

        expected = [settled(c) for c in range(o.num_cubes)]
        np.testing.assert_array_equal(row[: o.num_cubes] > 0.5, expected)
        counts[0] += sum(expected)
        counts[1] += len(expected) - sum(expected)
    assert min(counts) > 0  # both kinds occur
