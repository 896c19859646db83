"""Acting with a trained network: the macro-level policy interface and its two greedy policies.

A policy sees one episode at a time: ``reset()`` at its start, then ``act(state)`` with each
(STATE_DIM,) float32 abstract state returns the index of the next macro-action.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from policies.models.mtgc_dt import MTGCDT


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


def greedy_policy(model: torch.nn.Module) -> MacroPolicy:
    """The greedy policy of a network: MTGC-DT over its history, anything else memoryless."""
    if isinstance(model, MTGCDT):
        return DTPolicy(model, device=str(next(model.parameters()).device))
    return GreedyStatePolicy(model)
