"""HAC online on the set encoder (``hac_online --network objects``, ``policies.methods.hac_rearrange``):
the long-horizon study's online contender. The critic's shapes at two scene sizes, the action mask
in acting and in the target, a checkpoint that acts as the trained critic did, and a short
symbolic run that beats random play at N = 3. Symbolic backend, small models."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from policies.core.rearrange_observation import REARRANGE_LAYOUT, observed_action_mask
from policies.methods.hac import HACConfig, HACLearner, Transitions, save_hac_checkpoint
from policies.methods.hac_rearrange import (
    choose,
    play_episode,
    scene_set_tokens,
    scene_transitions,
    training_curve,
)

TINY = dict(network="objects", embed_dim=16, set_layers=1, heads=2, batch_size=32)


def _env(n: int):
    return gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=n, disable_env_checker=True)


def _table(env) -> np.ndarray:
    task = env.unwrapped.task
    return REARRANGE_LAYOUT.padded_table(task.num_cubes, task.num_places)


def test_the_set_encoder_critic_scores_each_scenes_own_actions_at_two_sizes():
    cfg = HACConfig(**TINY, scene_sizes="3,6")
    learner = HACLearner(cfg)
    learner.q.set_tokens = scene_set_tokens((3, 6))
    rng = np.random.default_rng(0)
    for n, places in ((3, 4), (6, 5)):
        env = _env(n)
        obs, _ = env.reset(seed=1)
        q = learner.q(torch.as_tensor(obs[None]))
        assert q.shape == (1, REARRANGE_LAYOUT.num_actions) and bool((q[torch.isfinite(q)] <= 0).all())
        assert int(torch.isfinite(q).sum()) == 2 * n + places + 1  # the scene's vocabulary, the rest absent (-inf)
        table = _table(env)
        assert len(table) == 2 * n + places + 1 and bool(torch.isfinite(q[0, table]).all())
        ep, _ = play_episode(env, learner.q, 0, cfg, rng, budget=6)
        assert ep.states.shape == (len(ep.actions) + 1, REARRANGE_LAYOUT.state_dim) and len(ep.true) == len(ep.states)
        assert set(ep.actions.tolist()) <= set(table.tolist())  # stored in the padded layout
        batch = scene_transitions(ep, cfg.gamma, cfg.her_future, rng)
        assert batch.states.shape[1] == REARRANGE_LAYOUT.state_dim and len(batch) >= len(ep.actions)
        assert learner.targets(batch).shape == (len(batch),) and np.isfinite(learner.update(batch))
        env.close()


def test_a_step_reaching_the_goal_ends_and_a_failed_primitive_is_penalised():
    from policies.core.rearrange import RState
    from policies.methods.hac_rearrange import SceneEpisode

    n, p = 3, 4
    states = np.zeros((3, REARRANGE_LAYOUT.state_dim), np.float32)
    held = RState((0,) * n, held=0)  # a cube held: no hindsight goal, only the episode's own transitions
    ep = SceneEpisode(states, np.array([0, 1]), [held] * 3, np.array([False, True]), True, False, n, p)
    batch = scene_transitions(ep, 0.98, 4, np.random.default_rng(0))
    assert batch.rewards.tolist() == pytest.approx([-1.0, -50.0, 0.0])  # the penalty: the lowest value, -1/(1-gamma)
    assert batch.discounts.tolist() == pytest.approx([0.98, 0, 0])
    lost = SceneEpisode(states, np.array([0, 1]), [held] * 3, np.array([True, True]), False, True, n, p)
    assert scene_transitions(lost, 0.98, 4, np.random.default_rng(0)).rewards.tolist() == pytest.approx([-1.0, -50.0])


def test_with_the_action_mask_no_observed_illegal_action_is_chosen_or_bootstrapped():
    cfg = HACConfig(**TINY, action_mask=True, scene_sizes="4")
    learner = HACLearner(cfg)
    rng = np.random.default_rng(0)
    env = _env(4)
    table = _table(env)
    illegal_seen = 0
    for epsilon in (1.0, 0.0):  # exploring, then greedy
        obs, _ = env.reset(seed=2)
        for _ in range(12):
            mask = observed_action_mask(obs)
            illegal_seen += int((~mask).sum())
            action = choose(learner.q, obs, table, epsilon, rng)
            assert mask[action], f"chose observed-illegal action {action}"
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    assert illegal_seen > 0  # the states had illegal actions to avoid
    # the target's max runs over the next state's legal actions only
    unmasked = HACLearner(HACConfig(**TINY, scene_sizes="4"))
    unmasked.target.load_state_dict(learner.target.state_dict())
    next_states = np.stack([env.reset(seed=s)[0] for s in range(8)])
    batch = Transitions(next_states, np.zeros(8, np.int64), -np.ones(8, np.float32), next_states,
                        np.full(8, 0.98, np.float32))
    with torch.no_grad():
        raw = unmasked.target(torch.as_tensor(next_states))
    legal = torch.zeros_like(raw, dtype=torch.bool)
    for i, s in enumerate(next_states):
        legal[i, torch.as_tensor(table)] = torch.as_tensor(observed_action_mask(s))
    assert bool((~legal & torch.isfinite(raw)).any())  # some scene actions are masked
    expected = (-1 + 0.98 * raw.masked_fill(~legal, -torch.inf).max(1).values).clamp(learner.lowest_value, 0)
    assert torch.allclose(learner.targets(batch), expected)
    env.close()


def test_a_saved_checkpoint_acts_as_the_trained_critic_did(tmp_path):
    from policies.methods import load_policy
    from policies.methods.checkpoint import read_weights_only

    cfg = HACConfig(**TINY, scene_sizes="3,6")
    learner = HACLearner(cfg)
    rng = np.random.default_rng(1)
    for n in (3, 6):  # a few updates, so the weights are not the initial ones
        env = _env(n)
        ep, _ = play_episode(env, learner.q, n, cfg, rng, budget=8)
        for _ in range(5):
            learner.update(scene_transitions(ep, cfg.gamma, cfg.her_future, rng))
        env.close()
    save_hac_checkpoint(str(tmp_path), learner, "online", None, {})
    assert read_weights_only(str(tmp_path / "ckpt.pt"))["kind"] == "hac_online"
    policy = load_policy(str(tmp_path / "ckpt.pt"))
    for n in (3, 6):
        env = _env(n)
        table = _table(env)
        obs, _ = env.reset(seed=5)
        policy.reset()
        for _ in range(6):
            action = policy.act(obs)
            assert action == choose(learner.q, obs, table, 0.0, rng)
            obs, *_ = env.step(action)
        env.close()


def test_the_training_curve_counts_each_window_of_macro_steps():
    ends = [{"step": 3, "success": True, "length": 3}, {"step": 39, "success": False, "length": 6},
            {"step": 40, "success": True, "length": 1}]
    curve = training_curve(ends, 40, [(2, 1.0), (39, 2.0), (40, 4.0)])
    assert [p["step"] for p in curve] == list(range(2, 41, 2)) and sum(p["episodes"] for p in curve) == 3
    assert curve[1] == {"step": 4, "episodes": 1, "success_rate": 1.0, "mean_macro_steps": 3.0, "loss": None}
    assert curve[-1] == {"step": 40, "episodes": 2, "success_rate": 0.5, "mean_macro_steps": 3.5, "loss": 3.0}
    assert len(training_curve(ends, 5, [])) == 5  # a budget under 20 steps: a window per step


def test_object_only_settings_are_refused_where_they_do_not_apply():
    with pytest.raises(ValueError, match="--n-step, --actors"):
        HACConfig(network="objects", n_step=3, actors=2)
    with pytest.raises(ValueError, match="scene_sizes"):
        HACConfig(network="objects", scene_sizes="three")
    with pytest.raises(ValueError, match="--action-mask"):
        HACConfig(action_mask=True)  # an option of the object model, not of the MLP
    from policies.methods.hac_rearrange import train_online

    with pytest.raises(ValueError, match="reads no dataset"):
        train_online(HACConfig(network="objects"), "unused", "some.h5", backend="symbolic", progress=False)


def _random_success(n: int, episodes: int) -> float:
    env, rng, wins = _env(n), np.random.default_rng(0), 0
    for e in range(episodes):
        env.reset(seed=9000 + e)
        terminated = truncated = False
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        wins += bool(info["success"])
    env.close()
    return wins / episodes


def _near_goal_wins(act, episodes: int = 60, left: int = 1, steps: int = 1) -> int:
    """Successes of ``act(obs) -> scene action`` from N = 3 scenes (seeds 7000..) played by the expert
    until ``left`` macro steps of their optimal plan remain, within ``steps`` macro steps."""
    from policies.core.rearrange_expert import RearrangeExpert

    env, wins = _env(3), 0
    for seed in range(7000, 7000 + episodes):
        obs, info = env.reset(seed=seed)
        expert = RearrangeExpert()
        expert.reset()
        for _ in range(info["optimal_plan_length"] - left):
            obs, *_ = env.step(expert.act(obs))
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(act(obs))
            if terminated or truncated:
                break
        wins += bool(info["success"])
    env.close()
    return wins


def test_a_short_symbolic_run_learns_to_finish_n3_scenes_better_than_random(tmp_path, capsys):
    """``dthrl train --method hac_online --network objects``: 300 macro steps at N = 3 (seconds, the
    action mask on). From 60 scenes one optimal step short of their goal, the greedy critic then
    takes the finishing step more often than uniform random play and than the same critic untrained
    (the mask alone: 7 of 60). When written, training seeds 0-2 finished 15, 31 and 39 of 60; from
    three steps short (within 6 steps) 10, 0 and 2, where a 3000-step run (docs/baselines.md's probe
    settings at N = 3) finished 18 of 30: a short run learns the last step first. Its checkpoint
    evaluates like any other (``evaluate_checkpoint``, at N = 4)."""
    import json

    from policies.cli import main
    from policies.evaluation.runner import evaluate_checkpoint
    from policies.methods import load_policy

    out = tmp_path / "hac_obj"
    assert main(["train", "--method", "hac_online", "--network", "objects", "--backend", "symbolic", "--scene-sizes",
                 "3", "--env-steps", "300", "--learning-starts", "64", "--updates-per-step", "1", "--action-mask",
                 "--embed-dim", "16", "--set-layers", "1", "--heads", "2", "--batch-size", "32",
                 "--out", str(out), "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["env_steps"] == 300 and summary["updates"] > 200 and len(summary["train_curve"]) == 20
    trained = load_policy(str(out / "ckpt.pt"))
    untrained = HACLearner(HACConfig(**TINY, action_mask=True, scene_sizes="3"))
    save_hac_checkpoint(str(tmp_path / "untrained"), untrained, "online", None, {})
    untrained = load_policy(str(tmp_path / "untrained" / "ckpt.pt"))
    rng = np.random.default_rng(0)
    wins = {"trained": _near_goal_wins(trained.act), "untrained": _near_goal_wins(untrained.act),
            "random": _near_goal_wins(lambda obs: int(rng.integers(11)))}  # 2 N + P + 1 = 11 actions at N = 3
    assert wins["trained"] >= max(wins["random"], wins["untrained"]) + 5, wins
    report = evaluate_checkpoint(str(out / "ckpt.pt"), "rearrange", "symbolic", episodes=2, seeds=1, base_seed=3,
                                 progress=False, controller_kwargs={"num_cubes": 4})
    assert report.episodes == 2


def test_an_interrupted_run_resumed_ends_as_if_never_stopped(tmp_path, monkeypatch):
    """With a snapshot at every episode's end, a crash in the third episode's transitions and
    ``resume=True`` give the same critic, counters and training curve as one uninterrupted run."""
    import policies.methods.hac as hac
    import policies.methods.hac_rearrange as hr
    from policies.methods.checkpoint import load_checkpoint

    monkeypatch.setattr(hr, "SNAPSHOT_SECONDS", 0.0)
    cfg = HACConfig(**TINY, action_mask=True, scene_sizes="3,4", env_steps=70, learning_starts=20,
                    updates_per_step=1)
    whole = hr.train_rearrange_online(cfg, str(tmp_path / "whole"), backend="symbolic", progress=False)
    real, calls = hr.scene_transitions, []

    def crashing(*args):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(hr, "scene_transitions", crashing)
    with pytest.raises(KeyboardInterrupt):
        hr.train_rearrange_online(cfg, str(tmp_path / "cut"), backend="symbolic", progress=False)
    assert (tmp_path / "cut" / hac.SNAPSHOT_NAME).exists() and not (tmp_path / "cut" / "ckpt.pt").exists()
    monkeypatch.setattr(hr, "scene_transitions", real)
    resumed = hr.train_rearrange_online(cfg, str(tmp_path / "cut"), backend="symbolic", progress=False, resume=True)
    assert not (tmp_path / "cut" / hac.SNAPSHOT_NAME).exists()
    for key in ("env_steps", "control_steps", "episodes", "updates", "transitions", "train_curve", "final_loss"):
        assert resumed[key] == whole[key], key
    a, b = load_checkpoint(str(tmp_path / "whole" / "ckpt.pt")), load_checkpoint(str(tmp_path / "cut" / "ckpt.pt"))
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_the_replay_ring_holds_memory_for_what_it_holds_and_old_snapshots_still_resume(tmp_path):
    """A 200 000-transition ring with 10 rearrangement transitions in it holds at most 1024 rows
    (629 floats each, twice); and a snapshot written before the set-encoder settings existed
    resumes into a default (MLP) run instead of being refused as another configuration."""
    from dataclasses import asdict

    from policies.methods.checkpoint import read_weights_only, save_checkpoint
    from policies.methods.hac import NEWER_SETTINGS, ReplayBuffer, restore_snapshot, save_snapshot

    ring = ReplayBuffer(200_000)
    states = np.zeros((10, REARRANGE_LAYOUT.state_dim), np.float32)
    ring.add(Transitions(states, np.arange(10), -np.ones(10, np.float32), states, np.zeros(10, np.float32)))
    assert len(ring) == 10 and len(ring._data) <= 1024 and ring.sample(np.random.default_rng(0), 5).states.shape[1] == 629
    learner = HACLearner(HACConfig(hidden=16))
    path = str(tmp_path / "resume.pt")
    save_snapshot(path, learner, ring, np.random.default_rng(0), {"steps": 3}, [])
    snap = read_weights_only(path)
    snap["config"] = {k: v for k, v in snap["config"].items() if k not in NEWER_SETTINGS}  # as written before them
    save_checkpoint(path, snap)
    counters, _ = restore_snapshot(path, HACLearner(HACConfig(hidden=16)), ReplayBuffer(200_000), np.random.default_rng(1))
    assert counters == {"steps": 3}
    with pytest.raises(ValueError, match="another configuration"):
        restore_snapshot(path, HACLearner(HACConfig(**{**asdict(HACConfig(hidden=16)), "lr": 0.1})), ReplayBuffer(200_000),
                 np.random.default_rng(1))
