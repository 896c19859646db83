"""The noisy-perception setting's sensor grades, one definition for every consumer: the RGB-D
perception of the primitives (``policies.primitives.perception``, which re-exports them) and the
rearrangement family's symbolic camera model (``policies.core.rearrange_observation``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorNoise:
    """What a real RGB-D sensor and its calibration get wrong, drawn afresh for every frame.

    Attributes:
        depth_std: (m) Gaussian noise on every depth pixel.
        dropout: share of pixels that return no depth (0), as on edges and shiny faces.
        pose_std: (m) error of the camera's position in the table frame (calibration, per axis).
        wrong_segment: probability that a frame's segmentation swaps the labels of two cubes."""

    depth_std: float
    dropout: float
    pose_std: float
    wrong_segment: float


SENSOR_NOISE = {
    "camera_noise_low": SensorNoise(depth_std=0.002, dropout=0.02, pose_std=0.003, wrong_segment=0.0),
    "camera_noise_high": SensorNoise(depth_std=0.005, dropout=0.10, pose_std=0.01, wrong_segment=0.03),
}
"""The noisy-perception setting's two levels: a good calibrated sensor (2 mm depth noise, 3 mm pose
error) and a poor one (5 mm, 1 cm, 10 % dropped pixels, now and then two cubes' labels swapped)."""
