"""Planners of the rearrangement family over its symbolic model (``policies.core.rearrange``).

Three, all in macro-steps (a pick and a place are two):

- :func:`astar_plan`: A* over every macro-action of the vocabulary with an admissible heuristic
  (2 per cube not in its final position, 1 for a held one): exact by construction. Its cost grows
  quickly with N; it is the reference the others are checked against (``tests/test_rearrange.py``:
  breadth-first search agrees with it at N = 3-4; it is used up to N = 6).
- :class:`MovePlanner` (the expert's planner): A* over *moves* (a pick and its place) in the space
  that blocks-world theory says holds an optimal plan (Gupta & Nau 1992): a cube that can go to its
  final position goes there at once (a constructive move; any one of them starts an optimal plan),
  and a cube moved otherwise goes to the free table. With no constructive move the search branches
  over which tower top to put on the table. Measured equal to :func:`astar_plan` on every instance
  checked (100 random episodes each at N = 3-6, 30 at N = 7: ``python -m
  policies.core.rearrange_planner --check``); it plans N = 10 in milliseconds, distances cached
  per goal.
- :func:`greedy_moves`: the same constructive-first rule with a fixed choice where it would branch
  (the tower top whose tower hides the soonest-needed cube); its excess over the optimum is printed by
  ``python -m policies.core.rearrange_planner --excess``.

"Final position" (:func:`final_flags`): a cube rests on its goal support (or, free in the goal, is
in no goal tower's way) and everything below it is final. All of it is a pure function of the
symbolic state and the goal.
"""

from __future__ import annotations

import heapq
from collections import deque
from functools import lru_cache
from typing import Optional, Sequence

from policies.core.macro_actions import PICK, PLACE_AT, PLACE_ON, PUT_DOWN
from policies.core.rearrange import (
    Codes,
    RState,
    get_rearrange_task,
    goal_reached,
    inapplicable_reason,
    transition,
)

Move = tuple[int, int]
"""(cube, destination support code): a pick of the cube and its placement there."""


def final_flags(supports: Sequence[int], goal: Sequence[int], codes: Codes) -> list[bool]:
    """(N,) whether each cube is in its final position: not held; on its goal support (a free cube:
    anywhere that no goal tower needs: not on a place a goal tower stands on, not on a cube another
    cube must rest on); and everything below it final."""
    n, any_code, held, off = codes.n, codes.any, codes.held, codes.off
    wanted = set(goal)
    wanted.discard(any_code)
    wanted.discard(codes.table)  # bases and cubes some cube must end on (the table has room)
    out: list = [None] * n
    for c in range(n):
        if out[c] is not None:
            continue
        chain = [c]  # c and the cubes below it whose answer is still open
        while True:
            s = supports[chain[-1]]
            below = s - 1 if 1 <= s <= n else -1
            if below < 0 or out[below] is not None:
                break
            chain.append(below)
        ok_below = True if below < 0 else out[below]
        for cube in reversed(chain):
            s, gs = supports[cube], goal[cube]
            if s == held or s == off:
                ok = False
            elif gs != any_code:
                ok = s == gs
            else:
                ok = s not in wanted
            ok_below = out[cube] = ok and ok_below
    return out


def lower_bound(sym: RState, goal: Sequence[int], codes: Codes) -> int:
    """Macro-steps at least still needed: 2 per cube not final (a pick and a place), 1 if it is held."""
    flags = final_flags(sym.supports, goal, codes)
    return sum(2 - (c == sym.held) for c, f in enumerate(flags) if not f)


# ---- the reference: A* over every macro-action ---------------------------------------------------
def astar_plan(sym: RState, goal: Sequence[int], codes: Codes, max_expansions: int = 2_000_000) -> Optional[list[int]]:
    """A shortest macro-plan (vocabulary indices) from ``sym``; None if the goal is unreachable
    (or ``max_expansions`` ran out: RuntimeError)."""
    actions = get_rearrange_task(codes.n, codes.p).vocabulary
    start_h = lower_bound(sym, goal, codes)
    heap = [(start_h, 0, 0, sym)]
    best, parent, tie, closed = {sym: 0}, {}, 1, set()
    while heap:
        _, cost, _, s = heapq.heappop(heap)
        if s in closed:
            continue
        closed.add(s)
        if goal_reached(s, goal, codes):
            plan = []
            while s in parent:
                s, a = parent[s]
                plan.append(a)
            return plan[::-1]
        if len(closed) > max_expansions:
            raise RuntimeError(f"A* gave up after {max_expansions} states")
        for a in actions:
            if inapplicable_reason(s, a, codes) is None:
                nxt = transition(s, a, codes)
                if cost + 1 < best.get(nxt, 1 << 30):
                    best[nxt], parent[nxt] = cost + 1, (s, a.index)
                    heapq.heappush(heap, (cost + 1 + lower_bound(nxt, goal, codes), cost + 1, tie, nxt))
                    tie += 1
    return None


def bfs_plan_length(sym: RState, goal: Sequence[int], codes: Codes) -> Optional[int]:
    """Breadth-first search over every macro-action: the brute force (small N only)."""
    actions = get_rearrange_task(codes.n, codes.p).vocabulary
    seen, frontier = {sym: 0}, deque([sym])
    while frontier:
        s = frontier.popleft()
        if goal_reached(s, goal, codes):
            return seen[s]
        for a in actions:
            if inapplicable_reason(s, a, codes) is None:
                nxt = transition(s, a, codes)
                if nxt not in seen:
                    seen[nxt] = seen[s] + 1
                    frontier.append(nxt)
    return None


# ---- the reduced move space ----------------------------------------------------------------------
def _final_target(cube: int, supports: Sequence[int], flags: Sequence[bool], goal: Sequence[int],
                  codes: Codes) -> Optional[int]:
    """The support code where ``cube`` (clear, not final) would be final now, or None."""
    gs = goal[cube]
    if gs == codes.any or gs == codes.table:
        return codes.table
    if (k := codes.place_of(gs)) >= 0:
        return gs if codes.at_place(k) not in supports else None
    below = codes.cube_of(gs)
    if below == cube or not flags[below] or codes.on_cube(below) in supports:
        return None
    return gs


def move_options(supports: Sequence[int], goal: Sequence[int], codes: Codes) -> tuple[Optional[Move], list[Move]]:
    """(a constructive move or None, the non-constructive moves to the table) of a state with the
    hand empty. The constructive move is the lowest cube's; the others are every clear, non-final
    cube that does not already lie on the free table."""
    flags = final_flags(supports, goal, codes)
    on = {codes.cube_of(s) for s in supports}
    clear = [c for c in range(codes.n) if c not in on and not flags[c] and supports[c] != codes.off]
    for c in clear:
        target = _final_target(c, supports, flags, goal, codes)
        if target is not None:
            return (c, target), []
    return None, [(c, codes.table) for c in clear if supports[c] != codes.table]


def _apply(supports: tuple[int, ...], move: Move) -> tuple[int, ...]:
    s = list(supports)
    s[move[0]] = move[1]
    return tuple(s)


class MovePlanner:
    """Exact plans (macro-steps) in the reduced move space (module docstring), cached per goal.

    Args:
        codes: the scene's support codes. goal: (N,) the goal's support codes.
    """

    def __init__(self, codes: Codes, goal: Sequence[int]):
        self.codes, self.goal = codes, tuple(goal)
        self._moves_to_go: dict[tuple[int, ...], int] = {}
        self._next: dict[tuple[int, ...], Optional[Move]] = {}
        self.expanded = 0

    def _search(self, start: tuple[int, ...]) -> None:
        codes, goal = self.codes, self.goal

        known = self._moves_to_go

        def h(s):  # moves: exact where known, else one per cube not final (admissible, consistent)
            d = known.get(s)
            return sum(not f for f in final_flags(s, goal, codes)) if d is None else d

        heap, best, parent, tie, closed = [(h(start), 0, 0, start)], {start: 0}, {}, 1, set()
        while heap:
            _, cost, _, s = heapq.heappop(heap)
            if s in closed:
                continue
            closed.add(s)
            self.expanded += 1
            rest = known.get(s)
            if rest is not None or goal_reached(RState(s), goal, codes):
                # popped with an exact f (a known distance, or the goal): no other path is shorter
                if rest is None:
                    rest = 0
                    self._moves_to_go[s], self._next[s] = 0, None
                while s in parent:  # every state on the path gets its distance and its next move
                    prev, move = parent[s]
                    rest += 1
                    self._moves_to_go[prev], self._next[prev] = rest, move
                    s = prev
                return
            constructive, others = move_options(s, goal, codes)
            for move in ([constructive] if constructive else others):
                nxt = _apply(s, move)
                if cost + 1 < best.get(nxt, 1 << 30):
                    best[nxt], parent[nxt] = cost + 1, (s, move)
                    heapq.heappush(heap, (cost + 1 + h(nxt), cost + 1, tie, nxt))
                    tie += 1
        raise RuntimeError("no plan in the move space")  # cannot happen: the table takes every cube

    def moves_to_go(self, supports: tuple[int, ...]) -> int:
        if supports not in self._moves_to_go:
            self._search(supports)
        return self._moves_to_go[supports]

    def next_move(self, supports: tuple[int, ...]) -> Optional[Move]:
        self.moves_to_go(supports)
        return self._next[supports]

    def plan_length(self, sym: RState) -> int:
        """Macro-steps of an optimal plan from ``sym`` (a held cube is first placed where it is
        final now, else on the table)."""
        if sym.held >= 0:
            return 1 + self.moves_to_go(_apply(sym.supports, (sym.held, self.place_held(sym)))) * 2
        return 2 * self.moves_to_go(sym.supports)

    def place_held(self, sym: RState) -> int:
        """Where the held cube goes (a support code): where it is final now, else the table."""
        supports = _apply(sym.supports, (sym.held, self.codes.off))  # out of the way of the flags
        flags = final_flags(supports, self.goal, self.codes)
        target = _final_target(sym.held, supports, flags, self.goal, self.codes)
        return self.codes.table if target is None else target

    def next_action(self, sym: RState) -> Optional[int]:
        """The next macro-action (vocabulary index) of an optimal plan; None at the goal."""
        return action_index(self.next_step(sym), self.codes)

    def next_step(self, sym: RState) -> Optional[tuple[str, int]]:
        """(primitive, target) of the next macro-action; None at the goal."""
        if sym.held >= 0:
            return place_step(self.place_held(sym), self.codes)
        move = self.next_move(sym.supports)
        return None if move is None else (PICK, move[0])


@lru_cache(maxsize=512)
def _planner(codes: Codes, goal: tuple[int, ...]) -> MovePlanner:
    return MovePlanner(codes, goal)


def planner_for(codes: Codes, goal: Sequence[int]) -> MovePlanner:
    """The :class:`MovePlanner` of one goal, shared (the env's optimal lengths and the expert's
    replanning reuse every distance found before)."""
    return _planner(codes, tuple(int(c) for c in goal))


def place_step(code: int, codes: Codes) -> tuple[str, int]:
    """The placement macro-action that puts the held cube on support ``code``."""
    if (c := codes.cube_of(code)) >= 0:
        return PLACE_ON, c
    if (k := codes.place_of(code)) >= 0:
        return PLACE_AT, k
    return PUT_DOWN, 0


def action_index(step: Optional[tuple[str, int]], codes: Codes) -> Optional[int]:
    """The vocabulary index of (primitive, target) (``macro_actions.vocabulary(N, num_places=P)``)."""
    if step is None:
        return None
    primitive, target = step
    n, p = codes.n, codes.p
    return {PICK: target, PLACE_ON: n + target, PLACE_AT: 2 * n + target, PUT_DOWN: 2 * n + p}[primitive]


def greedy_moves(supports: tuple[int, ...], goal: Sequence[int], codes: Codes) -> list[Move]:
    """The heuristic's whole plan (moves) from a state with the hand empty: a constructive move
    whenever there is one, else the tower top above the cube needed soonest (the lowest cube, by
    goal level, that is not final but could be once uncovered) goes to the table."""
    supports, plan = tuple(supports), []
    levels = _goal_levels(goal, codes)
    while not goal_reached(RState(supports), goal, codes):
        constructive, others = move_options(supports, goal, codes)
        if constructive is None:
            flags = final_flags(supports, goal, codes)
            needed = sorted((levels[c], c) for c in range(codes.n) if not flags[c])

            def depth_of_need(move: Move) -> tuple:  # the first needed cube under this top, soonest first
                below, rank = codes.cube_of(supports[move[0]]), 1 << 30
                order = {c: i for i, (_, c) in enumerate(needed)}
                while below >= 0:
                    rank = min(rank, order.get(below, 1 << 30))
                    below = codes.cube_of(supports[below])
                return (rank, move[0])

            constructive = min(others, key=depth_of_need)
        plan.append(constructive)
        supports = _apply(supports, constructive)
    return plan


def _goal_levels(goal: Sequence[int], codes: Codes) -> list[int]:
    levels = [0] * codes.n
    for _ in range(codes.n):
        for c, gs in enumerate(goal):
            if (b := codes.cube_of(gs)) >= 0:
                levels[c] = levels[b] + 1
    return levels


# ---- measurements --------------------------------------------------------------------------------
def _instances(sizes, per_size: int, seed: int):
    import numpy as np

    from policies.core.rearrange import default_num_places, sample_episode

    for n in sizes:
        rng = np.random.default_rng([seed, n])
        for _ in range(per_size):
            episode = sample_episode(rng, n, default_num_places(n))
            yield n, episode


def check_optimal(sizes=(3, 4, 5, 6), per_size: int = 30, seed: int = 0) -> dict[int, tuple[int, int]]:
    """Per N: (instances where :class:`MovePlanner` equals :func:`astar_plan`, instances)."""
    out: dict[int, list[int]] = {}
    for n, ep in _instances(sizes, per_size, seed):
        codes = Codes(n, ep.num_places)
        sym = RState(ep.start.supports())
        exact = len(astar_plan(sym, ep.goal_supports, codes))
        ours = MovePlanner(codes, ep.goal_supports).plan_length(sym)
        hit = out.setdefault(n, [0, 0])
        hit[0] += ours == exact
        hit[1] += 1
    return {n: (a, b) for n, (a, b) in out.items()}


def heuristic_excess(sizes=tuple(range(3, 11)), per_size: int = 200, seed: int = 0) -> dict[int, dict]:
    """Per N: the greedy heuristic's macro-steps against :class:`MovePlanner`'s optimum."""
    out = {}
    for n in sizes:
        rows = []
        for _, ep in _instances((n,), per_size, seed):
            codes = Codes(n, ep.num_places)
            opt = MovePlanner(codes, ep.goal_supports).plan_length(RState(ep.start.supports()))
            rows.append((opt, 2 * len(greedy_moves(ep.start.supports(), ep.goal_supports, codes))))
        excess = [h - o for o, h in rows]
        out[n] = {"instances": len(rows), "mean_optimal": sum(o for o, _ in rows) / len(rows),
                  "min_optimal": min(o for o, _ in rows), "max_optimal": max(o for o, _ in rows),
                  "optimal_share": sum(e == 0 for e in excess) / len(rows),
                  "mean_excess": sum(excess) / len(rows), "max_excess": max(excess),
                  "mean_ratio": sum(h / o for o, h in rows) / len(rows)}
    return out


def main(argv=None) -> int:
    import argparse
    import time

    p = argparse.ArgumentParser(description="the rearrangement planners' optimality and the heuristic's excess")
    p.add_argument("--check", action="store_true", help="move planner vs full A* (default N = 3-6)")
    p.add_argument("--excess", action="store_true", help="greedy heuristic vs the move planner at N = 3-10")
    p.add_argument("--instances", type=int, default=None, help="random episodes per N (30 for --check, 200 for --excess)")
    p.add_argument("--sizes", default="3,4,5,6", help="--check: the N to check, comma-separated (full A* slows past 7)")
    args = p.parse_args(argv)
    if args.check:
        t = time.perf_counter()
        sizes = tuple(int(x) for x in args.sizes.split(","))
        for n, (hit, total) in check_optimal(sizes, per_size=args.instances or 30).items():
            print(f"N={n:2d}  move planner = full A* on {hit}/{total} random episodes")
        print(f"({time.perf_counter() - t:.1f} s)")
    if args.excess:
        t = time.perf_counter()
        print(" N  episodes  optimal mean [min-max]  greedy optimal  mean excess  max excess  mean ratio")
        for n, r in heuristic_excess(per_size=args.instances or 200).items():
            print(f"{n:2d}  {r['instances']:8d}  {r['mean_optimal']:5.1f} [{r['min_optimal']:2d}-{r['max_optimal']:2d}]"
                  f"       {r['optimal_share']:6.1%}  {r['mean_excess']:11.2f}  {r['max_excess']:10d}  {r['mean_ratio']:10.3f}")
        print(f"({time.perf_counter() - t:.1f} s; macro-steps; optimum from the move planner)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
