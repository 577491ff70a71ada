"""Trajectory alignment: how closely a segment follows the dataset's typical path."""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.metrics.base import Metric, Segments, described_rows, nan_rows
from lerobot_phasecure.engine.metrics.features import Standardizer

POINTS = 32


class TrajectoryAlignment(Metric):
    """Minus the root-mean-square distance between a segment's time-normalised path
    (moving state channels at `points` fractions of the segment, z-scored per channel)
    and the per-point median path of the dataset. Higher is better aligned."""

    name = "trajectory_alignment"
    fitted = True

    def __init__(self, points: int = POINTS):
        self.points = points

    def describe(self, segments: Segments) -> np.ndarray:
        path = segments.resampled(segments.states, self.points)[:, :, segments.motion_channels]
        return nan_rows(path.reshape(segments.num, -1), segments)

    def fit(self, descriptions: np.ndarray) -> "TrajectoryAlignment":
        path = descriptions[described_rows(descriptions)].reshape(-1, self.points, descriptions.shape[1] // self.points)
        self.scaler_ = Standardizer().fit(path.reshape(-1, path.shape[2]))
        self.median_ = np.median(self.scaler_.transform(path), axis=0)
        return self

    def score_described(self, descriptions: np.ndarray) -> np.ndarray:
        path = descriptions.reshape(len(descriptions), self.points, -1)
        z = self.scaler_.transform(path)
        return -np.sqrt(((z - self.median_[None]) ** 2).mean(axis=(1, 2)))
