"""Perception mode: a cube's position from a simulated RGB-D camera instead of the simulator state.

Each backend renders one frame of each perception camera (two, one on each side of the table;
poses and lens in ``policies.core.geometry``: ``PERCEPTION_CAMERA_*``) as an :class:`RGBDFrame`: depth,
per-pixel segmentation and the camera's calibration. The rest is here once:

1. the cube's pixels (segmentation) are back-projected through the pinhole model with their depth
   and moved into the table frame (``cam_to_table``): points on the cube's visible faces;
2. the highest of them form its top face (the camera looks down on the table, so the top face is
   seen whole unless something covers it); the centroid of the top face gives x and y, its height
   minus half a cube gives z;
3. the views that see the top face (well) are averaged.

The centroid of all visible points would sit ~1 cm off the centre towards the camera (only the
faces turned to it are seen); the top face does not have that bias.

Camera convention (OpenCV): x right, y down, z forward along the optical axis; depth is the z
coordinate of the surface point in that frame (m).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np

from policies.core import geometry as g
from policies.core.sensor_noise import SENSOR_NOISE, SensorNoise  # noqa: F401 (this module gave them first)

PERCEPTION_MODES = ("state", "camera", "camera_noise_low", "camera_noise_high")
"""Where the primitives read their target cube: the simulator's state, the RGB-D cameras, or the
cameras through ``SENSOR_NOISE`` (the noisy-perception setting)."""
TOP_FACE_BAND = 0.001
"""Points within this height (m) of a cube's highest visible point count as its top face: above
the depth noise (~0.3 mm in height from 1 mm depth steps) and below most of the side faces."""
MIN_TOP_PIXELS = 8
"""Fewer top-face pixels than this: the cube counts as not visible."""
MIN_TOP_SPREAD = 0.004
"""Smallest standard deviation (m) of the top-face points along any horizontal direction: a face
seen at least ~1.4 cm wide. When another cube covers the top face, the highest visible points are
a thin strip along the top of a side face, which this rejects."""
MIN_TOP_AREA = 0.4 * (2 * g.CUBE_HALF_SIZE) ** 2
"""m^2 (6.4 cm^2, 40 % of the face): the least top-face area a view must see for the rearrangement
observation (``estimate_cube_poses``) to count the cube as seen. A covered cube seen from a corner
shows its top edges on two side faces, an L-shaped strip whose spread ``MIN_TOP_SPREAD`` accepts;
measured in RearrangeCubes-v1 (10 cubes, seeds 0-5, both cameras, at rest), such strips covered at
most 3.8 cm^2, the top faces of clear cubes 8.9 cm^2 or more in 95 % of views (median 16.3)."""


def uses_camera(perception: str) -> bool:
    """Whether perception mode ``perception`` (``PERCEPTION_MODES``) renders the perception cameras."""
    return perception != "state"


@dataclass
class RGBDFrame:
    """One frame of the perception camera.

    Attributes:
        depth: (H, W) float depth (m) along the optical axis; 0 or inf where there is no surface.
        segmentation: (H, W) int, the id of the object seen in each pixel.
        cube_ids: the segmentation id of each cube (``geometry.CUBE_NAMES`` order).
        intrinsic: (3, 3) pinhole matrix K (pixels).
        cam_to_table: (4, 4) rigid transform from the camera frame (OpenCV) to the table frame.
        rgb: (H, W, 3) uint8 colour image, when the backend renders it.
    """

    depth: np.ndarray
    segmentation: np.ndarray
    cube_ids: tuple
    intrinsic: np.ndarray
    cam_to_table: np.ndarray
    rgb: Optional[np.ndarray] = None


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) camera-to-table transform of a camera at ``eye`` looking at ``target`` (m), OpenCV
    axes: z towards the target, x to the right of the image, y down."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, forward], axis=1)
    pose[:3, 3] = eye
    return pose


def intrinsic_from_fovy(fovy: float, width: int, height: int) -> np.ndarray:
    """(3, 3) pinhole matrix of square pixels with vertical field of view ``fovy`` (rad), the
    principal point at the image centre."""
    f = (height / 2) / np.tan(fovy / 2)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def perception_camera_poses() -> list[np.ndarray]:
    """(4, 4) camera-to-table transforms of the perception cameras (``geometry.PERCEPTION_CAMERA_*``)."""
    return [look_at(eye, g.PERCEPTION_CAMERA_TARGET) for eye in g.PERCEPTION_CAMERA_EYES]


def backproject_camera(depth: np.ndarray, intrinsic: np.ndarray, mask: Optional[np.ndarray] = None) -> np.ndarray:
    """(N, 3) camera-frame points (m) of the pixels in ``mask`` with a finite, positive depth.

    Pixel (u, v) samples the image at its centre, (u + 0.5, v + 0.5) in K's coordinates."""
    depth = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= mask
    v, u = np.nonzero(valid)
    z = depth[v, u]
    fx, fy, cx, cy = intrinsic[0, 0], intrinsic[1, 1], intrinsic[0, 2], intrinsic[1, 2]
    return np.stack([(u + 0.5 - cx) / fx * z, (v + 0.5 - cy) / fy * z, z], axis=1)


def to_table(camera_points: np.ndarray, cam_to_table: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 3) table-frame points (m)."""
    return camera_points @ cam_to_table[:3, :3].T + cam_to_table[:3, 3]


def backproject(depth: np.ndarray, intrinsic: np.ndarray, cam_to_table: np.ndarray, mask: Optional[np.ndarray] = None) -> np.ndarray:
    """(N, 3) table-frame points (m) of the pixels in ``mask`` with a finite, positive depth."""
    return to_table(backproject_camera(depth, intrinsic, mask), cam_to_table)


def corrupt(frame: RGBDFrame, noise: SensorNoise, rng: np.random.Generator) -> RGBDFrame:
    """``frame`` as ``noise``'s sensor would have returned it (a new frame; ``frame`` is kept)."""
    depth = np.asarray(frame.depth, dtype=np.float64)
    seen = np.isfinite(depth) & (depth > 0)
    depth = np.where(seen, depth + rng.normal(0.0, noise.depth_std, depth.shape), depth)
    depth = np.where(rng.random(depth.shape) < noise.dropout, 0.0, depth)
    segmentation = frame.segmentation
    if noise.wrong_segment and rng.random() < noise.wrong_segment:
        a, b = rng.choice(len(frame.cube_ids), size=2, replace=False)
        ids_a, ids_b = frame.cube_ids[a], frame.cube_ids[b]
        segmentation = np.where(frame.segmentation == ids_a, ids_b, np.where(frame.segmentation == ids_b, ids_a,
                                                                                frame.segmentation))
    cam_to_table = np.array(frame.cam_to_table, dtype=np.float64)
    cam_to_table[:3, 3] += rng.normal(0.0, noise.pose_std, 3)
    return replace(frame, depth=depth, segmentation=segmentation, cam_to_table=cam_to_table)


def sense(frames: Sequence[RGBDFrame], noise: Optional[SensorNoise], rng: np.random.Generator
          ) -> tuple[list[RGBDFrame], float]:
    """``frames`` as ``noise``'s sensor returns them (unchanged for None: a noise-free sensor),
    with the depth noise (m) that ``estimate_cube_position`` is to expect of them."""
    if noise is None:
        return list(frames), 0.0
    return [corrupt(frame, noise, rng) for frame in frames], noise.depth_std


def estimate_cube_position(frames: Sequence[RGBDFrame], cube: int, depth_std: float = 0.0) -> Optional[np.ndarray]:
    """(3,) estimated centre (m, table frame) of cube ``cube`` from one or more views, or None if
    no view shows enough of its top face. ``depth_std`` (m): the sensor's depth noise, as its
    datasheet gives it (0: a noise-free sensor); above 0 the top face is found by the robust rule of
    ``_top_face_points``.

    Views that see at least half as many top-face pixels as the best one are averaged, weighted by
    their pixel count; a view with less sees the face partly hidden, and its estimate is skewed."""
    pose = estimate_cube_pose(frames, cube, depth_std)
    return None if pose is None else pose[0]


def estimate_cube_pose(frames: Sequence[RGBDFrame], cube: int, depth_std: float = 0.0, min_area: float = 0.0
                       ) -> Optional[tuple[np.ndarray, float]]:
    """(3,) estimated centre (m, table frame) and yaw (rad, modulo pi/2) of cube ``cube``, or None:
    :func:`estimate_cube_position`, with the yaw of the same top faces. The yaw is read from the
    top face's fourth angular moment about its centre, sum (dx + i dy)^4, which for a square
    points along its diagonals (its arg is 4 yaw + pi); the kept views' moments are added.
    ``min_area`` (m^2): a view that sees less of the top face than this does not count (0: the
    stacking tasks' rule, pixel count and spread only; ``MIN_TOP_AREA`` for the rearrangement
    observation)."""
    views = [v for v in (_top_face_estimate(f, cube, depth_std, min_area) for f in frames) if v is not None]
    if not views:
        return None
    best = max(count for _, count, _ in views)
    kept = [(centre, count, moment) for centre, count, moment in views if count >= best / 2]
    centre = sum(centre * count for centre, count, _ in kept) / sum(count for _, count, _ in kept)
    return centre, float(np.angle(-sum(moment for _, _, moment in kept))) / 4.0


def estimate_cube_poses(frames: Sequence[RGBDFrame], num_cubes: int, depth_std: float = 0.0,
                        min_area: float = MIN_TOP_AREA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every cube's :func:`estimate_cube_pose` from one set of frames: ``pos`` (N, 3) m, ``yaw``
    (N,) rad, ``seen`` (N,) bool (a view saw at least ``min_area`` of its top face; the rows of a
    cube not seen are zeros)."""
    pos, yaw, seen = np.zeros((num_cubes, 3)), np.zeros(num_cubes), np.zeros(num_cubes, bool)
    for cube in range(num_cubes):
        pose = estimate_cube_pose(frames, cube, depth_std, min_area)
        if pose is not None:
            pos[cube], yaw[cube], seen[cube] = pose[0], pose[1], True
    return pos, yaw, seen


NOISY_FILTER = 7
"""Side (pixels) of the median filter a noisy frame's depth gets over each cube's own pixels: the
median of 49 readings has about 1/5.6 of one reading's noise."""
NOISY_BAND = 4.0
"""A noisy frame's top face: the points within this many filtered noise deviations of its height."""


def masked_median(depth: np.ndarray, mask: np.ndarray, size: int) -> np.ndarray:
    """(H, W) ``depth`` with each pixel of ``mask`` replaced by the median of the ``mask`` pixels in
    its ``size`` x ``size`` window (a cube's readings only: no table or other object mixes in);
    0 outside ``mask``."""
    out = np.zeros_like(depth, dtype=np.float64)
    v, u = np.nonzero(mask)
    if len(v) == 0:
        return out
    r = size // 2
    rows = slice(max(v.min() - r, 0), min(v.max() + r + 1, depth.shape[0]))
    cols = slice(max(u.min() - r, 0), min(u.max() + r + 1, depth.shape[1]))
    inside = mask[rows, cols]
    padded = np.pad(np.where(inside, depth[rows, cols], np.nan), r, constant_values=np.nan)
    h, w = inside.shape
    windows = np.stack([padded[i:i + h, j:j + w] for i in range(size) for j in range(size)])
    windows = np.where(np.isnan(windows), np.inf, windows)  # np.median without nanmedian's warnings:
    count = (windows < np.inf).sum(0)  # the k-th smallest of each window's readings
    ordered = np.sort(windows, axis=0)
    low = np.take_along_axis(ordered, np.maximum((count - 1) // 2, 0)[None], 0)[0]
    high = np.take_along_axis(ordered, np.maximum(count // 2, 0)[None], 0)[0]
    out[rows, cols] = np.where(inside, (low + high) / 2, 0.0)
    return out


def _top_face_points(heights: np.ndarray, depth_std: float) -> np.ndarray:
    """(N,) bool: which of a cube's points (``heights``, m) lie on its top face. Noise-free: within
    ``TOP_FACE_BAND`` of the highest. Noisy: the densest horizontal band (the top face is a plane;
    the side faces spread their points over the cube's height), ``NOISY_BAND`` filtered deviations
    wide each side, recentred once on its median."""
    if depth_std <= 0:
        return heights >= heights.max() - TOP_FACE_BAND
    band = max(TOP_FACE_BAND, NOISY_BAND * 1.2533 * depth_std / NOISY_FILTER)  # the median's deviation
    ordered = np.sort(heights)
    within = np.searchsorted(ordered, ordered + band, side="right") - np.searchsorted(ordered, ordered - band)
    densest = ordered[len(ordered) - 1 - int(np.argmax(within[::-1]))]  # the highest of the densest
    on_top = np.abs(heights - densest) <= band
    return np.abs(heights - np.median(heights[on_top])) <= band


def _top_face_estimate(frame: RGBDFrame, cube: int, depth_std: float = 0.0, min_area: float = 0.0
                       ) -> Optional[tuple[np.ndarray, int, complex]]:
    """Cube ``cube``'s centre (3,) from one view, how many top-face pixels it rests on, and the
    top face's weighted fourth angular moment about the centre (``estimate_cube_pose``); None if
    the view sees too little of the top face (``MIN_TOP_PIXELS``, ``MIN_TOP_SPREAD``, ``min_area``)."""
    mask = frame.segmentation == frame.cube_ids[cube]
    depth = frame.depth
    if depth_std > 0:  # filtered over the cube's own valid readings (dropped pixels read 0)
        mask = mask & np.isfinite(depth) & (depth > 0)
        depth = masked_median(np.asarray(depth, dtype=np.float64), mask, NOISY_FILTER)
    camera_points = backproject_camera(depth, frame.intrinsic, mask)
    if len(camera_points) == 0:
        return None
    points = to_table(camera_points, frame.cam_to_table)
    on_top = _top_face_points(points[:, 2], depth_std)
    if on_top.sum() < MIN_TOP_PIXELS:
        return None
    spread = max(float(np.linalg.eigvalsh(np.cov(points[on_top, :2].T)).min()), 0.0) ** 0.5
    if spread < MIN_TOP_SPREAD:
        return None
    # Pixels are evenly spread in the image, not on the face: weight each by the area it covers
    # there, depth^2 cos(off-axis angle) / cos(incidence), or the face's near half counts more.
    top_camera = camera_points[on_top]
    distance = np.linalg.norm(top_camera, axis=1)
    incidence = np.abs(top_camera @ frame.cam_to_table[2, :3]) / distance
    weight = top_camera[:, 2] ** 3 / (distance * incidence)
    if min_area > 0 and weight.sum() / (frame.intrinsic[0, 0] * frame.intrinsic[1, 1]) < min_area:
        return None  # the weights / (fx fy): each pixel's area on the face (m^2)
    centre = (points[on_top] * weight[:, None]).sum(0) / weight.sum()
    centre[2] = float(np.median(points[on_top, 2])) - g.CUBE_HALF_SIZE
    offset = points[on_top, 0] - centre[0] + 1j * (points[on_top, 1] - centre[1])
    return centre, int(on_top.sum()), complex((weight * offset**4).sum())
