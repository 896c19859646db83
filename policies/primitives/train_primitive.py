"""Training the learned approach primitive with Stable-Baselines3's PPO (``dthrl train-primitive``).

The env is :class:`policies.primitives.approach_env.ApproachEnv` (real ManiSkill physics, the pick
primitive's own control step), one per worker process. Checkpoints are written every
``checkpoint_every`` steps, so an interrupted run resumes from the last one (``resume=True``);
the final policy is ``<out>/approach.pt`` (weights only, what inference loads: ``--approach
<out>/approach.pt``), exported from the final Stable-Baselines3 save ``<out>/approach_ppo.zip``,
with ``<out>/train_log.json`` (settings, time, success rate per rollout). Resuming a finished run
with more ``timesteps`` continues it.

The ``.zip`` saves (final and checkpoints) are for resuming only: Stable-Baselines3 loads them by
unpickling, which can run code, so ``resume`` must only meet saves from a trusted source (this
machine's own runs, or the shipped ``policies/checkpoints/approach_ppo.zip``).
"""

from __future__ import annotations

import glob
import json
import os
import re
import time
from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np


@dataclass
class PrimitiveTrainConfig:
    """PPO settings of the approach primitive (SB3 names); ``timesteps`` counts control steps."""

    timesteps: int = 100_000
    n_envs: int = 2
    backend: str = "maniskill"
    seed: int = 0
    learning_rate: float = 3e-4
    n_steps: int = 512  # per env and rollout
    batch_size: int = 256
    n_epochs: int = 10
    gamma: float = 0.95  # a reach lasts ~20 steps
    gae_lambda: float = 0.95
    log_std_init: float = -1.0  # ~1 cm of exploration noise per step instead of SB3's 2.5 cm
    net_arch: tuple = (64, 64)
    checkpoint_every: int = 10_000
    curve: list = field(default_factory=list)  # filled in: (timesteps, success rate of the rollout's episodes)


def _make_env(backend: str, seed: int):
    def make():
        from stable_baselines3.common.monitor import Monitor

        from policies.primitives.approach_env import ApproachEnv

        env = Monitor(ApproachEnv(backend=backend), info_keywords=("is_success",))
        env.reset(seed=seed)
        return env

    return make


def _latest_checkpoint(directory: str) -> Optional[tuple[str, int]]:
    found = []
    for path in glob.glob(os.path.join(directory, "approach_*_steps.zip")):
        match = re.search(r"approach_(\d+)_steps\.zip$", path)
        if match:
            found.append((int(match.group(1)), path))
    return (max(found)[1], max(found)[0]) if found else None


def train_approach(out_dir: str, config: Optional[PrimitiveTrainConfig] = None, resume: bool = False,
                   progress: bool = True) -> dict:
    """Train (or, with ``resume``, continue) the approach policy; returns the training log."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
    from tqdm import tqdm

    from policies.primitives.approach import export_approach

    config = config or PrimitiveTrainConfig()
    final = os.path.join(out_dir, "approach_ppo.zip")
    weights = os.path.join(out_dir, "approach.pt")
    log_path = os.path.join(out_dir, "train_log.json")
    if resume and os.path.isfile(final) and os.path.isfile(log_path):
        with open(log_path) as f:
            log = json.load(f)
        if log["timesteps"] >= config.timesteps:  # finished: nothing to do (but a run older than the .pt gets one)
            if not os.path.isfile(weights) or log.get("policy") != weights:
                export_approach(final, weights)
                log.update(policy=weights, sb3_save=final)
                with open(log_path, "w") as f:
                    json.dump(log, f, indent=1)
            return log
    os.makedirs(out_dir, exist_ok=True)
    checkpoints = os.path.join(out_dir, "checkpoints")
    torch.set_num_threads(1)
    makers = [_make_env(config.backend, config.seed + 1000 * k) for k in range(config.n_envs)]
    venv = SubprocVecEnv(makers, start_method="spawn") if config.n_envs > 1 else DummyVecEnv(makers)

    latest = _latest_checkpoint(checkpoints) if resume else None
    if resume and os.path.isfile(final) and os.path.isfile(log_path) and (latest is None or latest[1] < log["timesteps"]):
        latest = (final, log["timesteps"])  # a finished run, continued to more steps
    if latest is not None:  # the resume path: the only place a .zip is unpickled (our own saves)
        model = PPO.load(latest[0], env=venv, device="cpu")
        done_steps = latest[1]
    else:
        model = PPO(
            "MlpPolicy", venv, learning_rate=config.learning_rate, n_steps=config.n_steps,
            batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
            gae_lambda=config.gae_lambda, seed=config.seed, device="cpu", verbose=0,
            policy_kwargs=dict(net_arch=list(config.net_arch), log_std_init=config.log_std_init),
        )
        done_steps = 0
    curve, seconds_before = [], 0.0
    if latest is not None and os.path.isfile(log_path + ".partial"):  # (written at every rollout)
        with open(log_path + ".partial") as f:
            partial = json.load(f)
        curve = [p for p in partial["curve"] if p[0] <= done_steps]
        seconds_before = partial.get("seconds", 0.0)
    if latest is not None and latest[0] == final:
        seconds_before = max(seconds_before, log["seconds"])
    start = time.perf_counter()

    class Progress(BaseCallback):
        """A tqdm bar over control steps, with the success rate of the last rollout's episodes."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=config.timesteps, initial=done_steps, desc="train approach (PPO)", unit="step",
                            disable=not progress, smoothing=0.1)
            self.outcomes: list[bool] = []

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            for info, finished in zip(self.locals["infos"], self.locals["dones"]):
                if finished:
                    self.outcomes.append(bool(info.get("is_success", False)))
            return True

        def _on_rollout_end(self) -> None:
            if self.outcomes:
                rate = float(np.mean(self.outcomes))
                curve.append((int(self.num_timesteps), rate))
                self.bar.set_postfix(success=f"{rate:.0%}", episodes=len(self.outcomes))
                with open(log_path + ".partial", "w") as f:
                    json.dump({"curve": curve, "seconds": seconds_before + time.perf_counter() - start}, f)
            self.outcomes = []

        def _on_training_end(self) -> None:
            self.bar.close()

    saver = CheckpointCallback(save_freq=max(1, config.checkpoint_every // config.n_envs), save_path=checkpoints,
                               name_prefix="approach")
    try:
        model.learn(total_timesteps=config.timesteps - done_steps, callback=CallbackList([saver, Progress()]),
                    reset_num_timesteps=latest is None)
    finally:
        venv.close()
    seconds = seconds_before + time.perf_counter() - start  # all sessions of a resumed run
    model.save(final)
    export_approach(final, weights)
    config.curve = curve
    log = {"config": asdict(config), "seconds": seconds, "resumed_from": done_steps, "timesteps": int(model.num_timesteps),
           "policy": weights, "sb3_save": final}
    with open(log_path, "w") as f:
        json.dump(log, f, indent=1)
    return log
