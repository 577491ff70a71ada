"""Label-free statistics of a score distribution: how cleanly it splits into two groups.

Used to weight phases (`aggregate="weighted"`) and to choose metrics without the
train-and-evaluate sweep (`choose_metrics`). Neither reads labels or rollouts.
"""

from __future__ import annotations

import numpy as np


MIN_GROUP = 0.05  # the smaller group holds at least this fraction (and two episodes)


def separation(scores: np.ndarray, min_group: float = MIN_GROUP) -> float:
    """How cleanly a 1-D score distribution splits into two groups, in [0, 1]: the widest
    empty gap between consecutive sorted scores, as a fraction of their range, over the
    splits that leave at least `min_group` of the episodes (and two) on each side.

    A metric that sees a defect as a distinct mode leaves a gap between the clean and the
    defective scores (near 1 for two tight groups); a continuum of scores has only small
    gaps (about 1/n for evenly spread scores); no variance gives 0. Scale-free, so metrics
    compare; lone outliers do not count as a group."""
    x = np.sort(np.asarray(scores, dtype=np.float64)[np.isfinite(scores)])
    n = x.size
    m = max(2, int(np.ceil(min_group * n)))
    span = x[-1] - x[0] if n else 0.0
    if n < 2 * m or span <= 1e-12 * max(1.0, float(np.abs(x).max())):
        return 0.0
    gaps = np.diff(x)[m - 1 : n - m]  # split after position k leaves k+1 >= m below
    return float(gaps.max() / span)


def choose_metrics(dataset, candidates: list[str] | None = None, **read_kwargs) -> dict:
    """Choose, without the sweep, the metric per phase (and over the whole trajectory)
    whose scores split most cleanly into two groups (highest `separation`); ties go to the
    earlier candidate.

    Args:
        dataset: a dataset root, a repo id in the local cache, or an `EpisodeBatch`.
        candidates: metric names (default: every metric but the length probe).
        read_kwargs: how to read the dataset (see `load_episodes`).

    Returns:
        {"phase_metrics": {phase: metric}, "global_metric": metric,
         "separation": {segment: {metric: value}}}; `phase_metrics` is a selection that
        `curate(strategy="phase_gated", phase_metrics=...)` takes as is.
    """
    from lerobot_phasecure.curation import ALL_SEGMENTS, score_segments
    from lerobot_phasecure.episodes import EpisodeBatch, load_episodes
    from lerobot_phasecure.metrics import METRIC_NAMES, get_metric
    from lerobot_phasecure.strategies import check_metric, segment_name

    batch = dataset if isinstance(dataset, EpisodeBatch) else load_episodes(dataset, **read_kwargs)
    names = [m for m in METRIC_NAMES if m != "episode_length"] if candidates is None else list(candidates)
    for name in names:
        check_metric(name, "candidates")
    if batch.gripper_channel is None:
        names = [m for m in names if not get_metric(m).needs_gripper]
    scores = score_segments(batch, [(p, m) for p in ALL_SEGMENTS for m in names])
    table = {segment_name(p): {m: separation(scores[(p, m)]) for m in names} for p in ALL_SEGMENTS}
    best = {seg: max(names, key=lambda m: (table[seg][m], -names.index(m))) for seg in table}
    trajectory = segment_name(None)
    return {
        "phase_metrics": {seg: m for seg, m in best.items() if seg != trajectory},
        "global_metric": best[trajectory],
        "separation": table,
    }
