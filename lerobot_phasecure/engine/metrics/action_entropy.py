"""Action entropy: how spread the commanded actions are within a segment."""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.metrics.base import Metric, Segments, empty_to_nan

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
        scale = (self.bins / np.where(high > low, high - low, 1.0)).astype(np.float32)
        valid = segments.valid
        rows = np.broadcast_to(np.arange(num)[:, None] * self.bins, (num, width))[valid]
        length = np.maximum(segments.length, 1)[:, None]
        entropy = np.zeros(num)
        for d in range(dims):  # one histogram per episode for channel d, all episodes at once
            values = segments.actions[:, :, d][valid]
            bins = np.clip(((values - np.float32(low[d])) * scale[d]).astype(np.int64), 0, self.bins - 1)
            counts = np.bincount(rows + bins, minlength=num * self.bins).reshape(num, self.bins)
            p = counts / length
            with np.errstate(invalid="ignore", divide="ignore"):
                entropy -= np.where(p > 0, p * np.log(p), 0.0).sum(axis=1)
        return empty_to_nan(-entropy / dims, segments)
