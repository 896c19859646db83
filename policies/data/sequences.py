"""From a macro-level dataset to padded training sequences: hindsight relabelling, return-to-go
and the per-step detour that the path-efficiency loss weighs.

Hindsight relabelling (goal variants): an episode that did not reach its goal still shows how to
reach where it ended. Its goal block is replaced by the configuration it achieved (each cube's
final support: table, on a cube or in a slot; "any" for a cube that is held or fell off), and it
is cut at the first step where that goal holds. Episodes that succeeded keep their goal.

Detour of step t (``detour[t]``): ``1 + d(s_{t+1}) - d(s_t)``, where ``d`` is a distance to the
(possibly relabelled) goal in macro steps. 0 for a step on a shortest path, 1 for a wasted step
(an inapplicable or failed action), 2 for a step away from the goal (e.g. picking a cube that
must stay where it is). Two distances (``PEL_DISTANCES``):

- ``oracle`` (:class:`PlanLengths`): the optimal plan length, from the BFS planner over the tasks'
  symbolic model (the paper's "deviation from a direct path"; knows every transition).
- ``data`` (:class:`DataDistances`): the fewest macro steps between the two in the graph of the
  symbolic transitions the dataset's own episodes show; no planner, no model of the task.

The rearrangement family has both, over its own symbolic states read from the stored true states
(:class:`RearrangePlanLengths`, the move planner; :class:`RearrangeDataDistances`, the same graph
definition as :class:`DataDistances`).

A step whose primitive failed although its macro-action applied (a missed grasp: the primitive's
luck, not the choice) is charged by one of three rules (``PEL_FAILURES``, :func:`episode_detours`):
its realised detour (``charge``, the paper's), nothing (``free``), or the detour its macro-action
would have had had the primitive succeeded (``intended``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from policies.core import geometry as g
from policies.core.macro_actions import decode
from policies.core.objects import OBJECT_LAYOUT, OBJECT_STATE_DIM, from_vector, with_goal_supports
from policies.core.rearrange import NUM_CUBES_RANGE, Codes, RState, goal_reached
from policies.core.state import STATE_SLICES
from policies.core.symbolic import symbolic_transition
from policies.core.tasks import (
    TASK_NAMES,
    SymbolicState,
    get_task,
    goal_distances,
    goal_of,
    read_scene,
    symbolic_goal_reached,
    symbolic_state,
)
from policies.core.token_layouts import layout_of_width
from policies.data.dataset import QUALITIES, MacroDataset, MacroEpisode

UNREACHABLE_DISTANCE = 8
"""Plan length used for a state from which the goal cannot be reached (a cube fell off)."""
REARRANGE_UNREACHABLE_DISTANCE = 4 * NUM_CUBES_RANGE[-1] + 1
"""The rearrangement family's: 41, above every optimal plan of the family (each cube moves at most
twice, to the free table and to its goal: 4 macro steps; plus 1 to place a held cube), so a state
the data show no way from counts as at least as far as the planner says."""
MAX_DETOUR = 4.0

_GOAL = STATE_SLICES["goal"]


@dataclass
class Sequences:
    """Right-padded per-episode arrays (N episodes, T = longest).

    Attributes:
        states: (N, T, STATE_DIM) float32, the state before each macro-action (goal block may be relabelled).
        actions: (N, T) int64 macro-actions.
        mask: (N, T) bool, real steps.
        rtg: (N, T) float32 return-to-go under the sparse reward (1 until success on a successful episode).
        detour: (N, T) float32 detour of each step (see the module docstring).
        task_id: (N,) int64; quality: (N,) int64 (index into ``policies.data.dataset.QUALITIES``);
        relabelled: (N,) bool.
    """

    states: np.ndarray
    actions: np.ndarray
    mask: np.ndarray
    rtg: np.ndarray
    detour: np.ndarray
    task_id: np.ndarray
    quality: np.ndarray
    relabelled: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)


def achieved_goal(sym: SymbolicState) -> tuple[int, ...]:
    """The goal an episode ending in ``sym`` achieved (support codes per cube of its scene: the
    table, on a cube or in a slot; "any" for a cube held or fallen off)."""
    scene = sym.scene
    return tuple(s if scene.table <= s < scene.any else scene.any for s in sym.supports)


def with_goal(states: np.ndarray, goal: tuple[int, ...]) -> np.ndarray:
    """(M, D) ``states`` of either layout with their goal replaced by ``goal`` (support codes)."""
    if states.shape[1] == OBJECT_STATE_DIM:
        return np.stack([with_goal_supports(s, goal) for s in states])
    out = states.copy()
    out[:, _GOAL] = np.eye(g.NUM_SUPPORT_CODES, dtype=np.float32)[list(goal)].reshape(-1)
    return out


def hindsight(ep: MacroEpisode) -> Optional[MacroEpisode]:
    """``ep`` relabelled with the goal it achieved (in its last state with nothing held) and cut
    where that goal first holds; None if it holds from the start."""
    syms = [symbolic_state(s) for s in ep.states]
    last = next((k for k in range(len(syms) - 1, 0, -1) if syms[k].held < 0), None)
    if last is None:
        return None
    goal = achieved_goal(syms[last])
    first = next(k for k, sym in enumerate(syms) if symbolic_goal_reached(sym, goal))
    if first == 0:
        return None
    rewards = np.zeros(first, np.float32)
    rewards[-1] = 1.0
    return MacroEpisode(
        task=ep.task, task_id=ep.task_id, states=with_goal(ep.states[: first + 1], goal), actions=ep.actions[:first],
        durations=ep.durations[:first], rewards=rewards, primitive_success=ep.primitive_success[:first],
        quality=ep.quality, success=True, optimal_plan_length=-1, seed=ep.seed, backend=ep.backend,
    )


PEL_DISTANCES = ("oracle", "data")
"""Where the detour's distance comes from: the planner (``oracle``) or the dataset alone (``data``)."""
PEL_FAILURES = ("charge", "free", "intended")
"""What a step whose primitive failed (the data's ``primitive_success``: a missed grasp, a cube put
down on the table) is charged: its realised detour like any step (``charge``, the paper's PEL);
nothing (``free``: the macro-action was chosen before the primitive's luck, but a wrong choice
that also failed goes free too; ``scripts/failure_detours.py`` counts them); or the
detour of its intended effect (``intended``: what the macro-action would have reached had the
primitive worked, so a right choice is free and a wrong one charged as if it had run; the
symbolic model's effect with the oracle distance, the effect the data show for the same action
from the same symbolic state with the data distance, and the realised detour where they show none)."""
PEL_FAILURES_HELP = ("a step whose primitive failed although its macro-action applied: charged its realised detour "
                     "(charge, the paper's), nothing (free) or the detour of its intended effect (intended)")
PEL_FAILURES_LABELS = {"charge": "", "free": "failed primitives free", "intended": "failed primitives charged as intended"}
"""How reports name each rule (the paper's needs no words)."""


def _task_and_goal(state: np.ndarray) -> tuple[str, tuple[int, ...]]:
    """(task name, goal support codes) of an abstract state of either layout."""
    return TASK_NAMES[read_scene(state).task_id], tuple(int(c) for c in goal_of(state))


def _task_of(state: np.ndarray):
    """The task spec that reads ``state``: its task, scene size and layout."""
    task, goal = _task_and_goal(state)
    layout = "objects" if np.shape(state) == (OBJECT_STATE_DIM,) else "vector"
    return get_task(task, num_cubes=len(goal), state_layout=layout)


class PlanLengths:
    """Optimal plan length per (symbolic state, goal), cached (the data revisit few of them)."""

    def __init__(self):
        self._cache: dict = {}

    def __call__(self, state: np.ndarray) -> int:
        return self._distance(_task_of(state), symbolic_state(state), goal_of(state))

    def _distance(self, spec, sym: SymbolicState, goal) -> int:
        """The plan length from ``sym`` to ``goal`` in ``spec``'s task, cached."""
        goal = tuple(int(c) for c in goal)
        key = (spec.name, sym, goal)
        if key not in self._cache:
            n = goal_distances(spec, goal).distance(sym)
            self._cache[key] = UNREACHABLE_DISTANCE if n is None else n
        return self._cache[key]

    def intended(self, state: np.ndarray, action: int) -> Optional[int]:
        """d of the symbolic state that the applicable macro-action ``action`` is meant to reach
        from ``state`` (the symbolic model's effect: the planner's own transition), measured as
        ``self(state)`` measures states."""
        spec = _task_of(state)
        reached = symbolic_transition(symbolic_state(state), decode(action, spec.num_cubes))
        return self._distance(spec, reached, goal_of(state))


def _distances_back(predecessors: dict, goals: list) -> dict:
    """Fewest recorded steps from each node to one of ``goals`` (0 at a goal): breadth-first
    backwards along ``predecessors`` (node -> the nodes a recorded step left to reach it); nodes
    that reach no goal are left out."""
    frontier = deque(goals)
    dist = {node: 0 for node in frontier}
    while frontier:
        node = frontier.popleft()
        for prev in predecessors[node]:
            if prev not in dist:
                dist[prev] = dist[node] + 1
                frontier.append(prev)
    return dist


class DataDistances:
    """The data-only distance d(s, g): the fewest macro steps from s's symbolic state to one where
    goal g holds, along transitions some episode of ``episodes`` took (per task; a step that left
    the symbolic state unchanged adds no edge). ``UNREACHABLE_DISTANCE`` (capped there) where the
    data show no way. It never calls the planner: a state the data never left towards the goal
    counts as far, however close it truly is, so it is at least the oracle's plan length.

    Args:
        episodes: the dataset's episodes (their states; any goal in them is ignored).
    """

    def __init__(self, episodes):
        self._predecessors: dict[str, dict[SymbolicState, set[SymbolicState]]] = {name: {} for name in TASK_NAMES}
        self._effects: dict[str, dict[tuple[SymbolicState, int], SymbolicState]] = {name: {} for name in TASK_NAMES}
        for ep in episodes:
            syms = [symbolic_state(s) for s in ep.states]
            preds, effects = self._predecessors[ep.task], self._effects[ep.task]
            for before, after, action, worked in zip(syms[:-1], syms[1:], ep.actions, ep.primitive_success):
                preds.setdefault(after, set())
                preds.setdefault(before, set())
                if after != before:
                    preds[after].add(before)
                    if worked:
                        effects[(before, int(action))] = after
        self._tables: dict[tuple[str, tuple[int, ...]], dict[SymbolicState, int]] = {}

    def _table(self, task: str, goal: tuple[int, ...]) -> dict[SymbolicState, int]:
        """Distance to ``goal`` of every observed state that reaches it (breadth-first backwards
        from the observed states where it holds)."""
        key = (task, goal)
        if key not in self._tables:
            preds = self._predecessors[task]
            self._tables[key] = _distances_back(preds, [sym for sym in preds if symbolic_goal_reached(sym, goal)])
        return self._tables[key]

    def __call__(self, state: np.ndarray) -> int:
        task, goal = _task_and_goal(state)
        return self._distance(task, goal, symbolic_state(state))

    def _distance(self, task: str, goal: tuple[int, ...], sym: SymbolicState) -> int:
        if symbolic_goal_reached(sym, goal):
            return 0
        return min(self._table(task, goal).get(sym, UNREACHABLE_DISTANCE), UNREACHABLE_DISTANCE)

    def intended(self, state: np.ndarray, action: int) -> Optional[int]:
        """d of the symbolic state that ``action`` reached from ``state``'s symbolic state where its
        primitive worked in the data; None where the data never show that."""
        task, goal = _task_and_goal(state)
        reached = self._effects[task].get((symbolic_state(state), int(action)))
        return None if reached is None else self._distance(task, goal, reached)


def step_distances(kind: str, episodes) -> "PlanLengths | DataDistances":
    """The distance ``kind`` (one of ``PEL_DISTANCES``) for ``episodes``' detours."""
    if kind == "oracle":
        return PlanLengths()
    if kind == "data":
        return DataDistances(episodes)
    raise ValueError(f"unknown PEL distance {kind!r}; choose from {PEL_DISTANCES}")


def detours(states: np.ndarray, plan_lengths, failed: Optional[np.ndarray] = None) -> np.ndarray:
    """(M,) detour of each step of an episode with (M+1,) ``states``; ``plan_lengths`` is a
    distance (:class:`PlanLengths` or :class:`DataDistances`: state -> macro steps to its goal);
    ``failed``: (M,) bool, steps charged nothing (``PEL_FAILURES`` ``free``)."""
    d = np.array([plan_lengths(s) for s in states], dtype=np.float32)
    out = np.clip(1.0 + d[1:] - d[:-1], 0.0, MAX_DETOUR)
    if failed is not None:
        out[np.asarray(failed, bool)] = 0.0
    return out


def failed_steps(ep: MacroEpisode, failures: str) -> Optional[np.ndarray]:
    """(M,) bool, the steps of ``ep`` that ``failures`` (``PEL_FAILURES``) does not charge their
    realised detour: under ``free`` and ``intended``, those whose primitive failed although its
    macro-action applied (a missed grasp, a dropped cube: the primitive's luck); a macro-action
    whose preconditions did not hold also fails, but that was the choice's fault and stays charged.
    None under ``charge``."""
    if failures not in PEL_FAILURES:
        raise ValueError(f"unknown failure rule {failures!r}; choose from {', '.join(PEL_FAILURES)}")
    if failures == "charge":
        return None
    failed = ~np.asarray(ep.primitive_success, bool)
    if failed.any():
        spec = _task_of(ep.states[0])  # one task, size and goal for the whole episode
        for t in np.flatnonzero(failed):
            failed[t] = spec.inapplicable_reason(ep.states[t], int(ep.actions[t])) is None
    return failed


def episode_detours(ep: MacroEpisode, distance, failures: str = "charge") -> np.ndarray:
    """(M,) float32 detour of each step of ``ep`` to its (possibly relabelled) goal, measured with
    ``distance`` (:class:`PlanLengths` or :class:`DataDistances`), failed primitives' steps charged
    by ``failures`` (``PEL_FAILURES``)."""
    unlucky = failed_steps(ep, failures)
    if failures != "intended":
        return detours(ep.states, distance, unlucky)
    out = detours(ep.states, distance)
    for t in np.flatnonzero(unlucky):
        reached = distance.intended(ep.states[t], int(ep.actions[t]))
        if reached is not None:
            out[t] = np.clip(1.0 + reached - distance(ep.states[t]), 0.0, MAX_DETOUR)
    return out


def _training_episodes(all_episodes, relabel: bool, max_steps: Optional[int],
                       relabelled) -> list[tuple[MacroEpisode, bool]]:
    """(episode, relabelled?) of each non-empty episode that trains: successes as they are, failures
    through ``relabelled`` (the family's hindsight relabelling; None drops the episode) when
    ``relabel``, else as they are; none longer than ``max_steps``."""
    episodes: list[tuple[MacroEpisode, bool]] = []
    for ep in all_episodes:
        if ep.length == 0:
            continue
        if ep.success or not relabel:
            episodes.append((ep, False))
        elif (new := relabelled(ep)) is not None:
            episodes.append((new, True))
    if max_steps is not None:
        episodes = [(e, r) for e, r in episodes if e.length <= max_steps]
    return episodes


def build_sequences(dataset: MacroDataset, relabel: bool = True, max_steps: Optional[int] = None,
                    distance: str = "oracle", failures: str = "charge") -> Sequences:
    """The training sequences of ``dataset``: successful episodes as they are, failed ones
    relabelled in hindsight (``relabel``) or kept with their goal and a return of 0; detours
    measured with ``distance`` (one of ``PEL_DISTANCES``), failed primitives' steps charged by
    ``failures`` (one of ``PEL_FAILURES``). A rearrangement dataset: :func:`rearrange_sequences`."""
    if dataset.state_layout == "rearrange":
        return rearrange_sequences(dataset, relabel, max_steps, distance, failures)
    all_episodes = dataset.episodes()
    plan_lengths = step_distances(distance, all_episodes)
    episodes = _training_episodes(all_episodes, relabel, max_steps, hindsight)
    return _padded_sequences(episodes, lambda ep: episode_detours(ep, plan_lengths, failures))


def _padded_sequences(episodes: list, detour_of) -> Sequences:
    """``Sequences`` of ``episodes`` ((episode, relabelled) pairs), each episode's (M,) detours from
    ``detour_of(episode)``."""
    n, t = len(episodes), max(e.length for e, _ in episodes)
    out = Sequences(
        states=np.zeros((n, t, episodes[0][0].states.shape[1]), np.float32),
        actions=np.zeros((n, t), np.int64), mask=np.zeros((n, t), bool), rtg=np.zeros((n, t), np.float32),
        detour=np.zeros((n, t), np.float32), task_id=np.zeros(n, np.int64), quality=np.zeros(n, np.int64),
        relabelled=np.zeros(n, bool),
    )
    for i, (ep, relabelled) in enumerate(episodes):
        m = ep.length
        out.states[i, :m] = ep.states[:m]
        out.actions[i, :m] = ep.actions
        out.mask[i, :m] = True
        out.rtg[i, :m] = float(ep.success)
        out.detour[i, :m] = detour_of(ep)
        out.task_id[i], out.quality[i], out.relabelled[i] = ep.task_id, QUALITIES.index(ep.quality), relabelled
    return out


def object_sequences(seq: Sequences) -> Sequences:
    """``seq`` for the object-centric model: states in a token layout (a 66-float 3-cube state
    converted to the object layout, ``objects.from_vector``; the rearrangement layout as it is) and
    actions in that layout's padded actions (``TokenLayout.padded_table``, each episode by its own
    scene size)."""
    states = seq.states
    layout = layout_of_width(states.shape[2])
    if layout is None:
        states = np.zeros((*seq.states.shape[:2], OBJECT_STATE_DIM), np.float32)
        states[seq.mask] = np.stack([from_vector(s) for s in seq.states[seq.mask]])
        layout = OBJECT_LAYOUT
    actions = np.zeros_like(seq.actions)
    for i in range(len(seq)):
        table = layout.padded_table(*layout.scene_size(states[i, 0]))
        actions[i, seq.mask[i]] = table[seq.actions[i, seq.mask[i]]]
    return replace(seq, states=states, actions=actions)


# ---- the rearrangement family ---------------------------------------------------------------------
def achieved_structure(supports, codes) -> tuple[int, ...]:
    """The rearrangement goal that a final true state with ``supports`` (no cube held) achieved:
    every tower standing on a place, cube by cube (the family's goals are towers on places); every
    other cube ``any``."""
    def base(c: int) -> int:
        while (below := codes.cube_of(supports[c])) >= 0:
            c = below
        return supports[c]

    return tuple(s if codes.place_of(base(c)) >= 0 else codes.any for c, s in enumerate(supports))


def rearrange_hindsight(ep: MacroEpisode) -> Optional[MacroEpisode]:
    """A rearrangement episode (with ``true_states``) relabelled with the structure it achieved
    (``achieved_structure`` of its last true state with nothing held), cut where that goal first
    holds; None if it holds from the start or names no tower. The camera's states keep what the
    camera saw; only their goal changes (``rearrange_observation.with_goal_supports``)."""
    from policies.core.rearrange import Codes, goal_reached
    from policies.core.rearrange_observation import true_symbolic_state, with_goal_supports

    syms = [true_symbolic_state(s) for s in ep.true_states]
    codes = Codes(ep.num_cubes, ep.num_places)
    last = next((k for k in range(len(syms) - 1, 0, -1) if syms[k].held < 0), None)
    if last is None:
        return None
    goal = achieved_structure(syms[last].supports, codes)
    if all(c == codes.any for c in goal):
        return None
    first = next(k for k, sym in enumerate(syms) if goal_reached(sym, goal, codes))
    if first == 0:
        return None
    rewards = np.zeros(first, np.float32)
    rewards[-1] = 1.0
    relabel = lambda states: _with_goal_block(states[: first + 1], with_goal_supports(states[0], goal), ep.num_cubes)
    return replace(ep, states=relabel(ep.states), true_states=relabel(ep.true_states), actions=ep.actions[:first],
                   durations=ep.durations[:first], rewards=rewards, primitive_success=ep.primitive_success[:first],
                   success=True, optimal_plan_length=-1, failure_reasons=list(ep.failure_reasons[:first]),
                   action_masks=None if ep.action_masks is None else ep.action_masks[:first])


def _with_goal_block(states: np.ndarray, relabelled: np.ndarray, num_cubes: int) -> np.ndarray:
    """(M, REARRANGE_STATE_DIM) copy of one episode's ``states`` with the goal fields (``goal``,
    ``goal_at``) of its ``num_cubes`` cubes taken from ``relabelled``, one of its states that
    ``with_goal_supports`` relabelled: what ``with_goal_supports`` writes into each state (the
    goal is the same in every state of an episode), without reading each one again."""
    from policies.core.rearrange_observation import CUBE_FIELDS, CUBE_TOKEN_DIM, CUBES_START

    out = np.array(states, np.float32)
    goal = slice(CUBE_FIELDS["goal"].start, CUBE_FIELDS["goal_at"].stop)
    cubes = out[:, CUBES_START:CUBES_START + num_cubes * CUBE_TOKEN_DIM].reshape(len(out), num_cubes, CUBE_TOKEN_DIM)
    block = relabelled[CUBES_START:CUBES_START + num_cubes * CUBE_TOKEN_DIM].reshape(num_cubes, CUBE_TOKEN_DIM)
    cubes[:, :, goal] = block[:, goal]
    return out


class RearrangePlanLengths:
    """The family's ``oracle`` distance: the exact move planner's plan length (macro steps) from a
    *true* state (REARRANGE_STATE_DIM,) to the goal it states (``rearrange_planner.planner_for``,
    distances cached per goal)."""

    def __call__(self, true_state: np.ndarray) -> int:
        from policies.core.rearrange_observation import read_observation, true_symbolic_state

        o = read_observation(true_state)
        return self.of(Codes(o.num_cubes, o.num_places), o.goal, true_symbolic_state(true_state))

    @staticmethod
    def of(codes: Codes, goal: tuple[int, ...], sym: RState) -> int:
        """The plan length from the symbolic state ``sym`` of ``codes``' scene to ``goal``."""
        from policies.core.rearrange_planner import planner_for

        return planner_for(codes, goal).plan_length(sym)


class RearrangeDataDistances:
    """The family's ``data`` distance: :class:`DataDistances`'s definition over the family's symbolic
    states. A node is the support codes and held cube of a stored true state (``true_symbolic_state``
    of ``true_states``), one graph per scene size (N cubes, P places); every recorded step that
    changed it is an edge of length 1. d(s, g) is the fewest edges from s to a recorded node where
    g holds (``rearrange.goal_reached``: nothing held, every cube on its goal support, those the
    goal leaves ``any`` anywhere), breadth-first backwards from those nodes, cached per (scene,
    goal), capped at ``REARRANGE_UNREACHABLE_DISTANCE`` and that where the data show no way. It never
    calls the planner. In the symbolic backend every recorded step is a transition of the model
    (a failed placement lands on the table, as ``put_down`` does), so d >= the planner's plan
    length; a simulator's collateral moves (a tower brushed over) are edges the model lacks.

    Args:
        episodes: the dataset's episodes (their ``true_states``; the goal in them is ignored).
    """

    def __init__(self, episodes):
        from policies.core.rearrange_observation import read_observation, true_symbolic_state

        self._predecessors: dict[Codes, dict[RState, set[RState]]] = {}
        for ep in episodes:
            if ep.true_states is None:
                raise ValueError("the data distance reads the episodes' true_states; this episode has none")
            o = read_observation(ep.true_states[0])
            preds = self._predecessors.setdefault(Codes(o.num_cubes, o.num_places), {})
            syms = [true_symbolic_state(s) for s in ep.true_states]
            for before, after in zip(syms[:-1], syms[1:]):
                preds.setdefault(before, set())
                preds.setdefault(after, set())
                if after != before:
                    preds[after].add(before)
        self._nodes = {codes: (list(preds), np.array([sym.supports for sym in preds], np.int64).reshape(len(preds), codes.n),
                               np.array([sym.held for sym in preds], np.int64))
                       for codes, preds in self._predecessors.items()}
        self._tables: dict[tuple[Codes, tuple[int, ...]], dict[RState, int]] = {}

    def _table(self, codes: Codes, goal: tuple[int, ...]) -> dict[RState, int]:
        """Distance to ``goal`` of every recorded node of ``codes``' scene that reaches it."""
        key = (codes, goal)
        if key not in self._tables:
            preds = self._predecessors.get(codes, {})
            dist: dict[RState, int] = {}
            if preds:
                nodes, supports, held = self._nodes[codes]
                wanted = np.array(goal, np.int64)
                holds = (held < 0) & ((supports == wanted) | (wanted == codes.any)).all(axis=1)  # goal_reached, batched
                dist = _distances_back(preds, [nodes[i] for i in np.flatnonzero(holds)])
            self._tables[key] = dist
        return self._tables[key]

    def __call__(self, true_state: np.ndarray) -> int:
        """d of a true state (REARRANGE_STATE_DIM,) to the goal it states, in macro steps."""
        from policies.core.rearrange_observation import read_observation, true_symbolic_state

        o = read_observation(true_state)
        return self.of(Codes(o.num_cubes, o.num_places), o.goal, true_symbolic_state(true_state))

    def of(self, codes: Codes, goal: tuple[int, ...], sym: RState) -> int:
        """d of the symbolic state ``sym`` of ``codes``' scene to ``goal``, in macro steps."""
        if goal_reached(sym, goal, codes):
            return 0
        return min(self._table(codes, goal).get(sym, REARRANGE_UNREACHABLE_DISTANCE), REARRANGE_UNREACHABLE_DISTANCE)


def rearrange_distances(kind: str, episodes) -> "RearrangePlanLengths | RearrangeDataDistances":
    """The distance ``kind`` (one of ``PEL_DISTANCES``) for a rearrangement dataset's ``episodes``."""
    if kind == "oracle":
        return RearrangePlanLengths()
    if kind == "data":
        return RearrangeDataDistances(episodes)
    raise ValueError(f"unknown PEL distance {kind!r}; choose from {PEL_DISTANCES}")


def rearrange_detours(ep: MacroEpisode, distance) -> np.ndarray:
    """(M,) detours of a rearrangement episode to its (possibly relabelled) goal: ``1 + d(s') - d(s)``
    with d measured on the *true* states (``true_states``) by ``distance``
    (:func:`rearrange_distances`), clipped to [0, MAX_DETOUR] (``detours``' formula; the scene and
    goal read once per episode, each state's symbolic state once)."""
    from policies.core.rearrange_observation import read_observation, true_symbolic_state

    o = read_observation(ep.true_states[0])  # one scene and one goal per episode
    codes = Codes(o.num_cubes, o.num_places)
    d = np.array([distance.of(codes, o.goal, true_symbolic_state(s)) for s in ep.true_states], dtype=np.float32)
    return np.clip(1.0 + d[1:] - d[:-1], 0.0, MAX_DETOUR)


def rearrange_sequences(dataset: MacroDataset, relabel: bool = True, max_steps: Optional[int] = None,
                        distance: str = "oracle", failures: str = "charge") -> Sequences:
    """``build_sequences`` of a rearrangement dataset: its states are what the policy reads (the
    camera's estimate by default), its ``true_states`` what relabelling (:func:`rearrange_hindsight`)
    and the detours (:func:`rearrange_detours`) read, with the ``oracle`` (planner) or ``data``
    (the whole dataset's graph) distance. Only the ``charge`` rule so far (one-line ``ValueError``
    otherwise)."""
    if failures != "charge":
        raise ValueError(f"rearrangement datasets train with the charge rule only so far (got pel_failures={failures})")
    if distance not in PEL_DISTANCES:
        raise ValueError(f"unknown PEL distance {distance!r}; choose from {PEL_DISTANCES}")
    if dataset.true_states is None:
        raise ValueError("this rearrangement dataset has no true_states (relabelling and the detours read them); "
                         "collect it again with dthrl collect --task rearrange")
    all_episodes = dataset.episodes()
    episodes = _training_episodes(all_episodes, relabel, max_steps, rearrange_hindsight)
    if not episodes:
        raise ValueError("no training sequences in this rearrangement dataset (no success, nothing to relabel)")
    steps = rearrange_distances(distance, all_episodes)  # the data distance sees every episode, as build_sequences's
    return _padded_sequences(episodes, lambda ep: rearrange_detours(ep, steps))


def pack_rows(lengths: np.ndarray, capacity: int) -> list[list[int]]:
    """Episodes (by position in ``lengths``) packed into rows of at most ``capacity`` steps,
    first-fit in order of decreasing length (deterministic). A row holds 2-3 episodes of the
    usual 4-20 macro steps, so a packed batch computes about half the positions of a padded one."""
    rows: list[list[int]] = []
    free: list[int] = []
    for i in sorted(range(len(lengths)), key=lambda i: (-int(lengths[i]), i)):
        n = int(lengths[i])
        if n > capacity:
            raise ValueError(f"an episode of {n} steps does not fit rows of {capacity}")
        slot = next((r for r, f in enumerate(free) if f >= n), None)
        if slot is None:
            rows.append([])
            free.append(capacity)
            slot = len(rows) - 1
        rows[slot].append(i)
        free[slot] -= n
    return rows
