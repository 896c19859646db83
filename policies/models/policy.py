"""Acting with a trained network: the macro-level policy interface and its two greedy policies.

A policy sees one episode at a time: ``reset()`` at its start, then ``act(state)`` with each
(STATE_DIM,) float32 abstract state returns the index of the next macro-action.

Action selection is the same rule for every method: ``temperature`` 0 (the default) takes the
highest-scoring macro-action (greedy); ``temperature`` T > 0 samples from softmax(scores / T) (the
paper samples at T = 1), scores being the logits (MTGC-DT, BC) or the Q-values (HAC). The sampler
is reseeded per episode (``seed_episode``), so a sampled evaluation is a function of its seeds.
"""

from __future__ import annotations

from typing import Optional, Protocol

import numpy as np
import torch

from policies.core.geometry import NUM_CUBES
from policies.core.objects import OBJECT_LAYOUT, from_vector
from policies.core.state import STATE_DIM
from policies.models.mtgc_dt import MTGCDT
from policies.models.object_dt import ObjectDT


class MacroPolicy(Protocol):
    def reset(self) -> None: ...
    def act(self, state: np.ndarray) -> int: ...


def readable_layout(policy) -> str:
    """The state layout ``policy`` reads: ``"vector"`` (the 66-float 3-cube state; fixed-size
    policies and any policy that does not say), or an object-centric MTGC-DT's token layout
    (``"objects"``: stacking and sorting, which also converts the vector; ``"rearrange"``: the
    rearrangement family's observation)."""
    return getattr(policy, "reads_layout", "vector")


def readable_cubes(policy) -> Optional[int]:
    """How many cubes a scene must hold for ``policy`` to read it: a fixed-size policy's (its
    ``readable_cubes`` attribute; the (STATE_DIM,) layout holds ``NUM_CUBES``), None for one that
    reads any number (the object-centric MTGC-DT, a policy that does not say)."""
    return getattr(policy, "readable_cubes", None)


class _Selection:
    """The action-selection rule shared by the policies (see the module docstring)."""

    temperature: float = 0.0
    _rng: np.random.Generator = np.random.default_rng(0)
    excluded: frozenset = frozenset()
    """Macro-action indices not to choose at the next step (``SkipRefused``); all of them: no effect."""

    def seed_episode(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def choose(self, scores: torch.Tensor) -> int:
        """(A,) scores -> a macro-action index."""
        if self.excluded and len(self.excluded) < len(scores):
            scores = scores.clone()
            scores[list(self.excluded)] = -torch.inf
        if self.temperature <= 0:
            return int(scores.argmax())
        p = torch.softmax(scores.double() / self.temperature, -1).cpu().numpy()
        return int(self._rng.choice(len(p), p=p / p.sum()))


class DTPolicy(_Selection):
    """MTGC-DT policy over the episode so far (the whole macro-level history is context)."""

    readable_cubes = NUM_CUBES  # the fixed (STATE_DIM,) layout
    reads_layout = "vector"

    def __init__(self, model: MTGCDT, target_return: float = 1.0, device: str = "cpu", temperature: float = 0.0):
        self.model = model.eval()
        self.device = torch.device(device)
        self.target_return = target_return
        self.temperature = temperature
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
        action = self.choose(logits)
        self.actions.append(action)
        return action


class ObjectDTPolicy(_Selection):
    """The object-centric MTGC-DT's policy over the episode so far, in a scene of any size: it
    reads object-centric states (a 66-float 3-cube state is converted, so it also acts in the
    fixed tasks), scores the padded actions and chooses among those the scene has; ``act``
    returns the scene's own macro-action index. Each step is encoded once and the Transformer
    over time keeps its keys and values (``ObjectDT.encode_steps``, ``decide_next``), so a
    decision costs one step whatever the history's length: what the whole history at once gives."""

    def __init__(self, model: ObjectDT, device: str = "cpu", temperature: float = 0.0):
        self.model = model.eval()
        self.reads_layout = model.cfg.layout
        self.device = torch.device(device)
        self.temperature = temperature
        self.reset()

    def reset(self) -> None:
        self.steps: list[dict[str, torch.Tensor]] = []  # per step: encode_steps' output for it
        self.caches: list | None = None  # the time layers' keys and values so far (decide_next)
        self.last_action = -1  # padded layout; -1: the episode's start

    @torch.no_grad()
    def act(self, state: np.ndarray) -> int:
        state = np.asarray(state, dtype=np.float32)
        layout = self.model.layout
        if state.shape == (STATE_DIM,) and layout is OBJECT_LAYOUT:
            state = from_vector(state)
        if state.shape != (layout.state_dim,):
            raise ValueError(f"this object-centric MTGC-DT reads the {layout.name} layout ({layout.state_dim} floats); "
                             f"got a state of shape {state.shape}")
        n, slots = layout.scene_size(state)
        prev = torch.tensor([[self.last_action]], device=self.device)
        step = self.model.encode_steps(torch.as_tensor(state, device=self.device)[None, None], prev)
        self.steps.append(step)
        if len(self.steps) <= self.model.cfg.max_steps:  # the new step after the cached ones
            logits, self.caches = self.model.decide_next(step, len(self.steps) - 1, self.caches)
            logits = logits[0]
        else:  # past the timestep embedding: the last max_steps steps, renumbered, all again
            self.steps = self.steps[-self.model.cfg.max_steps:]
            t = len(self.steps)
            steps = {k: torch.cat([s[k] for s in self.steps], 1) for k in self.steps[0]}
            logits = self.model.decide(steps, torch.arange(t, device=self.device)[None],
                                       torch.ones(1, t, dtype=torch.bool, device=self.device), last_only=True)[0]
        table = layout.padded_table(n, slots)
        self.last_scores = logits[torch.as_tensor(table, device=self.device)]  # (3N + 1,) the scene's actions
        action = self.choose(self.last_scores)  # the scene's own index
        self.last_action = int(table[action])
        return action


class GreedyStatePolicy(_Selection):
    """Memoryless policy over a network from (B, STATE_DIM) states to (B, A) scores (BC logits,
    HAC Q-values): ``act(state)`` = the highest-scoring macro-action (greedy at temperature 0)."""

    readable_cubes = NUM_CUBES  # the fixed (STATE_DIM,) layout
    reads_layout = "vector"

    def __init__(self, net: torch.nn.Module, temperature: float = 0.0):
        self.net = net.eval()
        self.temperature = temperature

    def reset(self) -> None:
        pass

    @torch.no_grad()
    def act(self, state: np.ndarray) -> int:
        return self.choose(self.net(torch.as_tensor(np.asarray(state, dtype=np.float32))[None])[0])


class SkipRefused:
    """``policy`` that never chooses again a macro-action the controller refused in this state.

    A refused (inapplicable) macro-action runs no control step, so the next state equals the one it
    was chosen in, bit for bit; a greedy policy reading that state (and a history that has not
    learnt what a refusal means) chooses it again until the step limit. This rule reads only the
    policy's own observations: while the state stays the same, each action tried in it is left out
    (``_Selection.excluded``); any change of state clears the list. A primitive that runs and fails
    (a missed grasp) moves the arm and the cubes, so it is not a refusal here."""

    def __init__(self, policy: "_Selection"):
        if not isinstance(policy, _Selection):
            raise ValueError(f"{type(policy).__name__} chooses its actions itself; it cannot skip refused ones")
        self.policy = policy
        self.reset()

    def __getattr__(self, name: str):  # readable_cubes, temperature, last_scores ...: the policy's
        if name == "policy":  # not set yet (unpickling)
            raise AttributeError(name)
        return getattr(self.policy, name)

    def reset(self) -> None:
        self.policy.reset()
        self._last: Optional[tuple[np.ndarray, int]] = None
        self.policy.excluded = frozenset()

    def seed_episode(self, seed: int) -> None:
        self.policy.seed_episode(seed)

    def act(self, state: np.ndarray) -> int:
        state = np.array(state, dtype=np.float32)
        if self._last is not None and np.array_equal(state, self._last[0]):
            self.policy.excluded = self.policy.excluded | {self._last[1]}
        else:
            self.policy.excluded = frozenset()
        action = self.policy.act(state)
        self._last = (state, action)
        return action


def greedy_policy(model: torch.nn.Module) -> MacroPolicy:
    """The greedy policy of a network: MTGC-DT over its history, anything else memoryless."""
    if isinstance(model, MTGCDT):
        return DTPolicy(model, device=str(next(model.parameters()).device))
    if isinstance(model, ObjectDT):
        return ObjectDTPolicy(model, device=str(next(model.parameters()).device))
    return GreedyStatePolicy(model)


def with_temperature(policy: MacroPolicy, temperature: float) -> MacroPolicy:
    """``policy`` acting at ``temperature`` (0: greedy); ValueError for a policy that cannot sample."""
    if temperature < 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    if temperature == 0:
        return policy
    if isinstance(policy, SkipRefused):
        with_temperature(policy.policy, temperature)
        return policy
    if not isinstance(policy, _Selection):
        raise ValueError(f"{type(policy).__name__} chooses its actions itself; it cannot sample at a temperature")
    policy.temperature = temperature
    return policy
