"""The object-centric abstract state: one layout for scenes of every size.

A fixed maximum of ``MAX_CUBES`` cube tokens and ``MAX_SLOTS`` slot tokens, each with a
``present`` flag (the mask), after a header; ``OBJECT_STATE_DIM`` floats in all, metres and
radians in the table frame. Absent tokens are all zero. Field by field (``CUBE_FIELDS``,
``SLOT_FIELDS``, ``HEADER_FIELDS`` give the slices):

    header      task        2   one-hot task id (0 stack, 1 sort)
                tcp         3   tool centre point x, y, z
                gripper     1   opening (m between the fingers)
                holding     1   1 if a cube is held
    per cube    present     1   1 for the scene's cubes, 0 for padding
                colour      6   one-hot over ``scene.CUBE_COLOURS`` (the cube's identity)
                pose        5   x, y, z, sin(4 yaw), cos(4 yaw) (a cube looks the same every 90 deg)
                support     5   one-hot: on the table, on a cube, in a slot, held, off (fallen)
                support_at 12   one-hot: the cube it rests on (first MAX_CUBES) or its slot (last MAX_SLOTS)
                goal        4   one-hot target: the table, on a cube, in a slot, no requirement
                goal_at    12   one-hot: the target cube or slot, as ``support_at``
    per slot    present     1   1 for the scene's slots
                xy          2   the slot's centre
                container   9   one-hot over ``scene.CONTAINER_KINDS`` (0: no container)

The relations (``support``) are read from the poses with the symbolic model's tolerances
(``policies.core.symbolic.read_symbolic_state``), so a policy need not infer them. The goal is
per object: where each cube must end up, pointing at other tokens rather than at fixed indices.
The 66-float vector of ``policies.core.state`` is the 3-cube view: :func:`from_vector` and
:func:`to_vector` convert both ways, so data and checkpoints made with it keep their meaning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policies.core import geometry as g
from policies.core.macro_actions import MAX_SCENE_CUBES
from policies.core.scene import CONTAINER_KINDS, CUBE_COLOURS, scene_of
from policies.core.state import STATE_BOUND, decode_state, encode_state, one_hot
from policies.core.symbolic import read_symbolic_state

MAX_CUBES = MAX_SLOTS = MAX_SCENE_CUBES  # a scene of N cubes has N slots
SUPPORT_KINDS = ("table", "cube", "slot", "held", "off")
GOAL_KINDS = ("table", "cube", "slot", "any")
POINTER_SIZE = MAX_CUBES + MAX_SLOTS


def layout_fields(sizes: dict[str, int]) -> dict[str, slice]:
    """{name: slice} of consecutive fields of the given sizes, in order (a token's layout)."""
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


HEADER_FIELDS = layout_fields({"task": 2, "tcp": 3, "gripper": 1, "holding": 1})
CUBE_FIELDS = layout_fields({"present": 1, "colour": len(CUBE_COLOURS), "pose": 5, "support": len(SUPPORT_KINDS),
                       "support_at": POINTER_SIZE, "goal": len(GOAL_KINDS), "goal_at": POINTER_SIZE})
SLOT_FIELDS = layout_fields({"present": 1, "xy": 2, "container": len(CONTAINER_KINDS)})
HEADER_DIM = HEADER_FIELDS["holding"].stop
CUBE_TOKEN_DIM = CUBE_FIELDS["goal_at"].stop
SLOT_TOKEN_DIM = SLOT_FIELDS["container"].stop
CUBES_START = HEADER_DIM
SLOTS_START = CUBES_START + MAX_CUBES * CUBE_TOKEN_DIM
OBJECT_STATE_DIM = SLOTS_START + MAX_SLOTS * SLOT_TOKEN_DIM


@dataclass(frozen=True)
class TokenLayout:
    """A token layout as a set model reads it: where the header, the cube tokens and the slot (or
    place) tokens lie in a flat state, their fields, and the padded action layout over them (pick
    0..C-1, place_on 0..C-1, one action per slot token 0..S-1, put_down). The field slices are the
    layout module's own (``HEADER_FIELDS``, ``CUBE_FIELDS``, ``SLOT_FIELDS`` here; the rearrangement
    family's in ``rearrange_observation``): this only names them (``token_layouts.token_layout``).

    Attributes:
        name: ``"objects"`` (this module: stacking and sorting, up to 6 cubes) or ``"rearrange"``.
        header_fields, cube_fields, slot_fields: {name: slice} within the header and one token.
        max_cubes, max_slots: token counts. support_kinds: the ``support`` one-hot's kinds.
        cube_flags: 1-float cube fields a model reads besides pose, support and goal (the camera's
            ``seen`` / ``known``).
        slot_flag, slot_flag_inverted: the slot token's 1-float flag: the first float of that field
            (``1 - it`` if inverted: "has a container" from the container one-hot's "none").
    """

    name: str
    header_fields: dict
    cube_fields: dict
    slot_fields: dict
    max_cubes: int
    max_slots: int
    support_kinds: tuple
    cube_flags: tuple = ()
    slot_flag: str = "container"
    slot_flag_inverted: bool = True

    @property
    def header_dim(self) -> int:
        return max(s.stop for s in self.header_fields.values())

    @property
    def cube_token_dim(self) -> int:
        return max(s.stop for s in self.cube_fields.values())

    @property
    def slot_token_dim(self) -> int:
        return max(s.stop for s in self.slot_fields.values())

    @property
    def cubes_start(self) -> int:
        return self.header_dim

    @property
    def slots_start(self) -> int:
        return self.cubes_start + self.max_cubes * self.cube_token_dim

    @property
    def state_dim(self) -> int:
        return self.slots_start + self.max_slots * self.slot_token_dim

    @property
    def pointer_size(self) -> int:
        return self.max_cubes + self.max_slots

    @property
    def num_tokens(self) -> int:
        """Header, cubes, slots."""
        return 1 + self.pointer_size

    @property
    def num_actions(self) -> int:
        """Actions of the padded layout (what a pointer head scores)."""
        return 2 * self.max_cubes + self.max_slots + 1

    @property
    def put_down_index(self) -> int:
        return self.num_actions - 1

    def padded_table(self, num_cubes: int, num_slots: int) -> np.ndarray:
        """(2 N + S + 1,) int64: the padded index of each macro-action of a scene of ``num_cubes``
        cubes and ``num_slots`` slots or places, in the vocabulary's order (pick, place_on, the
        slot action, put_down)."""
        c = self.max_cubes
        return np.concatenate([np.arange(num_cubes), c + np.arange(num_cubes), 2 * c + np.arange(num_slots),
                               [self.put_down_index]]).astype(np.int64)

    def scene_size(self, state: np.ndarray) -> tuple[int, int]:
        """(cubes, slots) present in a (state_dim,) state."""
        state = np.asarray(state)
        cubes = state[self.cubes_start:self.slots_start].reshape(self.max_cubes, self.cube_token_dim)
        slots = state[self.slots_start:].reshape(self.max_slots, self.slot_token_dim)
        return (int((cubes[:, self.cube_fields["present"].start] > 0.5).sum()),
                int((slots[:, self.slot_fields["present"].start] > 0.5).sum()))


OBJECT_LAYOUT = TokenLayout("objects", HEADER_FIELDS, CUBE_FIELDS, SLOT_FIELDS, MAX_CUBES, MAX_SLOTS, SUPPORT_KINDS)
"""This module's layout (what existing object-centric checkpoints read)."""
def _split_code(scene, code: int, goal: bool) -> tuple[int, int]:
    """(kind index, pointer index or -1) of a support code (``goal``: in ``GOAL_KINDS``)."""
    if code == scene.table:
        return 0, -1
    if (cube := scene.supporting_cube(code)) >= 0:
        return 1, cube
    if (slot := scene.supporting_slot(code)) >= 0:
        return 2, MAX_CUBES + slot
    if goal:
        if code != scene.any:
            raise ValueError(f"goal code {code} is not a goal of a scene of {scene.num_cubes} cubes")
        return 3, -1
    return (3 if code == scene.held else 4), -1


def _join_code(scene, kind: int, pointer: int, goal: bool) -> int:
    if kind == 0:
        return scene.table
    if kind == 1:
        return scene.on_cube(pointer)
    if kind == 2:
        return scene.in_slot(pointer - MAX_CUBES)
    if goal:
        return scene.any
    return scene.held if kind == 3 else scene.off


def encode_objects(task_id: int, cube_pos, cube_yaw, tcp_pos, gripper_opening: float, held: int,
                   slot_containers, goal_supports, slot_xy=None) -> np.ndarray:
    """Build the (OBJECT_STATE_DIM,) float32 object-centric state of a scene of N cubes.

    Args:
        task_id: 0 stack, 1 sort.
        cube_pos: (N, 3) cube centres (m). cube_yaw: (N,) yaw about z (rad).
        tcp_pos: (3,) tool centre point (m). gripper_opening: distance between fingers (m).
        held: index of the held cube, or -1.
        slot_containers: (N,) container type code per slot (``scene.CONTAINER_KINDS``).
        goal_supports: (N,) the goal's support code per cube (``policies.core.scene``).
        slot_xy: (N, 2) slot centres (m); default ``geometry.slots_xy(N)``.
    """
    cube_pos = np.asarray(cube_pos, np.float64)
    n = len(cube_pos)
    scene = scene_of(n)
    if n > MAX_CUBES:
        raise ValueError(f"at most {MAX_CUBES} cubes, got {n}")
    slot_xy = np.asarray(g.slots_xy(n) if slot_xy is None else slot_xy, np.float64)
    slot_containers = np.asarray(slot_containers, np.int64)
    sym = read_symbolic_state(cube_pos, held, slot_containers != 0, slot_xy)
    out = np.zeros(OBJECT_STATE_DIM, np.float32)
    header = out[:HEADER_DIM]
    header[HEADER_FIELDS["task"]] = one_hot([task_id], 2)[0]
    header[HEADER_FIELDS["tcp"]] = tcp_pos
    header[HEADER_FIELDS["gripper"]] = gripper_opening
    header[HEADER_FIELDS["holding"]] = float(held >= 0)
    cubes = out[CUBES_START:SLOTS_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM)
    yaw4 = 4.0 * np.asarray(cube_yaw, np.float64)
    for i in range(n):
        token = cubes[i]
        token[CUBE_FIELDS["present"]] = 1.0
        token[CUBE_FIELDS["colour"]][i] = 1.0
        token[CUBE_FIELDS["pose"]] = [*cube_pos[i], np.sin(yaw4[i]), np.cos(yaw4[i])]
        for field, kinds, code, goal in (("support", SUPPORT_KINDS, sym.supports[i], False),
                                         ("goal", GOAL_KINDS, int(goal_supports[i]), True)):
            kind, pointer = _split_code(scene, code, goal)
            token[CUBE_FIELDS[field]][kind] = 1.0
            if pointer >= 0:
                token[CUBE_FIELDS[field + "_at"]][pointer] = 1.0
    slots = out[SLOTS_START:].reshape(MAX_SLOTS, SLOT_TOKEN_DIM)
    for k in range(n):
        slots[k, SLOT_FIELDS["present"]] = 1.0
        slots[k, SLOT_FIELDS["xy"]] = slot_xy[k]
        slots[k, SLOT_FIELDS["container"]] = one_hot([slot_containers[k]], len(CONTAINER_KINDS))[0]
    return np.clip(out, -STATE_BOUND, STATE_BOUND)


@dataclass(frozen=True)
class ObjectState:
    """An object-centric state split into tokens and masks (what a set or pointer model reads)."""

    header: np.ndarray  # (HEADER_DIM,)
    cubes: np.ndarray  # (MAX_CUBES, CUBE_TOKEN_DIM)
    slots: np.ndarray  # (MAX_SLOTS, SLOT_TOKEN_DIM)

    @property
    def cube_mask(self) -> np.ndarray:
        """(MAX_CUBES,) bool: the scene's cubes."""
        return self.cubes[:, CUBE_FIELDS["present"]][:, 0] > 0.5

    @property
    def slot_mask(self) -> np.ndarray:
        return self.slots[:, SLOT_FIELDS["present"]][:, 0] > 0.5

    @property
    def num_cubes(self) -> int:
        return int(self.cube_mask.sum())

    @property
    def task_id(self) -> int:
        return int(self.header[HEADER_FIELDS["task"]].argmax())

    @property
    def tcp_pos(self) -> np.ndarray:
        return self.header[HEADER_FIELDS["tcp"]].astype(np.float64)

    @property
    def gripper_opening(self) -> float:
        return float(self.header[HEADER_FIELDS["gripper"]][0])

    @property
    def held(self) -> int:
        supports = self.cubes[: self.num_cubes, CUBE_FIELDS["support"]].argmax(-1)
        held = np.flatnonzero(supports == SUPPORT_KINDS.index("held"))
        return int(held[0]) if len(held) else -1

    def _codes(self, field: str, goal: bool) -> np.ndarray:
        scene = scene_of(self.num_cubes)
        kinds = self.cubes[: self.num_cubes, CUBE_FIELDS[field]].argmax(-1)
        pointers = self.cubes[: self.num_cubes, CUBE_FIELDS[field + "_at"]].argmax(-1)
        return np.array([_join_code(scene, int(k), int(p), goal) for k, p in zip(kinds, pointers)], np.int64)

    @property
    def goal_supports(self) -> np.ndarray:
        """(N,) the goal's support code per cube."""
        return self._codes("goal", goal=True)

    @property
    def supports(self) -> np.ndarray:
        """(N,) each cube's support code now (held and off included)."""
        return self._codes("support", goal=False)

    @property
    def cube_pos(self) -> np.ndarray:
        return self.cubes[: self.num_cubes, CUBE_FIELDS["pose"]][:, :3].astype(np.float64)

    @property
    def cube_yaw(self) -> np.ndarray:
        pose = self.cubes[: self.num_cubes, CUBE_FIELDS["pose"]].astype(np.float64)
        return np.arctan2(pose[:, 3], pose[:, 4]) / 4.0

    @property
    def slot_containers(self) -> np.ndarray:
        return self.slots[: self.num_cubes, SLOT_FIELDS["container"]].argmax(-1).astype(np.int64)


def split_objects(state: np.ndarray) -> ObjectState:
    """Split a (OBJECT_STATE_DIM,) object-centric state into its tokens."""
    state = np.asarray(state, np.float32)
    if state.shape != (OBJECT_STATE_DIM,):
        raise ValueError(f"an object-centric state has shape ({OBJECT_STATE_DIM},), got {state.shape}")
    return ObjectState(state[:HEADER_DIM].copy(),
                       state[CUBES_START:SLOTS_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM).copy(),
                       state[SLOTS_START:].reshape(MAX_SLOTS, SLOT_TOKEN_DIM).copy())


def from_vector(state: np.ndarray) -> np.ndarray:
    """The object-centric state of a 3-cube abstract state (``policies.core.state``, 66 floats)."""
    s = decode_state(state)
    return encode_objects(s.task_id, s.cube_pos, s.cube_yaw, s.tcp_pos, s.gripper_opening, s.held,
                          s.slot_containers, s.goal_supports)


def to_vector(state: np.ndarray) -> np.ndarray:
    """The 66-float abstract state of a 3-cube object-centric state (``ValueError`` for another
    size: the fixed vector has room for 3 cubes only)."""
    s = split_objects(state)
    if s.num_cubes != g.NUM_CUBES:
        raise ValueError(f"the fixed 66-float state holds 3 cubes; this scene has {s.num_cubes}")
    if s.slot_containers.max(initial=0) >= g.NUM_CONTAINER_TYPES:
        raise ValueError("a container colour of a larger scene has no code in the 66-float state")
    return encode_state(s.task_id, s.cube_pos, s.cube_yaw, s.tcp_pos, s.gripper_opening, s.held, s.slot_containers,
                        s.goal_supports)


def permute_objects(state: np.ndarray, cube_order, slot_order=None) -> np.ndarray:
    """The same scene with its tokens relisted: cube token i of the result is cube
    ``cube_order[i]`` of ``state`` (slot token k: slot ``slot_order[k]``; default unchanged), every
    pointer (``support_at``, ``goal_at``) renumbered to follow. Identity travels with the token
    (its colour), so the result is the same physical scene described in another order: what a
    set model must not care about. Orders cover all ``MAX_CUBES`` / ``MAX_SLOTS`` tokens; one that
    moves padding before a scene's token gives a state for models only (``ObjectState``'s decoding
    reads the scene's tokens first)."""
    s = split_objects(state)
    cube_order = np.asarray(cube_order, np.int64)
    slot_order = np.arange(MAX_SLOTS) if slot_order is None else np.asarray(slot_order, np.int64)
    if sorted(cube_order.tolist()) != list(range(MAX_CUBES)) or sorted(slot_order.tolist()) != list(range(MAX_SLOTS)):
        raise ValueError(f"orders must be permutations of {MAX_CUBES} cube and {MAX_SLOTS} slot tokens")
    pointer_order = np.concatenate([cube_order, MAX_CUBES + slot_order])  # new pointer j reads old pointer order[j]
    cubes = s.cubes[cube_order].copy()
    for field in ("support_at", "goal_at"):
        cubes[:, CUBE_FIELDS[field]] = cubes[:, CUBE_FIELDS[field]][:, pointer_order]
    slots = s.slots[slot_order]
    return np.concatenate([s.header, cubes.reshape(-1), slots.reshape(-1)]).astype(np.float32)


def permute_tokens(state: np.ndarray, layout: TokenLayout, cube_order, slot_order=None) -> np.ndarray:
    """:func:`permute_objects` for any :class:`TokenLayout` (e.g. the rearrangement family's): cube
    token i of the result is cube ``cube_order[i]`` of ``state``, slot (place) token k is
    ``slot_order[k]``, every pointer (``support_at``, ``goal_at``) renumbered to follow. A state for
    models only (the layout's own readers read the scene's tokens first)."""
    state = np.asarray(state, np.float32)
    if state.shape != (layout.state_dim,):
        raise ValueError(f"a {layout.name} state has shape ({layout.state_dim},), got {state.shape}")
    cube_order = np.asarray(cube_order, np.int64)
    slot_order = np.arange(layout.max_slots) if slot_order is None else np.asarray(slot_order, np.int64)
    if (sorted(cube_order.tolist()) != list(range(layout.max_cubes))
            or sorted(slot_order.tolist()) != list(range(layout.max_slots))):
        raise ValueError(f"orders must be permutations of {layout.max_cubes} cube and {layout.max_slots} slot tokens")
    cubes = state[layout.cubes_start:layout.slots_start].reshape(layout.max_cubes, layout.cube_token_dim)[cube_order].copy()
    pointer_order = np.concatenate([cube_order, layout.max_cubes + slot_order])
    for field in ("support_at", "goal_at"):
        cubes[:, layout.cube_fields[field]] = cubes[:, layout.cube_fields[field]][:, pointer_order]
    slots = state[layout.slots_start:].reshape(layout.max_slots, layout.slot_token_dim)[slot_order]
    return np.concatenate([state[:layout.header_dim], cubes.reshape(-1), slots.reshape(-1)]).astype(np.float32)


def with_goal_supports(state: np.ndarray, goal_supports) -> np.ndarray:
    """``state`` (OBJECT_STATE_DIM,) with each of its cubes' goal replaced by ``goal_supports``
    ((N,) support codes of its scene; what hindsight relabelling writes)."""
    out = np.array(state, np.float32)
    s = split_objects(out)
    scene = scene_of(s.num_cubes)
    cubes = out[CUBES_START:SLOTS_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM)
    for i, code in enumerate(goal_supports):
        kind, pointer = _split_code(scene, int(code), goal=True)
        cubes[i, CUBE_FIELDS["goal"]] = 0.0
        cubes[i, CUBE_FIELDS["goal_at"]] = 0.0
        cubes[i, CUBE_FIELDS["goal"].start + kind] = 1.0
        if pointer >= 0:
            cubes[i, CUBE_FIELDS["goal_at"].start + pointer] = 1.0
    return out
