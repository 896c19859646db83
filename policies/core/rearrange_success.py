"""The rearrangement family's success and shaped reward from cube positions: what a simulator's
evaluate reads (ManiSkill's and robosuite's ``RearrangeCubes``, the scene reader of
``rearrange_scene``). Plain arithmetic, so NumPy arrays and batched torch tensors both work; the
family's codes, places and tolerances are ``policies.core.rearrange``'s."""

from __future__ import annotations

import numpy as np

from policies.core import geometry as g
from policies.core import rearrange as r


def support_relations(cube_pos, num_places: int):
    """Which support relations hold for each cube, in this family's code order.

    Plain arithmetic on top of ``geometry.relation_matrix``, as that is, so NumPy arrays and
    batched torch tensors both work.

    Args:
        cube_pos: (..., N, 3) cube centres in the table frame (m).
        num_places: P.

    Returns:
        (..., N, 1 + N + P + 1) bool: [on the free table, on cube 0..N-1, at place 0..P-1, any].
        "At place k" means resting on the table (``REST_Z_TOL``) with the centre within
        ``rearrange.PLACE_XY_TOL`` of the place's centre; "on the free table" is on the table at no place.
    """
    n = cube_pos.shape[-2]
    no_bins = abs(cube_pos[..., 0, :1]) < 0  # (..., 1) all False: no containers
    rel = g.relation_matrix(cube_pos, no_bins, r.PLACES_XY[:1])  # [table, cubes, slot (never), any]
    x, y, z = cube_pos[..., 0], cube_pos[..., 1], cube_pos[..., 2]
    on_table = rel[..., 0]
    at = [on_table & (((x - px) ** 2 + (y - py) ** 2) ** 0.5 <= r.PLACE_XY_TOL) for px, py in r.PLACES_XY[:num_places]]
    at_any = at[0]
    for a in at[1:]:
        at_any = at_any | a
    always = abs(z) >= 0
    return _stack_last([on_table & ~at_any, *[rel[..., 1 + j] for j in range(n)], *at, always])


def _stack_last(xs):
    """``np.stack`` or ``torch.stack`` along a new last axis, whichever matches the inputs."""
    if isinstance(xs[0], np.ndarray):
        return np.stack(xs, -1)
    import torch  # only reached with torch inputs

    return torch.stack(xs, -1)


def goal_relations_met(cube_pos, goal_supports, num_places: int):
    """(..., N) bool: cube c's goal relation holds (``support_relations``); True where its goal is
    ``any``. ``cube_pos``: (..., N, 3) m, table frame; ``goal_supports``: (N,) codes."""
    codes = r.Codes(cube_pos.shape[-2], num_places)
    rel = support_relations(cube_pos, num_places)
    return _stack_last([rel[..., c, codes.any if gs == codes.any else int(gs)] for c, gs in enumerate(goal_supports)])


def geometric_success(cube_pos, grasped, goal_supports, num_places: int):
    """The card's success from positions: every goal relation holds (``goal_relations_met``) and
    no cube is grasped (``grasped``: (..., N) bool). ``goal_supports``: (N,) codes. A simulator
    adds "every cube static". Returns (...,) bool."""
    met = goal_relations_met(cube_pos, goal_supports, num_places)
    ok = ~grasped[..., 0] & met[..., 0]
    for c in range(1, grasped.shape[-1]):
        ok = ok & ~grasped[..., c] & met[..., c]
    return ok


def shaped_reward(cube_pos, grasped, goal_supports, num_places: int, success):
    """The family's shaped reward in [0, 1]: (ungrasped cubes whose goal relation holds + success) /
    (N + 1), so 1 exactly on success. For tools that ask for a dense reward (robosuite's playback
    passes ``reward_shaping=True``); the learners use the sparse one. ``grasped``: (..., N) bool;
    ``success``: (...,) bool."""
    met = goal_relations_met(cube_pos, goal_supports, num_places) & ~grasped
    n = met.shape[-1]
    return (met.sum(-1) + success) / (n + 1)
