"""kNN distance: how far a segment lies from its nearest neighbours in feature space."""

from __future__ import annotations

import numpy as np
from sklearn.decomposition import PCA
from sklearn.neighbors import NearestNeighbors

from lerobot_phasecure.engine.metrics.base import Metric, Segments, described_rows
from lerobot_phasecure.engine.metrics.features import Standardizer, trajectory_features


class KNNDistance(Metric):
    """Minus the mean Euclidean distance to the `k` nearest other segments, in standardised
    trajectory features reduced to at most `components` principal components (which keeps
    the neighbour search fast on thousands of episodes). Dense regions are typical
    demonstrations; isolated ones are unusual. Higher is better.

    It scores the set it was fitted on: each segment's nearest hit (itself) is skipped."""

    name = "knn_distance"
    fitted = True

    def __init__(self, k: int = 5, components: int = 16):
        self.k = k
        self.components = components

    def describe(self, segments: Segments) -> np.ndarray:
        return trajectory_features(segments)

    def fit(self, descriptions: np.ndarray) -> "KNNDistance":
        z = descriptions[described_rows(descriptions)]
        self.scaler_ = Standardizer().fit(z)
        z = self.scaler_.transform(z)
        n_comp = int(min(self.components, z.shape[1], max(z.shape[0] - 1, 1)))
        # The covariance solver is exact and, for many more episodes than features, fastest.
        self.pca_ = PCA(n_components=n_comp, svd_solver="covariance_eigh").fit(z)
        train = self.pca_.transform(z)
        self.k_ = int(min(self.k, max(len(train) - 1, 1)))
        self.index_ = NearestNeighbors(n_neighbors=self.k_ + 1).fit(train)
        return self

    def score_described(self, descriptions: np.ndarray) -> np.ndarray:
        ok = described_rows(descriptions)
        out = np.full(len(descriptions), np.nan)
        if ok.any():
            z = self.pca_.transform(self.scaler_.transform(descriptions[ok]))
            dist, _ = self.index_.kneighbors(z)
            out[ok] = -dist[:, 1:].mean(axis=1)
        return out
