"""Episode-quality metrics. Each scores a batch of segments (one phase, or the whole
truncated trajectory, of every episode); higher is a better episode.

| name                  | what it measures                                               |
|-----------------------|----------------------------------------------------------------|
| gripper_timing        | longest stretch the gripper stays closed, fraction of segment  |
| isolation_forest      | isolation-forest normality of trajectory features              |
| knn_distance          | minus mean distance to the nearest segments                    |
| smoothness            | SPARC of the arm's speed (Balasubramanian et al. 2015)         |
| action_entropy        | minus the entropy of the commanded actions                     |
| trajectory_alignment  | minus the distance from the dataset's median path              |
| episode_length        | minus the distance of the length from the median (confound probe) |
"""

from __future__ import annotations

from lerobot_phasecure.metrics.action_entropy import ActionEntropy
from lerobot_phasecure.metrics.base import (
    DatasetContext,
    Metric,
    action_and_gripper_ranges,
    Segments,
    dataset_context,
    make_segments,
    motion_channels,
)
from lerobot_phasecure.metrics.episode_length import EpisodeLength
from lerobot_phasecure.metrics.gripper_timing import GripperTiming
from lerobot_phasecure.metrics.isolation_forest import IsolationForestMetric
from lerobot_phasecure.metrics.knn_distance import KNNDistance
from lerobot_phasecure.metrics.smoothness import Smoothness, sparc, sparc_batch
from lerobot_phasecure.metrics.trajectory_alignment import TrajectoryAlignment

METRICS: dict[str, type[Metric]] = {
    cls.name: cls
    for cls in (
        GripperTiming,
        IsolationForestMetric,
        KNNDistance,
        Smoothness,
        ActionEntropy,
        TrajectoryAlignment,
        EpisodeLength,
    )
}
METRIC_NAMES: tuple[str, ...] = tuple(METRICS)


def get_metric(name: str) -> Metric:
    """A new, unfitted instance of the metric called `name`."""
    if name not in METRICS:
        raise ValueError(f"Unknown metric {name!r}. Metrics are: {', '.join(METRIC_NAMES)}.")
    return METRICS[name]()


__all__ = [
    "DatasetContext",
    "action_and_gripper_ranges",
    "dataset_context",
    "METRICS",
    "METRIC_NAMES",
    "Metric",
    "Segments",
    "get_metric",
    "make_segments",
    "motion_channels",
    "sparc",
    "sparc_batch",
]
