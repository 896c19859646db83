"""Hierarchical Actor-Critic (HAC; Levy et al., 2019) with our primitive library as its lower level.

HAC's top level here chooses among the 10 macro-actions (the primitives are the lower level, the
same ones MTGC-DT uses), goal-conditioned on the desired objective state in the state's goal
block. With a discrete action set the actor is greedy in the critic. What HAC contributes is
kept, adapted to primitives:

- **Rewards and bounds**: -1 per macro step, 0 on the step that reaches the goal (which ends the
  episode); the critic is bounded above by 0 (``Q = -softplus(z)``), its targets clipped to
  [-H, 0], H = ``HORIZON``, and a bootstrapped value never below ``legal_floor`` (``value_floor``),
  so a legal step is always worth more than the failed-test penalty -H.
- **Hindsight action transitions**: HAC replaces a proposed subgoal by the one the lower level
  actually reached. A macro-action whose primitive did something other than intended (e.g.
  ``place_on(blue)`` that left the cube on the table) is relabelled as the macro-action whose
  intended effect matches what happened (``put_down``), when one exists.
- **Hindsight goal transitions** (HER, "future" strategy): each transition is also stored with
  goals achieved later in its episode (every cube's support, nothing held), reward 0 where that
  goal holds after the step.
- **Subgoal testing**: HAC penalises a tested subgoal the lower level misses with reward -H and
  no bootstrapping. Our primitives are deterministic scripted controllers, so every macro-action
  is a test: one that fails (inapplicable in the state, or its primitive did not achieve its
  intended effect) gives the penalty transition ``(s, a, -H, s', discount 0)``.

Two ways to train it, reported separately:

- **online** (``train_hac_online``): epsilon-greedy episodes in the simulator, alternating tasks,
  a replay buffer, ``env_steps`` macro steps in all (the environment-step budget the results
  report, with the control steps it took);
- **offline** (``train_hac_offline``): the same transitions built from the very dataset MTGC-DT
  trains on, no simulator.

``network="objects"`` (online only): the rearrangement family, any N, with the object model's set
encoder as the critic (``set_steps.ObjectNetworkConfig``'s settings, as BC's and CQL's); its loop
and transitions are ``policies.methods.hac_rearrange``'s. The learner, the replay buffer, the
snapshot and the checkpoint are the ones here.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.core import geometry as g
from policies.core.macro_actions import NUM_MACRO_ACTIONS, VOCABULARY
from policies.core.rearrange import parse_scene_sizes
from policies.core.state import STATE_SLICES
from policies.core.tasks import (
    TASK_NAMES,
    SymbolicState,
    get_task,
    inapplicable_reason,
    symbolic_goal_reached,
    symbolic_state,
    symbolic_transition,
)
from policies.data.dataset import load_dataset
from policies.data.sequences import PEL_DISTANCES, achieved_goal, detours, step_distances, with_goal
from policies.methods.checkpoint import file_sha256, make_checkpoint, save_checkpoint
from policies.methods.curve import LearningCurve
from policies.methods.registry import Method, register, setting
from policies.methods.replay import ReplayBuffer, Transitions
from policies.methods.set_steps import NETWORK as OBJECT_NETWORK
from policies.methods.set_steps import (
    ObjectNetworkConfig,
    PerStepScores,
    build_network,
    check_object_options,
    policy_from_weights,
)
from policies.models.mlp import state_mlp
from policies.models.policy import GreedyStatePolicy, ObjectDTPolicy

HORIZON = 20
CRITICS = ("softplus", "sigmoid")
"""H: the critic's bound and the subgoal-testing penalty (the longer task's macro-step limit)."""


NETWORKS = ("mlp", OBJECT_NETWORK)


def check_object_config(cfg) -> None:
    """ValueError for the HAC settings that do not apply with ``--network objects`` (module docstring)."""
    parse_scene_sizes(cfg.scene_sizes)
    refused = {"--n-step": cfg.n_step != 1, "--demos": cfg.demos, "--actors": cfg.actors != 1,
               "--eval-every": cfg.eval_every != 0, "--reward detour": cfg.reward != "sparse",
               "--critic sigmoid": cfg.critic != "softplus", "--her-goals full": cfg.her_goals != "task",
               "--value-floor horizon": cfg.value_floor != "legal"}
    used = [flag for flag, on in refused.items() if on]
    if used:
        raise ValueError(f"{', '.join(used)}: not with --network objects (HAC online in the rearrangement family: "
                         "one-step targets, one actor, its own training curve, the sparse reward)")


@dataclass
class HACConfig(ObjectNetworkConfig):
    """Hyperparameters of a HAC run (stored in its checkpoint)."""

    network: str = setting("mlp", "the critic: mlp (the 66-float state of stacking and sorting) or objects (the "
                           "object model's set encoder, memoryless, bounded: online in the rearrangement family, "
                           "any N; policies.methods.hac_rearrange)", choices=NETWORKS)
    scene_sizes: str = setting("3-6", "objects: the cube counts the training episodes cycle through (A-B or A,B,..)")
    hidden: int = setting(256, check="positive")
    layers: int = setting(2, check="positive")
    normalized: bool = setting(True, "the critic reads lengths in cube edges, LayerNorm in every layer")
    lr: float = 1e-3
    gamma: float = setting(0.98, check="fraction")
    batch_size: int = 256
    target_tau: float = 0.05
    her_future: int = 4
    """Hindsight goals per transition (achieved later in the same episode)."""
    n_step: int = setting(1, "n-step returns: a transition's target sums the next n rewards under its goal, then "
                          "bootstraps (1: HAC's one-step target)", check="positive")
    her_goals: str = setting("task", "hindsight goals: task (what was achieved, in the task's goal space: sorting "
                             "names only the cubes in a container, the rest 'any', as its real goals do); full "
                             "(every cube's support, the first version)", choices=("task", "full"))
    updates: int = setting(5000, "offline: gradient updates", check="positive")
    """Gradient updates (offline), or the cap on them (online: ``updates_per_step`` per macro step)."""
    eval_every: int = setting(0, "a learning-curve point every this many updates (offline) or macro steps (online); 0: none")
    # online only
    env_steps: int = setting(8000, "online: macro steps in the simulator", check="positive")
    epsilon: float = setting(0.2, "online: exploration rate", check="fraction")
    learning_starts: int = 200
    updates_per_step: int = 2
    buffer_size: int = 200_000
    reward: str = setting("sparse", "sparse: -1 per macro step (HAC's); detour: minus the step's detour, the signal "
                          "MTGC-DT's PEL weighs (the oracle-equal variant)", choices=("sparse", "detour"))
    pel_distance: str = setting("oracle", "reward detour: its distance, oracle (planner) or data (the --dataset's "
                                "transitions)", choices=PEL_DISTANCES)
    demos: bool = setting(False, "online: the --dataset's transitions in the replay buffer from the start")
    actors: int = setting(1, "online: processes acting in the simulator; above 1, experience comes in rounds of one "
                          "episode per actor with the critic of the round's start, then the round's updates (a change "
                          "to HAC's interleaved loop, made to use the cores; 1: the original loop)", check="positive")
    value_floor: str = setting("legal", "legal: bootstrapped values clipped below at -(1 - gamma^H) / (1 - gamma), "
                               "the value of H more legal steps, so a legal action's target stays above the "
                               "failed-test penalty -H; horizon: at -H (the first version: a state believed "
                               "hopeless bootstraps to -H, the penalty's value, and stays there)",
                               choices=("legal", "horizon"))
    critic: str = setting("softplus", "softplus: Q = -softplus(output) <= 0, targets clipped to [-H, 0]; sigmoid: "
                          "Q = -H sigmoid(output), HAC's two-sided bound (its gradient vanishes at -H: the critic "
                          "collapsed there; kept to read old checkpoints)", choices=CRITICS)
    seed: int = 0

    def __post_init__(self):
        check_object_options(self)
        if self.network == OBJECT_NETWORK:
            check_object_config(self)

    @property
    def needs_distance(self) -> bool:
        return self.reward == "detour"


def _goal_of(state: np.ndarray) -> tuple[int, ...]:
    return tuple(int(c) for c in state[STATE_SLICES["goal"]].reshape(g.NUM_CUBES, -1).argmax(1))


def hindsight_action(task_name: str, before: SymbolicState, action: int, after: SymbolicState) -> Optional[int]:
    """The macro-action whose intended effect is what happened (``before`` -> ``after``): the action
    itself if it did what it should, another one if that matches, None if none does (nothing
    happened, or a cube fell)."""
    task = get_task(task_name)
    candidates = [action] + [b.index for b in VOCABULARY if b.index != action]
    for b in candidates:
        macro = VOCABULARY[b]
        if inapplicable_reason(task, before, macro) is None and symbolic_transition(before, macro) == after:
            return b
    return None


def hindsight_goal(task_name: str, sym: SymbolicState, kind: str = "task") -> Optional[tuple[int, ...]]:
    """The goal that ``sym`` achieves, for HER; None where it is not a goal (a cube held; with
    ``kind="task"``, a sorting state with no cube in a container, whose goal would be all 'any').
    ``task`` keeps HER's goals in the task's goal space: a sorting goal names only cubes in a
    container, so its hindsight goals do too (with ``full`` the critic saw the 'any' entries of
    real sorting goals on 1 transition in 5 and reached 35 %)."""
    if sym.held >= 0:
        return None
    goal = achieved_goal(sym)
    if kind == "full" or not get_task(task_name).has_containers:
        return goal
    goal = tuple(c if g.SUPPORT_IN_SLOT <= c < g.SUPPORT_ANY else g.SUPPORT_ANY for c in goal)
    return None if all(c == g.SUPPORT_ANY for c in goal) else goal


def episode_transitions(states: np.ndarray, actions: np.ndarray, cfg: HACConfig, rng: np.random.Generator,
                        distance=None) -> Transitions:
    """HAC's transitions of one episode: (M+1, STATE_DIM) ``states`` around (M,) ``actions``
    (see the module docstring for the three kinds). With ``cfg.reward == "detour"`` a step's
    reward is minus its detour under ``distance`` (``policies.data.sequences``) instead of -1."""
    if cfg.needs_distance and distance is None:
        raise ValueError("the detour reward needs a distance (policies.data.sequences.step_distances)")
    task_name = TASK_NAMES[int(states[0, STATE_SLICES["task"]].argmax())]
    syms = [symbolic_state(s) for s in states]
    rows: list[tuple[np.ndarray, int, float, np.ndarray, float]] = []

    def add(t: int, action: int, goal: Optional[tuple[int, ...]]):
        # the n-step return from step t under ``goal`` (1 step: HAC's); it ends where the goal holds
        window = states[t:min(t + cfg.n_step, len(states) - 1) + 1]
        window = window if goal is None else with_goal(window, goal)
        target = _goal_of(window[0])
        ret, discount = 0.0, 1.0
        for k in range(1, len(window)):
            reached = symbolic_goal_reached(syms[t + k], target)
            if cfg.reward == "detour":
                ret -= discount * float(detours(window[k - 1:k + 1], distance)[0])
            elif not reached:
                ret -= discount
            discount = 0.0 if reached else discount * cfg.gamma
            if reached:
                break
        rows.append((window[0], action, ret, window[k], discount))

    goals = [hindsight_goal(task_name, sym, cfg.her_goals) for sym in syms]  # what each state achieves, for HER
    for t, a in enumerate(actions):
        a = int(a)
        done = hindsight_action(task_name, syms[t], a, syms[t + 1])
        if done != a:  # the subgoal test failed: penalise the action as proposed
            rows.append((states[t], a, -float(HORIZON), states[t + 1], 0.0))
        if done is None:
            continue
        add(t, done, None)
        future = [goal for goal in goals[t + 1:] if goal is not None]
        for j in rng.choice(len(future), size=min(cfg.her_future, len(future)), replace=False) if future else []:
            add(t, done, future[int(j)])
    if not rows:
        return Transitions.concat([])
    s, a, r, s2, d = zip(*rows)
    return Transitions(np.stack(s).astype(np.float32), np.array(a, np.int64), np.array(r, np.float32),
                       np.stack(s2).astype(np.float32), np.array(d, np.float32))


def dataset_transitions(episodes, cfg: HACConfig, rng: np.random.Generator, distance=None) -> Transitions:
    """HAC's transitions of every episode of a dataset (its ``episodes()``)."""
    return Transitions.concat([episode_transitions(ep.states, ep.actions, cfg, rng, distance)
                               for ep in episodes if ep.length])


def _distance(cfg: HACConfig, episodes):
    """The reward's distance (None for the sparse reward); ``data`` needs the dataset's ``episodes``."""
    if not cfg.needs_distance:
        return None
    if cfg.pel_distance == "data" and episodes is None:
        raise ValueError("the data distance is built from a dataset's transitions: pass --dataset")
    return step_distances(cfg.pel_distance, episodes)


BEFORE_OPTIONS = {"critic": "sigmoid", "normalized": False, "value_floor": "horizon"}
"""What a checkpoint or run written before these settings existed was trained with."""
NEWER_SETTINGS = ("network", "scene_sizes", "embed_dim", "set_layers", "heads", "reverse_relations", "action_mask",
                  "settled")
"""Settings added with ``--network objects``: a snapshot written before them was trained with their
defaults (the MLP critic), so it still resumes."""


def legal_floor(gamma: float) -> float:
    """The least value of a state from which the episode goes on legally: -1 for each of the
    ``HORIZON`` macro steps, discounted (-16.6 at gamma 0.98); below it lies only the penalty -H."""
    return -(1.0 - gamma ** HORIZON) / (1.0 - gamma)


class QNet(nn.Module):
    """(B, STATE_DIM) goal-conditioned states -> (B, NUM_MACRO_ACTIONS) Q-values <= 0 (minus the
    discounted macro steps to go; the targets lie in [-H, 0])."""

    def __init__(self, cfg: HACConfig):
        super().__init__()
        self.net = state_mlp(cfg.hidden, cfg.layers, normalized=cfg.normalized)
        self.bounded = cfg.critic == "sigmoid"

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        z = self.net(states)
        return -HORIZON * torch.sigmoid(z) if self.bounded else -F.softplus(z)


def build_critic(cfg: HACConfig) -> nn.Module:
    """(B, state width) -> (B, actions) Q-values <= 0: ``QNet`` (mlp), or the object model's set
    encoder and pointer head, memoryless, ``Q = -softplus(logit)`` (objects: ``set_steps``, the
    padded actions, absent and, with ``action_mask``, observed-illegal ones -inf); no dropout (the
    targets read the same network)."""
    if cfg.network == OBJECT_NETWORK:
        return PerStepScores(build_network(cfg.object_model_config(0.0), critic=True))
    return QNet(cfg)


class HACLearner:
    """The critic, its target network and one update rule, for both training modes."""

    def __init__(self, cfg: HACConfig):
        self.cfg = cfg
        torch.manual_seed(cfg.seed)
        self.q = build_critic(cfg)
        self.target = build_critic(cfg)
        self.target.load_state_dict(self.q.state_dict())
        self.optim = torch.optim.Adam(self.q.parameters(), lr=cfg.lr)
        self.updates = 0

    @property
    def objects(self) -> bool:
        return self.cfg.network == OBJECT_NETWORK

    @property
    def lowest_value(self) -> float:
        """The targets' lower bound: -H, or -1 / (1 - gamma) on the set encoder (the rearrangement
        family's scenes have limits of 6 N macro steps, up to 60, beyond H)."""
        return -1.0 / (1.0 - self.cfg.gamma) if self.objects else -float(HORIZON)

    @torch.no_grad()
    def targets(self, batch: Transitions) -> torch.Tensor:
        """(N,) one-step targets ``r + discount * max_a' Q_target(s', a')`` in [``lowest_value``, 0]
        (the max over the scene's actions, with ``action_mask`` its observed-legal ones)."""
        bootstrap = self.target(torch.as_tensor(batch.next_states)).max(1).values
        if self.objects:  # a state with no action left (all -inf) bootstraps to the bound, not to -inf
            bootstrap = bootstrap.clamp(min=self.lowest_value)
        elif self.cfg.value_floor == "legal":
            bootstrap = bootstrap.clamp(min=legal_floor(self.cfg.gamma))
        return (torch.as_tensor(batch.rewards) + torch.as_tensor(batch.discounts) * bootstrap).clamp(self.lowest_value,
                                                                                                    0.0)

    def update(self, batch: Transitions) -> float:
        s, a = torch.as_tensor(batch.states), torch.as_tensor(batch.actions)
        y = self.targets(batch)
        q = self.q(s).gather(1, a[:, None]).squeeze(1)
        if self.objects:  # an action the model masks in s (none are stored; a hindsight goal could) has no value
            keep = torch.isfinite(q)
            q, y = q[keep], y[keep]
        loss = F.mse_loss(q, y)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        with torch.no_grad():
            for p, tp in zip(self.q.parameters(), self.target.parameters()):
                tp.lerp_(p, self.cfg.target_tau)
        self.updates += 1
        return float(loss.detach())


def _sample(buffer: Transitions, rng: np.random.Generator, size: int) -> Transitions:
    return buffer.take(rng.integers(len(buffer), size=size))


def save_hac_checkpoint(out: str, learner: HACLearner, mode: str, dataset_sha256: Optional[str], meta: dict) -> str:
    path = os.path.join(out, "ckpt.pt")
    weights, meta = learner.q.state_dict(), {"updates": learner.updates, **meta}
    if isinstance(learner.q, PerStepScores):  # the object model's own weights and config, as BC and CQL store them
        weights, meta = learner.q.model.state_dict(), {**meta, "model_config": learner.q.model.cfg.to_dict()}
    save_checkpoint(path, make_checkpoint(f"hac_{mode}", asdict(learner.cfg), weights, dataset_sha256, meta=meta))
    return path


def train_hac_offline(cfg: HACConfig, out: str, dataset: Optional[str] = None, *, resume: bool = False,
                      progress: bool = True, evaluate_fn=None, backend: str = "maniskill") -> dict:
    """HAC from the dataset's episodes only (the offline variant); a learning curve every
    ``cfg.eval_every`` updates with ``evaluate_fn``. ``resume`` and ``backend`` are unused."""
    from tqdm import tqdm

    if dataset is None:
        raise ValueError("HAC offline trains on a dataset: pass --dataset")
    if cfg.network == OBJECT_NETWORK:
        raise ValueError(f"--network {OBJECT_NETWORK}: HAC online only (hac_online; offline on the rearrangement "
                         "family's data: cql --network objects)")
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    episodes = load_dataset(dataset).episodes()
    buffer = dataset_transitions(episodes, cfg, rng, _distance(cfg, episodes))
    learner = HACLearner(cfg)
    curve = LearningCurve(evaluate_fn, cfg.eval_every, out)
    start, loss = time.perf_counter(), float("nan")
    for _ in tqdm(range(cfg.updates), desc="train hac (offline)", unit="update", disable=not progress):
        loss = learner.update(_sample(buffer, rng, cfg.batch_size))
        curve.maybe(learner.q, learner.updates, final=learner.updates == cfg.updates)
    seconds = time.perf_counter() - start - curve.seconds
    save_hac_checkpoint(out, learner, "offline", file_sha256(dataset), {"transitions": len(buffer)})
    return {"out": out, "mode": "offline", "steps": learner.updates, "updates": learner.updates, "transitions": len(buffer),
            "final_loss": loss,
            "seconds": seconds, "curve_seconds": curve.seconds,
            "history": curve.history}


SNAPSHOT_NAME = "resume.pt"
SNAPSHOT_SECONDS = 600.0
"""HAC online writes its whole training state (critic, target, optimiser, replay buffer, random
generators, counters, curve) to ``OUT/resume.pt`` at the first episode end after each this many
seconds and after each learning-curve point, so an interrupted run continues exactly (``resume``)."""


def save_snapshot(path: str, learner: HACLearner, buffer: ReplayBuffer, rng: np.random.Generator, counters: dict,
              history: list[dict]) -> None:
    save_checkpoint(path, {"config": asdict(learner.cfg), "q": learner.q.state_dict(),
                           "target": learner.target.state_dict(), "optimizer": learner.optim.state_dict(),
                           "updates": learner.updates, "buffer": buffer.state_dict(),
                           "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                           "counters": dict(counters), "history": list(history)})


def restore_snapshot(path: str, learner: HACLearner, buffer: ReplayBuffer, rng: np.random.Generator) -> tuple[dict, list[dict]]:
    """Load the snapshot at ``path`` into ``learner``, ``buffer`` and ``rng``; (counters, curve)."""
    from policies.methods.checkpoint import read_weights_only

    snap = read_weights_only(path, what="HAC training snapshot")
    newer = {k: v for k, v in asdict(HACConfig()).items() if k in NEWER_SETTINGS}  # a snapshot from before them
    if {**newer, **snap["config"], "eval_every": 0} != {**asdict(learner.cfg), "eval_every": 0}:
        raise ValueError(f"{path} was trained with another configuration; rerun with the same options "
                         "(or without --resume to start over)")
    learner.q.load_state_dict(snap["q"])
    learner.target.load_state_dict(snap["target"])
    learner.optim.load_state_dict(snap["optimizer"])
    learner.updates = int(snap["updates"])
    buffer.load_state_dict(snap["buffer"])
    rng.bit_generator.state = snap["numpy_rng"]
    torch.set_rng_state(snap["torch_rng"])
    return snap["counters"], snap["history"]


_ACTOR: dict = {}


def _init_actor(backend: str, cfg: HACConfig) -> None:
    """An actor process of ``train_hac_online`` (``cfg.actors`` > 1): both tasks' envs and a critic."""
    import gymnasium as gym

    _close_actor()
    _ACTOR.update(envs=[gym.make(get_task(name).gym_id, backend=backend, disable_env_checker=True) for name in TASK_NAMES],
                  q=QNet(cfg), cfg=cfg)


def _actor_episode(job: tuple[dict, int]) -> tuple[np.ndarray, np.ndarray, list[int], bool]:
    """Episode ``episode`` (its task and simulator seed as in the one-actor loop), acting
    epsilon-greedy in the critic weights ``q_state``; exploration draws from a generator of its own
    (training seed, episode), so the round's result does not depend on which actor ran it.
    Returns (states (M+1, STATE_DIM), actions (M,), control steps per macro step, success)."""
    q_state, episode = job
    q, cfg, envs = _ACTOR["q"], _ACTOR["cfg"], _ACTOR["envs"]
    q.load_state_dict(q_state)
    rng = np.random.default_rng([cfg.seed, episode])
    env = envs[episode % len(envs)]
    obs, _ = env.reset(seed=500_000 + episode)
    states, actions, control = [obs], [], []
    while True:
        if rng.random() < cfg.epsilon:
            action = int(rng.integers(NUM_MACRO_ACTIONS))
        else:
            with torch.no_grad():
                action = int(q(torch.as_tensor(obs[None], dtype=torch.float32))[0].argmax())
        obs, _, terminated, truncated, info = env.step(action)
        states.append(obs)
        actions.append(action)
        control.append(int(info["duration"]))
        if terminated or truncated or len(actions) >= cfg.env_steps:
            return np.stack(states), np.array(actions), control, bool(terminated)


def _close_actor() -> None:
    for env in _ACTOR.pop("envs", []):
        env.close()


def train_hac_online(cfg: HACConfig, out: str, dataset: Optional[str] = None, *, resume: bool = False,
                     progress: bool = True, evaluate_fn=None, backend: str = "maniskill") -> dict:
    """HAC trained by acting in ``backend``: ``cfg.env_steps`` macro steps in all, episodes
    alternating between the tasks, simulator seeds 500000 + episode; a learning curve after the
    episode that crosses each ``cfg.eval_every`` macro steps (its point at the steps taken by then).
    ``dataset`` is read only with ``cfg.demos`` (its transitions fill the buffer first) or the data
    distance. With ``resume`` an interrupted run continues from its snapshot (``SNAPSHOT_NAME``)
    exactly as if it had not stopped (the episodes are seeded, the state is whole); without it, or
    with no snapshot, the run starts over. ``cfg.actors`` > 1: episodes in rounds, one per actor
    process (``_actor_episode``), the same records for the same seed and actor count."""
    import gymnasium as gym
    from tqdm import tqdm

    if cfg.network == OBJECT_NETWORK:
        raise ValueError(f"--network {OBJECT_NETWORK}: HAC online in the rearrangement family is "
                         "policies.methods.hac_rearrange.train_online")
    if cfg.demos and dataset is None:
        raise ValueError("demos in the replay buffer: pass --dataset")
    os.makedirs(out, exist_ok=True)
    snapshot_path = os.path.join(out, SNAPSHOT_NAME)
    rng = np.random.default_rng(cfg.seed)
    data = load_dataset(dataset).episodes() if dataset is not None and (cfg.demos or cfg.needs_distance) else None
    distance = _distance(cfg, data)
    buffer = ReplayBuffer(cfg.buffer_size)
    learner = HACLearner(cfg)
    counters = {"steps": 0, "control": 0, "episodes": 0, "successes": 0, "loss": float("nan"), "seconds": 0.0,
                "curve_seconds": 0.0}
    history: list[dict] = []
    if resume and os.path.exists(snapshot_path):
        counters, history = restore_snapshot(snapshot_path, learner, buffer, rng)
    elif cfg.demos:
        buffer.add(dataset_transitions(data, cfg, rng, distance))
    curve = LearningCurve(evaluate_fn, cfg.eval_every, out, history, counters["steps"])
    steps, control, episodes, successes, loss = (counters[k] for k in ("steps", "control", "episodes", "successes", "loss"))
    start = last_snapshot = time.perf_counter()
    bar = tqdm(total=cfg.env_steps, initial=steps, desc="train hac (online)", unit="step", disable=not progress)

    def after_episodes() -> None:
        """A curve point and a snapshot where due, once the buffer holds the last episodes."""
        nonlocal last_snapshot
        took_point = curve.maybe(learner.q, steps, final=steps >= cfg.env_steps)
        now = time.perf_counter()
        if steps < cfg.env_steps and (took_point or now - last_snapshot >= SNAPSHOT_SECONDS):
            seconds = counters["seconds"] + now - start - curve.seconds
            save_snapshot(snapshot_path, learner, buffer, rng,
                      {"steps": steps, "control": control, "episodes": episodes, "successes": successes,
                       "loss": loss, "seconds": seconds, "curve_seconds": counters["curve_seconds"] + curve.seconds},
                      curve.history)
            last_snapshot = time.perf_counter()
        bar.set_postfix(episodes=episodes, success=f"{successes / max(1, episodes):.0%}", loss=f"{loss:.3f}", refresh=False)

    if cfg.actors > 1:
        from policies.core.executor import Executor

        with Executor("local", cfg.actors).rounds(_init_actor, (backend, cfg), _close_actor) as run:
            try:
                while steps < cfg.env_steps:
                    jobs = [(learner.q.state_dict(), episodes + i) for i in range(cfg.actors)]
                    round_steps = 0
                    for ep_states, ep_actions, ep_control, ep_success in run(_actor_episode, jobs):
                        if steps >= cfg.env_steps:
                            break  # the budget ran out within this round: its later episodes are dropped
                        keep = min(len(ep_actions), cfg.env_steps - steps)
                        ep_success = ep_success and keep == len(ep_actions)
                        steps, round_steps, control = steps + keep, round_steps + keep, control + sum(ep_control[:keep])
                        episodes += 1
                        successes += int(ep_success)
                        buffer.add(episode_transitions(ep_states[: keep + 1], ep_actions[:keep], cfg, rng, distance))
                        bar.update(keep)
                    if len(buffer) >= cfg.learning_starts:
                        for _ in range(cfg.updates_per_step * round_steps):
                            loss = learner.update(buffer.sample(rng, cfg.batch_size))
                    after_episodes()
            finally:
                bar.close()
    else:
        envs = [gym.make(get_task(name).gym_id, backend=backend, disable_env_checker=True) for name in TASK_NAMES]
        try:
            while steps < cfg.env_steps:
                env = envs[episodes % len(envs)]
                obs, _ = env.reset(seed=500_000 + episodes)
                states, actions = [obs], []
                while True:
                    if rng.random() < cfg.epsilon:
                        action = int(rng.integers(NUM_MACRO_ACTIONS))
                    else:
                        with torch.no_grad():
                            action = int(learner.q(torch.as_tensor(obs[None], dtype=torch.float32))[0].argmax())
                    obs, _, terminated, truncated, info = env.step(action)
                    states.append(obs)
                    actions.append(action)
                    steps += 1
                    control += info["duration"]
                    bar.update()
                    if len(buffer) >= cfg.learning_starts:
                        for _ in range(cfg.updates_per_step):
                            loss = learner.update(buffer.sample(rng, cfg.batch_size))
                    if terminated or truncated or steps >= cfg.env_steps:
                        break
                episodes += 1
                successes += int(terminated)
                buffer.add(episode_transitions(np.stack(states), np.array(actions), cfg, rng, distance))
                after_episodes()
        finally:
            bar.close()
            for env in envs:
                env.close()
    seconds = counters["seconds"] + time.perf_counter() - start - curve.seconds
    summary = {"env_steps": steps, "control_steps": control, "episodes": episodes, "train_success_rate": successes / max(1, episodes),
               "backend": backend}
    save_hac_checkpoint(out, learner, "online", file_sha256(dataset) if data is not None else None, summary)
    if os.path.exists(snapshot_path):  # finished: the checkpoint is the result, the snapshot only bulk
        os.remove(snapshot_path)
    return {"out": out, "mode": "online", "steps": learner.updates, "updates": learner.updates, "final_loss": loss, "seconds": seconds,
            "curve_seconds": counters["curve_seconds"] + curve.seconds, "history": curve.history, **summary}


def hac_policy_from_checkpoint(ckpt: dict) -> "GreedyStatePolicy | ObjectDTPolicy":
    """Greedy in the critic: ``act(state) = argmax_a Q(state, a)``; the set-encoder critic's through
    the object model's policy (the scene's own vocabulary, any N), as CQL's."""
    if ckpt["config"].get("network") == OBJECT_NETWORK:
        return policy_from_weights(ckpt["meta"]["model_config"], ckpt["model"], critic=True)
    q = QNet(OFFLINE.recorded_config(ckpt["config"]))
    q.load_state_dict(ckpt["model"])
    return GreedyStatePolicy(q)


OFFLINE = register(Method("hac_offline", "HAC offline", HACConfig, train=train_hac_offline,
                          load_policy=hac_policy_from_checkpoint, legacy=BEFORE_OPTIONS,
                          describe_config=lambda cfg: f"{cfg['updates']} updates, lr {cfg['lr']:g}"))
