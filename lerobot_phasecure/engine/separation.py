"""Label-free statistics of a score distribution: how cleanly it splits into two groups.

Used to weight phases (`aggregate="weighted"`) and to choose metrics without the
train-and-evaluate sweep (`metric_choice.choose_metrics`). Neither reads labels or rollouts.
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
