"""Phase segmentation from labels and from gripper transitions."""

import numpy as np
import pytest

from lerobot_phasecure.phases import (
    Phase,
    PhaseSegmentationError,
    bounds_from_gripper,
    bounds_from_labels,
    labels_from_bounds,
    parse_phase,
)


def test_bounds_from_labels_are_the_label_runs():
    labels = np.array([[0, 0, 0, 1, 1, 2, 2, 2, 3, 3], [0, 1, 1, 2, 3, 3, 3, 3, 3, 3]])
    bounds = bounds_from_labels(labels, np.array([10, 10]))
    assert bounds[0].tolist() == [[0, 3], [3, 5], [5, 8], [8, 10]]
    assert bounds[1].tolist() == [[0, 1], [1, 3], [3, 4], [4, 10]]
    assert (labels_from_bounds(bounds, 10) == labels).all()


def test_labels_beyond_the_length_are_ignored_and_missing_phase_is_empty():
    labels = np.array([[0, 0, 1, 1, 2, 2, 3, 3]])
    bounds = bounds_from_labels(labels, np.array([5]))  # truncated inside LIFT
    assert bounds[0, Phase.LIFT].tolist() == [4, 5]
    start, stop = bounds[0, Phase.TRANSPORT]
    assert start == stop == 5


def test_bad_labels_are_refused_with_the_fix():
    with pytest.raises(PhaseSegmentationError, match="outside 0..3.*phase_key=None"):
        bounds_from_labels(np.array([[0, 1, 7, 3]]), np.array([4]))
    with pytest.raises(PhaseSegmentationError, match="go backwards"):
        bounds_from_labels(np.array([[0, 2, 1, 3]]), np.array([4]))


def _gripper(close_at, open_at, n, chatter=()):
    g = np.full(n, 30.0)
    g[close_at:open_at] = 2.0
    for t in chatter:
        g[t] = 30.0 if g[t] < 10 else 2.0
    return g


def test_gripper_segmentation_finds_grasp_and_release_through_chatter():
    g = np.stack([_gripper(40, 90, 110, chatter=(55, 56)), _gripper(30, 70, 110, chatter=(10,))])
    bounds = bounds_from_gripper(g, np.array([110, 110]))
    # LIFT starts at the grasp despite the one-frame blip at frame 10 and the two-frame
    # opening at 55-56 (shorter than the 3-frame chatter limit).
    assert bounds[0, Phase.LIFT, 0] == 40
    assert bounds[1, Phase.LIFT, 0] == 30
    for b in bounds:
        assert b[0, 0] == 0 and b[-1, 1] == 110
        assert all(b[p, 1] == b[p + 1, 0] for p in range(3))  # contiguous
        assert all(b[p, 1] > b[p, 0] for p in range(4))  # never empty
        assert b[Phase.TRANSPORT, 0] <= 90


def test_gripper_that_never_closes_is_refused_with_the_fix():
    g = np.stack([_gripper(40, 90, 100), np.full(100, 30.0)])
    with pytest.raises(PhaseSegmentationError, match="never closes.*phase_key="):
        bounds_from_gripper(g, np.array([100, 100]))
    with pytest.raises(PhaseSegmentationError, match="never moves"):
        bounds_from_gripper(np.full((2, 50), 1.0), np.array([50, 50]))


def test_parse_phase():
    assert parse_phase("lift") is Phase.LIFT
    assert parse_phase(3) is Phase.TRANSPORT
    with pytest.raises(ValueError, match="Unknown phase 'GRASP'.*PREGRASP, DESCEND, LIFT, TRANSPORT"):
        parse_phase("GRASP")
