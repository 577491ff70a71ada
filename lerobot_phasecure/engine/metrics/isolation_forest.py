"""Isolation forest: how hard a segment is to isolate from the rest of the dataset."""

from __future__ import annotations

import numpy as np
from sklearn.ensemble import IsolationForest as _SkIsolationForest

from lerobot_phasecure.engine.metrics.base import Metric, Segments, described_rows
from lerobot_phasecure.engine.metrics.features import Standardizer, trajectory_features


class IsolationForestMetric(Metric):
    """scikit-learn's isolation-forest `score_samples` on standardised trajectory features,
    fitted once on the segments being curated and scoring them in one batched call.
    Higher (less anomalous) is better."""

    name = "isolation_forest"
    fitted = True

    def __init__(self, n_estimators: int = 100, random_state: int = 0):
        self.n_estimators = n_estimators
        self.random_state = random_state

    def describe(self, segments: Segments) -> np.ndarray:
        return trajectory_features(segments)

    def fit(self, descriptions: np.ndarray) -> "IsolationForestMetric":
        x = descriptions[described_rows(descriptions)]
        self.scaler_ = Standardizer().fit(x)
        self.forest_ = _SkIsolationForest(n_estimators=self.n_estimators, random_state=self.random_state)
        self.forest_.fit(self.scaler_.transform(x))
        return self

    def score_described(self, descriptions: np.ndarray) -> np.ndarray:
        ok = described_rows(descriptions)
        out = np.full(len(descriptions), np.nan)
        if ok.any():
            out[ok] = self.forest_.score_samples(self.scaler_.transform(descriptions[ok]))
        return out
