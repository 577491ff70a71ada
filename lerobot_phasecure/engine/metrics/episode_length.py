"""Episode length, kept as a probe of the length confound rather than as a quality signal."""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.metrics.base import Metric, Segments


class EpisodeLength(Metric):
    """Minus the distance of the segment's length (before truncation) from the median.

    Scoring truncated trajectories removes length from every other metric; this one keeps
    it, so that its detection AUROC shows how much a length difference alone would give.
    """

    name = "episode_length"

    def score(self, segments: Segments) -> np.ndarray:
        return -np.abs(segments.source_length - segments.context.median_source_length).astype(np.float64)
