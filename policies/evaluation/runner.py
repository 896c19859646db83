"""Evaluation of a high-level policy in either simulator (``dthrl eval``).

Metrics per task, over ``seeds`` runs of ``episodes`` episodes each (run k uses simulator seeds
``base + 1000 k + i``), reported as mean ± std across runs:

- ``success_rate``: share of episodes the simulator reports successful.
- ``normalized_return``: the sparse return (1 on success) discounted per macro step,
  ``gamma ** (steps - optimal)`` on success and 0 otherwise, so 1.0 means "succeeded along a
  shortest plan" (gamma = ``RETURN_DISCOUNT``).
- ``mean_macro_steps``: macro-actions per successful episode; ``optimal_ratio``: their mean
  ratio to the episode's optimal plan length.
- ``normalized_score`` = 100 * success_rate * min(1, optimal / steps) averaged over episodes
  (0 for failures): success weighted by path efficiency, in [0, 100].
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from typing import Optional, Protocol

import numpy as np
import torch

from policies.models.mtgc_dt import MTGCDT

RETURN_DISCOUNT = 0.9


class MacroPolicy(Protocol):
    def reset(self) -> None: ...
    def act(self, state: np.ndarray) -> int: ...


class DTPolicy:
    """Greedy MTGC-DT policy over the episode so far (the whole macro-level history is context)."""

    def __init__(self, model: MTGCDT, target_return: float = 1.0, device: str = "cpu"):
        self.model = model.eval()
        self.device = torch.device(device)
        self.target_return = target_return
        self.reset()

    def reset(self) -> None:
        self.states: list[np.ndarray] = []
        self.actions: list[int] = []

    @torch.no_grad()
    def act(self, state: np.ndarray) -> int:
        self.states.append(np.asarray(state, dtype=np.float32))
        t = len(self.states)
        if t > self.model.cfg.max_steps:
            self.states, self.actions = self.states[-self.model.cfg.max_steps:], self.actions[-self.model.cfg.max_steps + 1:]
            t = len(self.states)
        states = torch.as_tensor(np.stack(self.states), device=self.device)[None]
        actions = torch.as_tensor(self.actions + [0], dtype=torch.long, device=self.device)[None]
        timesteps = torch.arange(t, device=self.device)[None]
        mask = torch.ones(1, t, dtype=torch.bool, device=self.device)
        rtg = torch.full((1, t), self.target_return, device=self.device)
        logits = self.model(states, actions, timesteps, mask, rtg)[0, -1]
        action = int(logits.argmax())
        self.actions.append(action)
        return action


class GreedyStatePolicy:
    """Memoryless greedy policy over a network from (B, STATE_DIM) states to (B, A) scores
    (BC logits, HAC Q-values): ``act(state)`` = the highest-scoring macro-action."""

    def __init__(self, net: torch.nn.Module):
        self.net = net.eval()

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act(self, state: np.ndarray) -> int:
        return int(self.net(torch.as_tensor(np.asarray(state, dtype=np.float32))[None])[0].argmax())


@dataclass
class EpisodeOutcome:
    seed: int
    success: bool
    macro_steps: int
    optimal_steps: Optional[int]
    control_steps: int


def run_policy_episode(env, policy: MacroPolicy, seed: int) -> EpisodeOutcome:
    obs, info = env.reset(seed=seed)
    policy.reset()
    steps = control = 0
    while True:
        obs, reward, terminated, truncated, step_info = env.step(policy.act(obs))
        steps += 1
        control += step_info["duration"]
        if terminated or truncated:
            return EpisodeOutcome(seed, bool(terminated), steps, info["optimal_plan_length"], control)


@dataclass
class TaskReport:
    """The keys of ``dthrl eval --json`` (one object per task)."""

    task: str
    backend: str
    episodes: int
    seeds: int
    success_rate_mean: float
    success_rate_std: float
    normalized_return: float
    normalized_return_std: float
    mean_macro_steps: Optional[float]
    mean_optimal_steps: Optional[float]
    optimal_ratio: Optional[float]
    normalized_score: float
    normalized_score_std: float
    episodes_per_second: float

    def to_dict(self) -> dict:
        return asdict(self)


def _episode_return(o: EpisodeOutcome) -> float:
    if not o.success or o.optimal_steps is None:
        return 0.0
    return RETURN_DISCOUNT ** max(0, o.macro_steps - o.optimal_steps)


def _episode_score(o: EpisodeOutcome) -> float:
    if not o.success or o.optimal_steps is None:
        return 0.0
    return 100.0 * min(1.0, o.optimal_steps / max(1, o.macro_steps))


def summarize_runs(task: str, backend: str, runs: list[list[EpisodeOutcome]], seconds: float) -> TaskReport:
    per_run = lambda f: np.array([np.mean([f(o) for o in run]) for run in runs])
    wins = [o for run in runs for o in run if o.success]
    success, ret, score = per_run(lambda o: float(o.success)), per_run(_episode_return), per_run(_episode_score)
    ratio = [o.macro_steps / o.optimal_steps for o in wins if o.optimal_steps]
    n = sum(len(r) for r in runs)
    return TaskReport(
        task=task, backend=backend, episodes=n, seeds=len(runs),
        success_rate_mean=float(success.mean()), success_rate_std=float(success.std()),
        normalized_return=float(ret.mean()), normalized_return_std=float(ret.std()),
        mean_macro_steps=float(np.mean([o.macro_steps for o in wins])) if wins else None,
        mean_optimal_steps=float(np.mean([o.optimal_steps for o in wins if o.optimal_steps is not None])) if wins else None,
        optimal_ratio=float(np.mean(ratio)) if ratio else None,
        normalized_score=float(score.mean()), normalized_score_std=float(score.std()),
        episodes_per_second=n / max(seconds, 1e-9),
    )


def evaluate_policy(
    policy: MacroPolicy,
    task: str,
    backend: str = "maniskill",
    episodes: int = 5,
    seeds: int = 40,
    base_seed: int = 100_000,
    progress: bool = True,
    env=None,
    controller_kwargs: Optional[dict] = None,
) -> TaskReport:
    """Evaluate ``policy`` on ``task`` in ``backend``: ``seeds`` runs of ``episodes`` episodes.
    ``controller_kwargs`` go to the primitive controller (e.g. ``approach``, ``perception``)."""
    import gymnasium as gym
    from tqdm import tqdm

    from policies.core.tasks import get_task

    own_env = env is None
    if own_env:
        env = gym.make(get_task(task).gym_id, backend=backend, disable_env_checker=True, **(controller_kwargs or {}))
    runs: list[list[EpisodeOutcome]] = []
    start = time.perf_counter()
    bar = tqdm(total=episodes * seeds, desc=f"eval {task}/{backend}", unit="ep", disable=not progress, leave=False)
    try:
        for k in range(seeds):
            run = []
            for i in range(episodes):
                run.append(run_policy_episode(env, policy, base_seed + 1000 * k + i))
                bar.update()
            runs.append(run)
            bar.set_postfix(success=f"{np.mean([o.success for r in runs for o in r]):.0%}", refresh=False)
    finally:
        bar.close()
        if own_env:
            env.close()
    return summarize_runs(task, backend, runs, time.perf_counter() - start)


class learning_curve_evaluator:
    """``train(evaluate_fn=...)``: success and mean macro steps per task after a few episodes
    (fixed seeds, so the curve compares like with like); keeps one env per task open."""

    def __init__(self, backend: str = "maniskill", episodes: int = 10, base_seed: int = 900_000, progress: bool = False):
        import gymnasium as gym

        from policies.core.tasks import TASKS

        self.backend, self.episodes, self.base_seed, self.progress = backend, episodes, base_seed, progress
        self.envs = {name: gym.make(spec.gym_id, backend=backend, disable_env_checker=True) for name, spec in TASKS.items()}

    def __call__(self, model: torch.nn.Module, step: int) -> dict:
        """``model``: an MTGC-DT, or a network from states to scores (HAC's critic), acted on greedily."""
        out = {}
        for name, env in self.envs.items():
            policy = (DTPolicy(model, device=str(next(model.parameters()).device)) if isinstance(model, MTGCDT)
                      else GreedyStatePolicy(model))
            r = evaluate_policy(policy, name, self.backend,
                                episodes=self.episodes, seeds=1, base_seed=self.base_seed, progress=self.progress, env=env)
            out[f"{name}_success"] = r.success_rate_mean
            out[f"{name}_macro_steps"] = r.mean_macro_steps
            out[f"{name}_return"] = r.normalized_return
        return out

    def close(self) -> None:
        for env in self.envs.values():
            env.close()


def load_macro_policy(checkpoint: str) -> MacroPolicy:
    """The greedy policy of any checkpoint ``dthrl eval`` takes: MTGC-DT, BC or HAC."""
    from policies.methods.bc import bc_policy_from_checkpoint, is_bc_checkpoint
    from policies.methods.hac import hac_policy_from_checkpoint, is_hac_checkpoint
    from policies.methods.mtgc_dt import load_checkpoint, model_from_checkpoint

    ckpt = load_checkpoint(checkpoint)
    if is_bc_checkpoint(ckpt):
        return bc_policy_from_checkpoint(ckpt)
    if is_hac_checkpoint(ckpt):
        return hac_policy_from_checkpoint(ckpt)
    return DTPolicy(model_from_checkpoint(ckpt, checkpoint))


# ---- videos ----------------------------------------------------------------------------------

VIDEO_FPS = 10
FRAME_EVERY = 2
"""One frame every FRAME_EVERY control steps (20 Hz control: 10 frames per second of simulated time)."""


def record_videos(checkpoint: str, task: str, backend: str, seeds: list[int], out_dir: str,
                  controller_kwargs: Optional[dict] = None) -> list[str]:
    """Play ``checkpoint`` on each simulator seed in ``seeds`` with rendering on and write one MP4
    per episode, ``out_dir/<task>_<backend>_seed<S>_<success|failure>.mp4`` (real time). The
    episodes are the evaluation's own: rendering does not change the physics and every episode
    is a function of its seed."""
    import gymnasium as gym
    import imageio.v2 as imageio

    from policies.core.tasks import get_task

    policy = load_macro_policy(checkpoint)
    os.makedirs(out_dir, exist_ok=True)
    env = gym.make(get_task(task).gym_id, backend=backend, render_mode="rgb_array", disable_env_checker=True,
                   **(controller_kwargs or {}))
    controller = env.unwrapped.controller
    frames: list[np.ndarray] = []
    count = [0]

    def grab():
        count[0] += 1
        if count[0] % FRAME_EVERY == 0:
            frames.append(controller.render())

    controller.on_control_step = grab
    paths = []
    try:
        for seed in seeds:
            frames.clear()
            outcome = run_policy_episode(env, policy, seed)
            path = os.path.join(out_dir, f"{task}_{backend}_seed{seed}_{'success' if outcome.success else 'failure'}.mp4")
            imageio.mimwrite(path, frames or [controller.render()], fps=VIDEO_FPS, macro_block_size=8)
            paths.append(path)
    finally:
        env.close()
    return paths


# ---- a checkpoint, in parallel worker processes ------------------------------------------------

_WORKER: dict = {}


def _init_eval_worker(checkpoint: str, task: str, backend: str, controller_kwargs: dict) -> None:
    import signal

    import gymnasium as gym

    from policies.core.tasks import get_task

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the main process's
    torch.set_num_threads(1)
    env = gym.make(get_task(task).gym_id, backend=backend, disable_env_checker=True, **controller_kwargs)
    _WORKER.update(policy=load_macro_policy(checkpoint), env=env)


def _eval_episode(job: tuple[int, int]) -> tuple[int, EpisodeOutcome]:
    run, seed = job
    return run, run_policy_episode(_WORKER["env"], _WORKER["policy"], seed)


def evaluate_checkpoint(
    checkpoint: str,
    task: str,
    backend: str = "maniskill",
    episodes: int = 5,
    seeds: int = 40,
    base_seed: int = 100_000,
    workers: int = 1,
    progress: bool = True,
    controller_kwargs: Optional[dict] = None,
) -> TaskReport:
    """:func:`evaluate_policy` for a checkpoint file, over ``workers`` processes (same seeds,
    same result whatever the worker count: every episode is a function of its seed)."""
    controller_kwargs = dict(controller_kwargs or {})
    import multiprocessing as mp

    from tqdm import tqdm

    if workers <= 1:
        return evaluate_policy(load_macro_policy(checkpoint), task, backend, episodes, seeds, base_seed, progress,
                               controller_kwargs=controller_kwargs)
    load_macro_policy(checkpoint)  # fail here, with a clear message, not in every worker
    jobs = [(k, base_seed + 1000 * k + i) for k in range(seeds) for i in range(episodes)]
    runs: list[list[EpisodeOutcome]] = [[] for _ in range(seeds)]
    start = time.perf_counter()
    with mp.get_context("spawn").Pool(workers, initializer=_init_eval_worker,
                                        initargs=(checkpoint, task, backend, controller_kwargs)) as pool:
        bar = tqdm(total=len(jobs), desc=f"eval {task}/{backend}", unit="ep", disable=not progress, leave=False)
        for run, outcome in pool.imap_unordered(_eval_episode, jobs):
            runs[run].append(outcome)
            bar.update()
        bar.close()
    for run in runs:
        run.sort(key=lambda o: o.seed)
    return summarize_runs(task, backend, runs, time.perf_counter() - start)
