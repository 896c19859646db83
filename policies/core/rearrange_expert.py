"""The rearrangement family's expert: a replanning planner over what the camera shows, with its
own memory of what it placed where.

Before each macro-action the expert rebuilds a complete symbolic state (a *belief*) from the
observation alone (``policies.core.rearrange_observation``), never from the simulator's truth:

1. where each cube is: its estimate if seen now; else where the expert last put it (its memory:
   the placement it commanded, once the hand is empty again); else its last-seen estimate; a cube
   the camera never saw (buried in a start tower) has no position;
2. the cubes with positions, grouped into columns (a place, or a spot of the free table) and
   levels (height / 4 cm); the levels below a column's top that no known cube fills are gaps,
   filled with the cubes of no known position;
3. the fill is *optimistic* first: a gap takes the cube that the cube above it must rest on in the
   goal, where that one is unplaced; if the plan from that belief is empty (the expert thinks the
   goal reached, but the episode goes on), the fill is *pessimistic*: each gap takes a cube the
   goal does not want there, so the plan digs the tower open; it stays pessimistic for the rest of
   the episode (an optimistic belief would rebuild the refuted tower).

Then the exact move planner (``rearrange_planner.MovePlanner``) gives the next macro-action. If even
the pessimistic belief is the goal (the episode would have ended were it right), the expert grasps
a believed tower top the camera does not see now, to find out what it is. With
``state="true"`` nothing is hidden and every episode without failures is optimal; from the camera
the excess over the (true-start) optimum is what hidden cubes cost.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Iterable, Optional

import gymnasium as gym
import numpy as np

from policies.core import geometry as g
from policies.core.executor import Workers, executor_of
from policies.core.expert import EpisodeRecord, ExpertReport, summarize
from policies.core.macro_actions import PICK, PLACE_AT, PLACE_ON
from policies.core.rearrange import MAX_TOWER_HEIGHT, PLACES_XY, Codes, RState
from policies.core.rearrange_observation import places_at_xy, read_observation
from policies.core.rearrange_planner import action_index, planner_for


class RearrangeExpert:
    """The expert of one env's episodes; :meth:`reset` at every episode start."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.memory: dict[int, np.ndarray] = {}
        self._pending: Optional[tuple[int, np.ndarray]] = None
        self.refuted = False
        """Whether an optimistic belief proved wrong this episode (then every fill is pessimistic)."""

    def not_taken(self) -> None:
        """The action :meth:`act` just chose was not taken (a detour replaced it): forget the
        placement it expected, so its memory holds only what it did."""
        self._pending = None

    def act(self, obs: np.ndarray) -> Optional[int]:
        """The next macro-action index; None when the expert believes the goal reached."""
        o = read_observation(obs)
        codes = Codes(o.num_cubes, o.num_places)
        if self._pending is not None and not o.holding:  # the placement it commanded is done
            cube, xyz = self._pending
            self.memory[cube] = xyz
        self._pending = None
        planner = planner_for(codes, o.goal)
        columns = None
        for optimistic in ((False,) if self.refuted else (True, False)):
            belief, columns = self._belief(o, codes, optimistic)
            step = planner.next_step(belief)
            if step is not None:
                break
            self.refuted = True
        if step is None:
            # The belief says done, yet the episode goes on, so it is wrong somewhere: grasp a tower
            # top the camera does not see now (a dropped-out frame left its memory unconfirmed).
            tops = [max(col["levels"].items())[1] for col in columns]
            suspect = next((c for c in tops if not o.seen[c]), None)
            if suspect is None or o.holding:
                return None
            step = (PICK, suspect)
        if step[0] != PICK and o.held >= 0:
            xyz = self._target_xyz(step, o, columns)
            self._pending = None if xyz is None else (o.held, xyz)
        return action_index(step, codes)

    # ---- the belief ----------------------------------------------------------------------------
    def _positions(self, o) -> dict[int, np.ndarray]:
        pos = {}
        for c in range(o.num_cubes):
            if c == o.held:
                self.memory.pop(c, None)
                continue
            if o.seen[c]:
                pos[c] = o.pos[c]
                self.memory.pop(c, None)
            elif c in self.memory:
                pos[c] = self.memory[c]
            elif o.known[c]:
                pos[c] = o.pos[c]
        return pos

    def _belief(self, o, codes: Codes, optimistic: bool) -> tuple[RState, list]:
        pos = self._positions(o)
        cubes = sorted(pos, key=lambda c: pos[c][2])
        xyz_all = np.array([pos[c] for c in cubes]).reshape(-1, 3)
        at = places_at_xy(xyz_all, o.num_places).tolist()
        levels = np.clip(np.rint((xyz_all[:, 2] - g.CUBE_HALF_SIZE) / (2 * g.CUBE_HALF_SIZE)), 0,
                         MAX_TOWER_HEIGHT - 1).astype(int).tolist()
        tol2 = g.STACK_XY_TOL ** 2
        columns: list[dict] = []  # {"place": k or -1, "xy": (x, y), "levels": {level: cube}}
        for c, k, (x, y, _), level in zip(cubes, at, xyz_all.tolist(), levels):
            col = next((col for col in columns if (k >= 0 and col["place"] == k) or
                        (k < 0 and col["place"] < 0 and (x - col["xy"][0]) ** 2 + (y - col["xy"][1]) ** 2 <= tol2)), None)
            if col is None:
                col = {"place": k, "xy": (x, y), "levels": {}}
                columns.append(col)
            while level in col["levels"]:
                level += 1
            col["levels"][level] = c
        pool = [c for c in range(o.num_cubes) if c not in pos and c != o.held]
        goal = o.goal
        for col in sorted(columns, key=lambda col: -max(col["levels"])):
            top = max(col["levels"])
            for level in range(top - 1, -1, -1):  # the gaps, top down
                if level in col["levels"] or not pool:
                    continue
                above = col["levels"].get(level + 1)
                wanted = codes.cube_of(goal[above]) if above is not None else -1
                if optimistic:
                    pick = wanted if wanted in pool else pool[0]
                else:
                    pick = next((c for c in pool if c != wanted), pool[0])
                pool.remove(pick)
                col["levels"][level] = pick
        if pool and columns:  # more hidden cubes than gaps (a noisy frame): under the tallest column
            col = max(columns, key=lambda col: len(col["levels"]))
            col["levels"] = {i + len(pool): c for i, c in enumerate(col["levels"][lv] for lv in sorted(col["levels"]))}
            col["levels"].update({i: c for i, c in enumerate(pool)})
            pool = []
        supports = [codes.table] * o.num_cubes
        for col in columns:
            stack = [col["levels"][lv] for lv in sorted(col["levels"])]
            supports[stack[0]] = codes.at_place(col["place"]) if col["place"] >= 0 else codes.table
            for lower, upper in zip(stack[:-1], stack[1:]):
                supports[upper] = codes.on_cube(lower)
        for c in pool:
            supports[c] = codes.table
        if o.held >= 0:
            supports[o.held] = codes.held
        return RState(tuple(supports), o.held), columns

    def _target_xyz(self, step, o, columns) -> Optional[np.ndarray]:
        """Where the held cube will stand after the placement ``step`` (its memory of it)."""
        primitive, target = step
        if primitive == PLACE_AT:
            return np.array([*PLACES_XY[target], g.CUBE_HALF_SIZE])
        if primitive == PLACE_ON:
            for col in columns:
                for level, c in col["levels"].items():
                    if c == target:
                        base = PLACES_XY[col["place"]] if col["place"] >= 0 else col["xy"]
                        return np.array([base[0], base[1], g.CUBE_HALF_SIZE * (3 + 2 * level)])
        return None  # put_down: the spot is the primitive's choice; the camera sees it there


# ---- episodes ------------------------------------------------------------------------------------
def run_rearrange_episode(env: gym.Env, seed: int, expert: Optional[RearrangeExpert] = None) -> EpisodeRecord:
    """One expert episode in a ``DTHRL-Rearrange-v0`` env."""
    expert = expert or RearrangeExpert()
    expert.reset()
    obs, info = env.reset(seed=seed)
    record = EpisodeRecord(seed, False, 0, info["optimal_plan_length"], 0, [], [])
    while True:
        action = expert.act(obs)
        if action is None:
            record.failure = "the expert believes the goal reached but the task reports no success"
            break
        obs, _, terminated, truncated, info = env.step(action)
        record.actions.append(int(action))
        record.durations.append(info["duration"])
        record.macro_steps += 1
        record.low_level_steps += info["duration"]
        if not info["primitive_success"]:
            injected = " (injected)" if info["injected"] else ""
            record.primitive_failures.append(f"{info['macro_action']}: {info['failure_reason']}{injected}")
        if info["disturbed"]:
            record.disturbances.append(f"{info['macro_action']}: {len(info['disturbed'])}")
        record.hidden_misplaced = int(info["hidden_misplaced"])
        if info["success"]:
            record.success = True
            break
        if terminated:
            record.failure = "a cube was lost (fail)"
            break
        if truncated:
            record.failure = "macro-step limit reached"
            break
    return record


_WORKER: dict = {}


def _init_worker(backend: str, env_kwargs: dict) -> None:
    _close_worker()
    _WORKER["env"] = gym.make("DTHRL-Rearrange-v0", backend=backend, disable_env_checker=True, **env_kwargs)
    _WORKER["expert"] = RearrangeExpert()


def _episode(seed: int) -> EpisodeRecord:
    return run_rearrange_episode(_WORKER["env"], seed, _WORKER["expert"])


def _close_worker() -> None:
    if "env" in _WORKER:
        _WORKER.pop("env").close()


def failures_by_primitive(records: Iterable[EpisodeRecord]) -> dict[str, Counter]:
    """Primitive name -> Counter of its failure reasons over ``records``."""
    return _by_primitive(entry for r in records for entry in r.primitive_failures)


def disturbances_by_primitive(records: Iterable[EpisodeRecord]) -> dict[str, Counter]:
    """Primitive name -> Counter of how many cubes each of its disturbing executions moved
    (``EpisodeRecord.disturbances``): {"pick": {"1": 3, "5": 1}} is 4 picks that moved others."""
    return _by_primitive(entry for r in records for entry in r.disturbances)


def _by_primitive(entries: Iterable[str]) -> dict[str, Counter]:
    out: dict[str, Counter] = {}
    for entry in entries:
        macro, what = entry.split(": ", 1)
        out.setdefault(macro.split("(")[0], Counter())[what] += 1
    return out


def run_rearrange_expert(num_cubes: int = 8, backend: str = "symbolic", episodes: int = 20, seed: int = 0,
                         progress: bool = True, seeds: Optional[Iterable[int]] = None, workers: Workers = 1,
                         **env_kwargs) -> tuple[ExpertReport, list[EpisodeRecord]]:
    """The expert on ``episodes`` consecutive seeds from ``seed`` (``env_kwargs``: ``num_places``,
    ``state``, ``perception``, ``structure``, ``failure_probs``); records in seed order."""
    from tqdm import tqdm

    seeds = list(seeds) if seeds is not None else list(range(seed, seed + episodes))
    env_kwargs = {"num_cubes": num_cubes, **env_kwargs}
    gym.make("DTHRL-Rearrange-v0", backend=backend, disable_env_checker=True, **env_kwargs).close()  # bad input: here
    records: list[EpisodeRecord] = []
    bar = tqdm(total=len(seeds), desc=f"expert rearrange/{backend} N={num_cubes}", unit="ep", disable=not progress,
               leave=False)
    start = time.perf_counter()
    try:
        for r in executor_of(workers).map(_init_worker, (backend, env_kwargs), _episode, seeds, close=_close_worker):
            records.append(r)
            bar.update()
            bar.set_postfix(success=f"{sum(x.success for x in records)}/{len(records)}")
    finally:
        bar.close()
    order = {s: i for i, s in enumerate(seeds)}
    records.sort(key=lambda r: order[r.seed])
    return summarize("rearrange", backend, records, time.perf_counter() - start), records
