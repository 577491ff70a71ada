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

from importlib.metadata import entry_points

from lerobot_phasecure.engine.metrics.action_entropy import ActionEntropy
from lerobot_phasecure.engine.metrics.base import (
    DatasetContext,
    Metric,
    Segments,
    action_and_gripper_ranges,
    dataset_context,
    make_segments,
    motion_channels,
)
from lerobot_phasecure.engine.metrics.episode_length import EpisodeLength
from lerobot_phasecure.engine.metrics.gripper_timing import GripperTiming
from lerobot_phasecure.engine.metrics.isolation_forest import IsolationForestMetric
from lerobot_phasecure.engine.metrics.knn_distance import KNNDistance
from lerobot_phasecure.engine.metrics.smoothness import Smoothness, sparc, sparc_batch
from lerobot_phasecure.engine.metrics.trajectory_alignment import TrajectoryAlignment

BUILTIN: tuple[type[Metric], ...] = (
    GripperTiming,
    IsolationForestMetric,
    KNNDistance,
    Smoothness,
    ActionEntropy,
    TrajectoryAlignment,
    EpisodeLength,
)
METRICS: dict[str, type[Metric]] = {cls.name: cls for cls in BUILTIN}
METRIC_NAMES: tuple[str, ...] = tuple(METRICS)  # the built-in metrics, in their documented order
ENTRY_POINT_GROUP = "lerobot_phasecure.metrics"
_entry_points_loaded = False


def register_metric(cls: type[Metric]) -> type[Metric]:
    """Make a `Metric` subclass available by its `name` to `curate`, every `phasecure`
    subcommand and the `lerobot-train` filter. Use as a decorator, or list the class under
    the `lerobot_phasecure.metrics` entry-point group of an installed package, which is
    found without importing it first::

        [project.entry-points."lerobot_phasecure.metrics"]
        my_metric = "my_package.metrics:MyMetric"
    """
    if not (isinstance(cls, type) and issubclass(cls, Metric)):
        raise TypeError(f"register_metric takes a Metric subclass, not {cls!r}.")
    if not cls.name or not cls.name.isidentifier():
        raise ValueError(f"{cls.__name__}.name must be an identifier naming the metric, not {cls.name!r}.")
    known = METRICS.get(cls.name)
    if known is not None and known is not cls:
        raise ValueError(
            f"A metric named {cls.name!r} is already registered ({known.__module__}.{known.__qualname__})."
        )
    METRICS[cls.name] = cls
    return cls


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        register_metric(entry.load())


def metric_names() -> tuple[str, ...]:
    """Every metric: the built-in ones, then the registered and installed ones."""
    _load_entry_points()
    return tuple(METRICS)


def usable_metrics(names: list[str] | tuple[str, ...], has_gripper: bool) -> list[str]:
    """`names` without the metrics that need a gripper, when there is none."""
    return [m for m in names if has_gripper or not METRICS[m].needs_gripper]


def get_metric(name: str) -> Metric:
    """A new, unfitted instance of the metric called `name`."""
    if name not in metric_names():
        raise ValueError(f"Unknown metric {name!r}. Metrics are: {', '.join(metric_names())}.")
    return METRICS[name]()


__all__ = [
    "DatasetContext",
    "action_and_gripper_ranges",
    "dataset_context",
    "METRICS",
    "METRIC_NAMES",
    "ENTRY_POINT_GROUP",
    "Metric",
    "metric_names",
    "usable_metrics",
    "register_metric",
    "Segments",
    "get_metric",
    "make_segments",
    "motion_channels",
    "sparc",
    "sparc_batch",
]
