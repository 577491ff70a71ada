"""Action entropy: how spread the commanded actions are within a segment."""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.metrics.base import Metric, Segments, empty_to_nan

BINS = 16


class ActionEntropy(Metric):
    """Minus the mean, over action channels, of the Shannon entropy (nats) of the
    segment's actions in `bins` equal-width bins spanning the dataset's range.

    A demonstrator who hesitates, flips the gripper command or jitters spreads the
    actions over more bins; a decisive one concentrates them. The bins span each
    channel's range over the whole dataset (`DatasetContext`).
    """

    name = "action_entropy"

    def __init__(self, bins: int = BINS):
        self.bins = bins

    def score(self, segments: Segments) -> np.ndarray:
        num, width, dims = segments.actions.shape
        low, high = segments.context.action_low, segments.context.action_high
        span = np.where(high > low, high - low, 1.0)
        bins = np.clip(((segments.actions - low) / span * self.bins).astype(np.int64), 0, self.bins - 1)
        valid = segments.valid
        # One histogram per (episode, channel), all at once with bincount.
        keys = (np.arange(num)[:, None, None] * dims + np.arange(dims)[None, None, :]) * self.bins + bins
        counts = np.bincount(keys[valid].ravel(), minlength=num * dims * self.bins).reshape(num, dims, self.bins)
        with np.errstate(invalid="ignore", divide="ignore"):
            p = counts / np.maximum(segments.length, 1)[:, None, None]
            entropy = -np.where(p > 0, p * np.log(p), 0.0).sum(axis=2)
        return empty_to_nan(-entropy.mean(axis=1), segments)
