"""Phase segmentation from labels and from gripper transitions."""

import numpy as np
import pytest

from lerobot_phasecure.engine.phases import (
    Phase,
    PhaseSegmentationError,
    bounds_from_labels,
    labels_from_bounds,
    parse_phase,
    segment_gripper,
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
    found = segment_gripper(g, np.array([110, 110]))
    bounds = found.bounds
    # LIFT starts at the grasp despite the one-frame blip at frame 10 and the two-frame
    # opening at 55-56 (shorter than the 3-frame chatter limit).
    assert bounds[0, Phase.LIFT, 0] == 40
    assert bounds[1, Phase.LIFT, 0] == 30
    assert found.release.tolist() == [90, 70]
    assert found.segmented.all()
    for b in bounds:
        assert b[0, 0] == 0 and b[-1, 1] == 110
        assert all(b[p, 1] == b[p + 1, 0] for p in range(3))  # contiguous
        assert all(b[p, 1] > b[p, 0] for p in range(4))  # never empty
        assert b[Phase.TRANSPORT, 0] <= 90


def _rest_closed(
    approach, grasp, release, rest, n, *, rest_level=3.0, open_level=35.0, hold=10.5, release_level=27.0, rng=None
):
    """An SO-101-style gripper: rests closed, opens to approach, closes on the object and
    holds well above its rest reading, opens less wide to release, returns to rest."""
    rng = rng or np.random.default_rng(0)
    g = np.full(n, rest_level)
    g[approach:grasp] = open_level
    g[grasp:release] = hold
    g[release:rest] = release_level
    return g + rng.normal(0, 0.4, n)


def test_gripper_resting_closed_is_read_from_the_whole_signal():
    rng = np.random.default_rng(1)
    episodes = [_rest_closed(100 + 10 * i, 200 + 10 * i, 280 + 5 * i, 320, 370, rng=rng) for i in range(4)]
    found = segment_gripper(episodes)
    assert found.segmented.all() and found.open_high
    assert found.start_closed.all()
    for i, b in enumerate(found.bounds):
        approach, grasp, release = 100 + 10 * i, 200 + 10 * i, 280 + 5 * i
        # The grasp lies after the approach opening and before the release opening,
        # within the three-frame chatter allowance: not the approach's opening (frame 100).
        assert approach < found.grasp[i] < release and abs(found.grasp[i] - grasp) <= 3
        assert abs(found.release[i] - release) <= 3
        assert b[Phase.LIFT, 0] == found.grasp[i]
        assert b[Phase.TRANSPORT, 0] <= found.release[i]
        assert b[Phase.TRANSPORT, 1] == 370
    # Held reading between rest and open: "closed" is not "near the minimum".
    assert 9 < np.median(found.hold_level) < 12 and 33 < np.median(found.open_level) < 37


def test_gripper_where_larger_means_closed_is_detected():
    # The same picks with the reading inverted (some grippers report closure, not opening).
    g = -np.stack([_gripper(40, 90, 110), _gripper(30, 70, 110), _gripper(35, 80, 110)])
    found = segment_gripper(g)
    assert not found.open_high
    assert found.grasp.tolist() == [40, 30, 35] and found.release.tolist() == [90, 70, 80]


def test_episodes_whose_phases_cannot_be_found_say_why_and_do_not_stop_the_others():
    g = [
        _gripper(40, 90, 100),
        np.full(100, 30.0),
        _gripper(30, 100, 100),
        _rest_closed(20, 60, 100, 100, 100)[:100],
        _gripper(35, 80, 100),
    ]
    g[3][60:] = 3.0  # opens to approach, then back to rest with nothing: never re-opens
    found = segment_gripper(g)
    assert found.reason.tolist() == [
        "",
        "the gripper never moves",
        "the gripper never re-opens after closing",
        "the gripper never re-opens after closing",
        "",
    ]
    assert (found.bounds[~found.segmented] == 0).all()
    assert found.grasp[2] == 30 and found.release[2] == -1


def test_parse_phase():
    assert parse_phase("lift") is Phase.LIFT
    assert parse_phase(3) is Phase.TRANSPORT
    with pytest.raises(ValueError, match="Unknown phase 'GRASP'.*PREGRASP, DESCEND, LIFT, TRANSPORT"):
        parse_phase("GRASP")
