"""A fixed-size description of a segment, shared by the density metrics."""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.metrics.base import Segments, nan_rows

POINTS = 8


def trajectory_features(segments: Segments, points: int = POINTS) -> np.ndarray:
    """(E, F) features: the moving state channels, the gripper and the actions, each
    sampled at `points` evenly spaced fractions of the segment, plus the mean and standard
    deviation of the speed. Rows of empty segments are NaN. Computed once per `segments`
    and shared by the metrics that use it."""
    key = ("trajectory_features", points)
    if key in segments.cache:
        return segments.cache[key]
    channels = list(segments.motion_channels)
    if segments.gripper_channel is not None:
        channels.append(segments.gripper_channel)
    states = segments.resampled(segments.states, points)[:, :, channels]
    actions = segments.resampled(segments.actions, points)
    speed = segments.speed()
    steps = np.maximum(segments.length - 1, 1)
    mean_speed = speed.sum(axis=1) / steps
    std_speed = np.sqrt(np.maximum((speed**2).sum(axis=1) / steps - mean_speed**2, 0.0))
    features = np.concatenate(
        [states.reshape(segments.num, -1), actions.reshape(segments.num, -1), mean_speed[:, None], std_speed[:, None]],
        axis=1,
    )
    segments.cache[key] = nan_rows(features, segments)
    return segments.cache[key]


class Standardizer:
    """Per-feature z-scoring fitted on the dataset; constant features become zero."""

    def fit(self, x: np.ndarray) -> "Standardizer":
        self.mean_ = x.mean(axis=0)
        std = x.std(axis=0)
        self.scale_ = np.where(std > 1e-12, std, 1.0)
        return self

    def transform(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean_) / self.scale_
