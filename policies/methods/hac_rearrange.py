"""HAC online in the rearrangement family (``hac_online --network objects``): the long-horizon
study's online contender, trained by acting in the simulator on the camera state.

The critic is the object model's set encoder and pointer head, memoryless and bounded
(``set_steps``: ``Q = -softplus(logit)`` <= 0, the network of ``bc`` / ``cql --network objects``
and of MTGC-DT's ``--no-history`` twin), over the padded action layout, so one critic serves every
N: the scene's 2 N + P + 1 macro-actions are read out of it (``TokenLayout.padded_table``), absent
objects -inf. Episodes cycle through ``scene_sizes`` (``DTHRL-Rearrange-v0``, its default camera
state), simulator seeds ``SEED_BASE`` + episode.

What HAC contributes, in this family (transitions: :func:`scene_transitions`):

- **rewards and bounds**: -1 per macro step, 0 on the step that reaches the goal (which ends the
  episode); the step limit cuts, so its last step bootstraps. Targets lie in [-1 / (1 - gamma), 0]
  (``HACLearner.lowest_value``); the penalty is that bound, -1 / (1 - gamma) (-50 at gamma 0.98),
  the value of never reaching the goal, where HAC's is -H, its critic's bound. It must be the
  lowest value: a penalty above the values of hopeless states (with -H, H = 6 N, they fall to -50
  while the penalty stays at -18 for N = 3) makes a refused action look better than a legal move,
  and the greedy critic repeats it (what a first probe did). A step that loses a cube for good
  (``info["fail"]``) ends the episode with the penalty;
- **subgoal testing**: a macro-action whose primitive reports failure (refused in the state, a
  missed grasp, a slip) also gives the penalty transition ``(s, a, penalty, s', discount 0)``;
- **hindsight goals** (HER, "future"): each step also stored with up to ``her_future`` structures
  achieved later in its episode (``sequences.achieved_structure`` of a later true state with nothing
  held), written into both camera states' goal fields (``with_goal_supports``), reward 0 where that
  goal holds after the step. The true state is read only for this relabelling, as the offline
  contenders' hindsight relabelling reads the true states their datasets record; the critic and the
  actor read the camera's estimate.

Not here, because they need a model of the task the other contenders do not get: HAC's hindsight
*action* transitions (which macro-action did what happened: the symbolic transition model) and the
detour reward (a distance). ``n_step`` > 1, ``demos``, ``actors`` > 1, the learning-curve hook
(``eval_every``) and the settings of the MLP critic's variants (``critic``, ``her_goals``,
``value_floor``: the penalty at the bound needs no floor) are refused with ``--network objects``.
Instead of a curve hook every run records its training curve (:data:`CURVE_POINTS` windows of its
macro steps: episodes ended, their success rate and length, the loss).

``action_mask`` (``set_steps.OBJECT_OPTIONS``): the model sets -inf on the actions the observation
rules out, so greedy acting, exploration (uniform over the actions left finite) and the target's
max all keep to the observed-legal actions.

    dthrl train --method hac_online --network objects --backend symbolic --env-steps 4000 --out runs/train/hac_obj
    dthrl eval --checkpoint runs/train/hac_obj/ckpt.pt --task rearrange --backend symbolic --num-cubes 8
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from policies.core.rearrange import Codes, get_rearrange_task, goal_reached, parse_scene_sizes
from policies.core.rearrange_observation import with_goal_supports
from policies.core.token_layouts import token_layout
from policies.data.sequences import achieved_structure
from policies.methods.hac import (
    BEFORE_OPTIONS,
    OBJECT_NETWORK,
    SNAPSHOT_NAME,
    SNAPSHOT_SECONDS,
    HACConfig,
    HACLearner,
    hac_policy_from_checkpoint,
    restore_snapshot,
    save_hac_checkpoint,
    save_snapshot,
    train_hac_online,
)
from policies.methods.registry import Method, register
from policies.methods.replay import ReplayBuffer, Transitions
from policies.methods.set_steps import LAYOUT

CURVE_POINTS = 20
"""Windows of the run's macro steps in its training curve (the last 4 are its last 20 %)."""
SEED_BASE = 5_000_000
"""Training episode ``e`` resets its scene with seed ``SEED_BASE + e``: past every evaluation range in use
(the screenings' tuning seeds 500000-500099, where HAC's other online loop starts its training
episodes, ``experiments.settings``' tuning 900000.. and fresh 3000000.. scenes), so no training scene
is a scene it is tuned or tested on."""


@dataclass
class SceneEpisode:
    """One played episode: ``states`` (M+1, 629) float32 the camera's, ``actions`` (M,) int64 in the
    padded layout, ``true`` (M+1) the true symbolic states (``controller.symbolic()``),
    ``primitive_ok`` (M,) bool, ``success`` / ``fail`` (how it ended), ``num_cubes`` / ``num_places``."""

    states: np.ndarray
    actions: np.ndarray
    true: list
    primitive_ok: np.ndarray
    success: bool
    fail: bool
    num_cubes: int
    num_places: int


def scene_transitions(ep: SceneEpisode, gamma: float, her_future: int, rng: np.random.Generator):
    """HAC's transitions of one played episode (module docstring), as ``hac.Transitions`` (states
    (K, 629), padded actions)."""

    m, penalty = len(ep.actions), -1.0 / (1.0 - gamma)
    codes = Codes(ep.num_cubes, ep.num_places)
    achieved = [None if sym.held >= 0 else achieved_structure(sym.supports, codes) for sym in ep.true]
    achieved = [g if g is not None and any(c != codes.any for c in g) else None for g in achieved]
    rows: list[tuple] = []
    for t in range(m):
        s, a, s2 = ep.states[t], int(ep.actions[t]), ep.states[t + 1]
        last = t == m - 1
        if last and ep.success:
            rows.append((s, a, 0.0, s2, 0.0))
        elif last and ep.fail:
            rows.append((s, a, penalty, s2, 0.0))
        else:
            rows.append((s, a, -1.0, s2, gamma))
        if not ep.primitive_ok[t]:  # the subgoal test failed
            rows.append((s, a, penalty, s2, 0.0))
        future = [g for g in achieved[t + 1:] if g is not None]
        for j in rng.choice(len(future), size=min(her_future, len(future)), replace=False) if future else []:
            goal = future[int(j)]
            reached = goal_reached(ep.true[t + 1], goal, codes)
            reward, discount = (0.0, 0.0) if reached else ((penalty, 0.0) if last and ep.fail else (-1.0, gamma))
            rows.append((with_goal_supports(s, goal), a, reward, with_goal_supports(s2, goal), discount))
    s, a, r, s2, d = zip(*rows)
    return Transitions(np.stack(s).astype(np.float32), np.array(a, np.int64), np.array(r, np.float32),
                       np.stack(s2).astype(np.float32), np.array(d, np.float32))


def scene_set_tokens(sizes: tuple[int, ...]) -> int:
    """The set encoder's token count for the largest scene of ``sizes``: header, cubes, places."""
    return 1 + max(n + get_rearrange_task(n).num_places for n in sizes)


def choose(q: torch.nn.Module, obs: np.ndarray, table: np.ndarray, epsilon: float, rng: np.random.Generator) -> int:
    """The scene's macro-action for ``obs``: with probability ``epsilon`` uniform over the scene's
    actions the critic leaves finite, else the critic's argmax (``table``: scene index -> padded)."""
    explore = rng.random() < epsilon
    with torch.no_grad():
        scores = q(torch.as_tensor(obs[None], dtype=torch.float32))[0][torch.as_tensor(table)]
    if explore:
        allowed = np.flatnonzero(torch.isfinite(scores).numpy())
        return int(rng.choice(allowed)) if len(allowed) else int(rng.integers(len(table)))
    return int(scores.argmax())


def play_episode(env, q, episode: int, cfg, rng: np.random.Generator, learn=None, budget: int = 1 << 30):
    """Episode ``episode`` in ``env`` (seed ``SEED_BASE + episode``), epsilon-greedy in ``q``; after
    each macro step ``learn()`` (the updates); at most ``budget`` macro steps. (SceneEpisode, control
    steps)."""
    task = env.unwrapped.task
    controller = env.unwrapped.controller
    table = token_layout(LAYOUT).padded_table(task.num_cubes, task.num_places)
    obs, _ = env.reset(seed=SEED_BASE + episode)
    states, true, actions, ok, control = [obs], [controller.symbolic()], [], [], 0
    terminated = truncated = False
    info: dict = {}
    while not (terminated or truncated) and len(actions) < budget:
        action = choose(q, obs, table, cfg.epsilon, rng)
        obs, _, terminated, truncated, info = env.step(action)
        states.append(obs)
        true.append(controller.symbolic())
        actions.append(int(table[action]))
        ok.append(bool(info["primitive_success"]))
        control += int(info["duration"])
        if learn is not None:
            learn()
    ep = SceneEpisode(np.stack(states).astype(np.float32), np.array(actions, np.int64), true, np.array(ok, bool),
                      bool(info.get("success", False)), bool(info.get("fail", False)), task.num_cubes, task.num_places)
    return ep, control


def training_curve(ends: list[dict], env_steps: int, losses: list[tuple[int, float]]) -> list[dict]:
    """:data:`CURVE_POINTS` equal windows of the run's macro steps: per window its last step, the episodes
    that ended in it, their success rate and mean macro steps, and the mean loss of its updates
    (``ends``: {"step", "success", "length"} per episode; ``losses``: (step, loss) per macro step)."""
    points = max(1, min(CURVE_POINTS, env_steps))  # a budget under CURVE_POINTS steps: a window per step
    edges = np.floor(np.linspace(0, env_steps, points + 1)).astype(int)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        done = [e for e in ends if lo < e["step"] <= hi]
        window_losses = [v for s, v in losses if lo < s <= hi]
        out.append({"step": int(hi), "episodes": len(done),
                    "success_rate": float(np.mean([e["success"] for e in done])) if done else None,
                    "mean_macro_steps": float(np.mean([e["length"] for e in done])) if done else None,
                    "loss": float(np.mean(window_losses)) if window_losses else None})
    return out


def train_rearrange_online(cfg, out: str, *, resume: bool = False, progress: bool = True,
                           backend: str = "maniskill") -> dict:
    """HAC online with the set-encoder critic (module docstring): ``cfg.env_steps`` macro steps in
    ``backend``, episodes cycling through ``cfg.scene_sizes``, ``cfg.updates_per_step`` updates per
    macro step once the buffer holds ``cfg.learning_starts`` transitions. Writes ``out/ckpt.pt``;
    with ``resume``, continues from ``out/resume.pt`` (HAC online's snapshot) as if never stopped.
    Returns the summary, with ``train_curve`` (:func:`training_curve`) and the seconds spent acting
    (resets, simulator steps, the actor's forward passes) and updating, wall (``*_seconds``) and CPU
    of the process (``*_cpu_seconds``, every thread)."""
    import gymnasium as gym
    from tqdm import tqdm


    sizes = parse_scene_sizes(cfg.scene_sizes)
    os.makedirs(out, exist_ok=True)
    snapshot_path = os.path.join(out, SNAPSHOT_NAME)
    rng = np.random.default_rng(cfg.seed)
    buffer = ReplayBuffer(cfg.buffer_size)
    learner = HACLearner(cfg)
    learner.q.set_tokens = learner.target.set_tokens = scene_set_tokens(sizes)
    counters = {"steps": 0, "control": 0, "episodes": 0, "successes": 0, "loss": float("nan"), "seconds": 0.0,
                "act_seconds": 0.0, "update_seconds": 0.0, "act_cpu_seconds": 0.0, "update_cpu_seconds": 0.0,
                "ends": [], "losses": []}
    if resume and os.path.exists(snapshot_path):
        restored, _ = restore_snapshot(snapshot_path, learner, buffer, rng)
        counters.update(restored)
    envs = [gym.make("DTHRL-Rearrange-v0", backend=backend, num_cubes=n, disable_env_checker=True) for n in sizes]
    start = last_snapshot = time.perf_counter()
    bar = tqdm(total=cfg.env_steps, initial=counters["steps"], desc="train hac (online, objects)", unit="step",
               disable=not progress)
    c = counters

    def learn() -> None:
        c["steps"] += 1
        bar.update()
        if len(buffer) < cfg.learning_starts:
            return
        t0, cpu0 = time.perf_counter(), time.process_time()
        for _ in range(cfg.updates_per_step):
            c["loss"] = learner.update(buffer.sample(rng, cfg.batch_size))
        c["update_seconds"] += time.perf_counter() - t0
        c["update_cpu_seconds"] += time.process_time() - cpu0
        c["losses"].append((c["steps"], c["loss"]))

    try:
        while c["steps"] < cfg.env_steps:
            t0, cpu0, updates_before = time.perf_counter(), time.process_time(), dict(c)
            env = envs[c["episodes"] % len(envs)]
            ep, control = play_episode(env, learner.q, c["episodes"], cfg, rng, learn, cfg.env_steps - c["steps"])
            c["act_seconds"] += time.perf_counter() - t0 - (c["update_seconds"] - updates_before["update_seconds"])
            c["act_cpu_seconds"] += (time.process_time() - cpu0
                                     - (c["update_cpu_seconds"] - updates_before["update_cpu_seconds"]))
            c["episodes"] += 1
            c["control"] += control
            c["successes"] += int(ep.success)
            c["ends"].append({"step": c["steps"], "success": ep.success, "length": len(ep.actions)})
            if len(ep.actions):
                buffer.add(scene_transitions(ep, cfg.gamma, cfg.her_future, rng))
            now = time.perf_counter()
            if c["steps"] < cfg.env_steps and now - last_snapshot >= SNAPSHOT_SECONDS:
                save_snapshot(snapshot_path, learner, buffer, rng, {**c, "seconds": c["seconds"] + now - start}, [])
                last_snapshot = time.perf_counter()
            bar.set_postfix(episodes=c["episodes"], success=f"{c['successes'] / c['episodes']:.0%}",
                            loss=f"{c['loss']:.3f}", refresh=False)
    finally:
        bar.close()
        for env in envs:
            env.close()
    seconds = c["seconds"] + time.perf_counter() - start
    summary = {"env_steps": c["steps"], "control_steps": c["control"], "episodes": c["episodes"],
               "train_success_rate": c["successes"] / max(1, c["episodes"]), "backend": backend,
               "scene_sizes": list(sizes), "transitions": len(buffer),
               "act_seconds": c["act_seconds"], "update_seconds": c["update_seconds"],
               "act_cpu_seconds": c["act_cpu_seconds"], "update_cpu_seconds": c["update_cpu_seconds"],
               "train_curve": training_curve(c["ends"], cfg.env_steps, c["losses"])}
    save_hac_checkpoint(out, learner, "online", None, summary)
    if os.path.exists(snapshot_path):  # finished: the checkpoint is the result
        os.remove(snapshot_path)
    return {"out": out, "mode": "online", "steps": learner.updates, "updates": learner.updates, "final_loss": c["loss"],
            "seconds": seconds, "curve_seconds": 0.0, "history": [], **summary}


def train_online(cfg: HACConfig, out: str, dataset: Optional[str] = None, *, resume: bool = False,
                 progress: bool = True, evaluate_fn=None, backend: str = "maniskill") -> dict:
    """``hac_online``'s training: with ``--network objects`` this module's loop
    (:func:`train_rearrange_online`), else ``hac.train_hac_online`` (the stacking tasks' MLP critic)."""
    if cfg.network != OBJECT_NETWORK:
        return train_hac_online(cfg, out, dataset, resume=resume, progress=progress, evaluate_fn=evaluate_fn,
                                backend=backend)
    if dataset is not None:
        raise ValueError(f"--dataset: HAC online with --network {OBJECT_NETWORK} reads no dataset (no demos, no "
                         "data distance there)")
    return train_rearrange_online(cfg, out, resume=resume, progress=progress, backend=backend)


def describe_online(cfg: dict) -> str:
    return (f"{cfg['env_steps']} env macro steps, lr {cfg['lr']:g}, "
            + (f"set encoder, {cfg['scene_sizes']} cubes, " if cfg.get("network") == OBJECT_NETWORK else "")
            + f"epsilon {cfg['epsilon']}, {cfg.get('updates_per_step', 2)} updates per step"
            + (", the dataset in its buffer" if cfg.get("demos") else ""))


ONLINE = register(Method("hac_online", "HAC online", HACConfig, train=train_online,
                         load_policy=hac_policy_from_checkpoint, needs_dataset=False, legacy=BEFORE_OPTIONS,
                         describe_config=describe_online))
