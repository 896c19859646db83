"""HAC's replay storage, shared by its offline and online loops, CQL and HAC online in the
rearrangement family: a batch of transitions and the replay ring that holds them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from policies.core.state import STATE_DIM


@dataclass
class Transitions:
    """A batch of transitions (N of them): states/next_states (N, STATE_DIM) float32 with the goal
    each is conditioned on in its goal block, actions (N,) int64, rewards (N,) float32, discounts
    (N,) float32 (gamma, or 0 at the end of an episode and on penalty transitions)."""

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_states: np.ndarray
    discounts: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    _FIELDS = ("states", "actions", "rewards", "next_states", "discounts")

    def take(self, index) -> "Transitions":
        """The transitions at ``index`` (an index array or a slice)."""
        return Transitions(*(getattr(self, f)[index] for f in self._FIELDS))

    @staticmethod
    def concat(parts: list["Transitions"]) -> "Transitions":
        parts = [p for p in parts if len(p)]
        if not parts:
            return Transitions(np.zeros((0, STATE_DIM), np.float32), np.zeros(0, np.int64), np.zeros(0, np.float32),
                               np.zeros((0, STATE_DIM), np.float32), np.zeros(0, np.float32))
        return Transitions(*(np.concatenate([getattr(p, f) for p in parts]) for f in Transitions._FIELDS))


class ReplayBuffer:
    """The online replay buffer: a ring of at most ``capacity`` transitions (the oldest
    overwritten), so adding an episode costs its own size, not the buffer's."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self._data: Optional[Transitions] = None
        self._size = self._next = 0

    def __len__(self) -> int:
        return self._size

    def add(self, new: Transitions) -> None:
        if not len(new):
            return
        new = new.take(slice(max(0, len(new) - self.capacity), None))
        self._grow(self._size + len(new), new)
        index = (self._next + np.arange(len(new))) % self.capacity
        for f in Transitions._FIELDS:
            getattr(self._data, f)[index] = getattr(new, f)
        self._next = int(index[-1] + 1) % self.capacity
        self._size = min(self.capacity, self._size + len(new))

    def _grow(self, needed: int, like: Transitions) -> None:
        """Room for ``needed`` transitions (at most ``capacity``), doubling: the ring's memory follows
        what it holds (a rearrangement state is 629 floats; 200 000 of them, twice, would be 1 GB at
        once). Before the ring is full it has not wrapped, so its first ``size`` rows are its data."""
        room = 0 if self._data is None else len(self._data)
        if room >= min(needed, self.capacity):
            return
        room = min(self.capacity, max(needed, 2 * room, 1024))
        grown = Transitions(*(np.zeros((room, *getattr(like, f).shape[1:]), getattr(like, f).dtype)
                              for f in Transitions._FIELDS))
        if self._data is not None:
            for f in Transitions._FIELDS:
                getattr(grown, f)[: self._size] = getattr(self._data, f)[: self._size]
        self._data = grown

    def sample(self, rng: np.random.Generator, size: int) -> Transitions:
        return self._data.take(rng.integers(self._size, size=size))

    def state_dict(self) -> dict:
        """Plain data and tensors (the filled part of the ring, its write position): a snapshot's."""
        filled = {} if self._data is None else {f: torch.from_numpy(getattr(self._data, f)[: self._size].copy())
                                                for f in Transitions._FIELDS}
        return {"capacity": self.capacity, "size": self._size, "next": self._next, "data": filled}

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.capacity:
            raise ValueError(f"the snapshot's replay buffer holds {state['capacity']} transitions, this run's {self.capacity}")
        self._data, self._size, self._next = None, 0, 0
        if state["size"]:
            filled = Transitions(*(state["data"][f].numpy() for f in Transitions._FIELDS))
            self.add(filled)  # the ring's first `size` slots, as they were
            self._next = int(state["next"])
