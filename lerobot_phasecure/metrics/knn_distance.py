"""kNN distance: how far a segment lies from its nearest neighbours in feature space."""

from __future__ import annotations

import numpy as np
from sklearn.decomposition import PCA
from sklearn.neighbors import NearestNeighbors

from lerobot_phasecure.metrics.base import Metric, Segments, empty_to_nan
from lerobot_phasecure.metrics.features import Standardizer, trajectory_features


class KNNDistance(Metric):
    """Minus the mean Euclidean distance to the `k` nearest other segments, in standardised
    trajectory features reduced to at most `components` principal components (which keeps
    the neighbour search fast on thousands of episodes). Dense regions are typical
    demonstrations; isolated ones are unusual. Higher is better."""

    name = "knn_distance"
    fitted = True

    def __init__(self, k: int = 5, components: int = 16, random_state: int = 0):
        self.k = k
        self.components = components
        self.random_state = random_state

    def fit(self, segments: Segments) -> "KNNDistance":
        x = trajectory_features(segments)
        keep = segments.length > 0
        self.scaler_ = Standardizer().fit(x[keep])
        z = self.scaler_.transform(x[keep])
        n_comp = int(min(self.components, z.shape[1], max(z.shape[0] - 1, 1)))
        self.pca_ = PCA(n_components=n_comp, random_state=self.random_state).fit(z)
        self.train_ = self.pca_.transform(z)
        self.k_ = int(min(self.k, max(len(self.train_) - 1, 1)))
        self.index_ = NearestNeighbors(n_neighbors=self.k_ + 1).fit(self.train_)
        return self

    def score(self, segments: Segments) -> np.ndarray:
        z = self.pca_.transform(self.scaler_.transform(trajectory_features(segments)))
        dist, _ = self.index_.kneighbors(z, n_neighbors=min(self.k_ + 1, len(self.train_)))
        # A segment scored against the set it was fitted on finds itself at distance 0
        # first; drop the nearest column so it is not its own neighbour.
        return empty_to_nan(-dist[:, 1:].mean(axis=1), segments)
