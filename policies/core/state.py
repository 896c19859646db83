"""The abstract state: one fixed-dimension float vector shared by both tasks and both simulators.

Layout (66 floats, metres and radians, table frame; see ``STATE_SLICES``):

    task       [0:2]    one-hot task id (0 stack, 1 sort)
    cubes      [2:17]   per cube (red, green, blue): x, y, z, sin(4*yaw), cos(4*yaw)
                        (a cube looks the same every 90 degrees, hence 4*yaw)
    robot      [17:24]  TCP x, y, z; gripper opening (m, distance between the fingers);
                        held one-hot over the three cubes (all zero when nothing is held)
    containers [24:42]  per slot, one-hot container type (none, red, green, blue, brown, black)
    goal       [42:66]  per cube, one-hot target support (table, on cube 0..2, in slot 0..2, any)

The goal block is the *desired objective state*: it is what the goal embedding of MTGC-DT reads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policies.core.geometry import NUM_CONTAINER_TYPES, NUM_CUBES, NUM_SLOTS, NUM_SUPPORT_CODES

NUM_TASKS = 2
CUBE_FEATURES = 5
ROBOT_FEATURES = 3 + 1 + NUM_CUBES


def _slices() -> dict[str, slice]:
    sizes = {
        "task": NUM_TASKS,
        "cubes": NUM_CUBES * CUBE_FEATURES,
        "robot": ROBOT_FEATURES,
        "containers": NUM_SLOTS * NUM_CONTAINER_TYPES,
        "goal": NUM_CUBES * NUM_SUPPORT_CODES,
    }
    out, start = {}, 0
    for name, size in sizes.items():
        out[name] = slice(start, start + size)
        start += size
    return out


STATE_SLICES: dict[str, slice] = _slices()
STATE_DIM: int = STATE_SLICES["goal"].stop
STATE_BOUND = 5.0
"""Every entry lies in [-STATE_BOUND, STATE_BOUND]: positions (m) are clipped there (a cube 5 m
from the table is lost either way); all other entries are within [-1, 1] or [0, 0.1]."""


def length_scales(unit: float) -> np.ndarray:
    """(STATE_DIM,) float32: 1 / ``unit`` (m) on every length (cube and TCP positions, the gripper
    opening), 1 elsewhere. Multiplying a state by it expresses lengths in ``unit``s, so that a
    network reading the raw vector sees a cube's height above the table (the only cue that it
    rests on another cube) as 1 instead of 0.04."""
    scale = np.ones(STATE_DIM, dtype=np.float32)
    cubes = np.arange(STATE_SLICES["cubes"].start, STATE_SLICES["cubes"].stop).reshape(NUM_CUBES, CUBE_FEATURES)
    scale[cubes[:, :3].reshape(-1)] = 1.0 / unit
    scale[STATE_SLICES["robot"].start:STATE_SLICES["robot"].start + 4] = 1.0 / unit
    return scale


def one_hot(codes, size: int) -> np.ndarray:
    """(n,) integer codes -> (n, size) float32 one-hot."""
    codes = np.asarray(codes, dtype=np.int64)
    out = np.zeros((len(codes), size), dtype=np.float32)
    out[np.arange(len(codes)), codes] = 1.0
    return out


def encode_state(
    task_id: int,
    cube_pos: np.ndarray,
    cube_yaw: np.ndarray,
    tcp_pos: np.ndarray,
    gripper_opening: float,
    held: int,
    slot_containers,
    goal_supports,
) -> np.ndarray:
    """Build the (STATE_DIM,) float32 abstract state.

    Args:
        task_id: 0 stack, 1 sort.
        cube_pos: (3, 3) cube centres (m). cube_yaw: (3,) yaw about z (rad).
        tcp_pos: (3,) tool centre point (m). gripper_opening: distance between fingers (m).
        held: index of the held cube, or -1.
        slot_containers: (3,) container type code per slot. goal_supports: (3,) support code per cube.
    """
    state = np.zeros(STATE_DIM, dtype=np.float32)
    state[STATE_SLICES["task"]] = one_hot([task_id], NUM_TASKS)[0]
    yaw4 = 4.0 * np.asarray(cube_yaw, dtype=np.float64)
    cubes = np.concatenate([np.asarray(cube_pos, np.float64), np.sin(yaw4)[:, None], np.cos(yaw4)[:, None]], 1)
    state[STATE_SLICES["cubes"]] = cubes.reshape(-1)
    held_onehot = np.zeros(NUM_CUBES, dtype=np.float32)
    if held >= 0:
        held_onehot[held] = 1.0
    state[STATE_SLICES["robot"]] = np.concatenate([np.asarray(tcp_pos, np.float64), [gripper_opening], held_onehot])
    state[STATE_SLICES["containers"]] = one_hot(slot_containers, NUM_CONTAINER_TYPES).reshape(-1)
    state[STATE_SLICES["goal"]] = one_hot(goal_supports, NUM_SUPPORT_CODES).reshape(-1)
    return np.clip(state, -STATE_BOUND, STATE_BOUND)


@dataclass(frozen=True)
class DecodedState:
    """The abstract state split into named, shaped fields (inverse of :func:`encode_state`)."""

    task_id: int
    cube_pos: np.ndarray  # (3, 3) m
    cube_yaw: np.ndarray  # (3,) rad, modulo pi/2
    tcp_pos: np.ndarray  # (3,) m
    gripper_opening: float  # m
    held: int  # -1 when nothing is held
    slot_containers: np.ndarray  # (3,) container type codes
    goal_onehot: np.ndarray  # (3, 8)

    @property
    def goal_supports(self) -> np.ndarray:
        return self.goal_onehot.argmax(-1)

    @property
    def slot_has_container(self) -> np.ndarray:
        return self.slot_containers != 0


def decode_state(state: np.ndarray) -> DecodedState:
    """Split a (STATE_DIM,) abstract state into its fields."""
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (STATE_DIM,):
        raise ValueError(f"abstract state must have shape ({STATE_DIM},), got {state.shape}")
    cubes = state[STATE_SLICES["cubes"]].reshape(NUM_CUBES, CUBE_FEATURES)
    robot = state[STATE_SLICES["robot"]]
    held_onehot = robot[4:]
    return DecodedState(
        task_id=int(state[STATE_SLICES["task"]].argmax()),
        cube_pos=cubes[:, :3].copy(),
        cube_yaw=np.arctan2(cubes[:, 3], cubes[:, 4]) / 4.0,
        tcp_pos=robot[:3].copy(),
        gripper_opening=float(robot[3]),
        held=int(held_onehot.argmax()) if held_onehot.max() > 0.5 else -1,
        slot_containers=state[STATE_SLICES["containers"]].reshape(NUM_SLOTS, NUM_CONTAINER_TYPES).argmax(-1),
        goal_onehot=state[STATE_SLICES["goal"]].reshape(NUM_CUBES, NUM_SUPPORT_CODES).copy(),
    )
