"""Each metric scores a batch of segments: the behaviour each one names."""

import numpy as np
import pytest

from lerobot_phasecure.engine.episodes import EpisodeBatch
from lerobot_phasecure.engine.metrics import METRIC_NAMES, get_metric, make_segments
from lerobot_phasecure.engine.phases import Phase, bounds_from_labels
from lerobot_phasecure.engine.synthetic import make_episodes


def batch_from(episodes, horizon=None) -> EpisodeBatch:
    horizon = horizon or min(len(s) for s in episodes.states)
    labels = np.stack([p[:horizon] for p in episodes.phases])
    return EpisodeBatch(
        episode_index=np.arange(len(episodes.states)),
        states=np.stack([s[:horizon] for s in episodes.states]),
        actions=np.stack([a[:horizon] for a in episodes.actions]),
        lengths=np.array([len(s) for s in episodes.states]),
        bounds=bounds_from_labels(labels, np.full(len(labels), horizon)),
        state_names=episodes.state_names,
        action_names=episodes.action_names,
        gripper_channel=episodes.state_names.index("gripper"),
        fps=episodes.fps,
        phase_source="labels",
    )


@pytest.fixture(scope="module")
def batch():
    return batch_from(make_episodes(30, num_defective=10, seed=0))


@pytest.fixture(scope="module")
def defective():
    return make_episodes(30, num_defective=10, seed=0).defective


def test_gripper_timing_scores_early_release_lower_in_lift_and_transport(batch, defective):
    metric = get_metric("gripper_timing")
    for phase in (Phase.LIFT, Phase.TRANSPORT, None):
        scores = metric.score(make_segments(batch, phase))
        assert scores[defective].max() < scores[~defective].min(), phase


def test_gripper_timing_is_uninformative_where_the_gripper_is_open(batch):
    scores = get_metric("gripper_timing").score(make_segments(batch, Phase.PREGRASP))
    assert np.all(scores == 0.0)


def test_action_entropy_is_higher_for_a_flipping_gripper_command(batch, defective):
    scores = get_metric("action_entropy").score(make_segments(batch, Phase.LIFT))
    assert scores[defective].mean() < scores[~defective].mean()


def test_isolation_forest_and_knn_rank_an_outlier_last(batch):
    states = batch.states.copy()
    states[4, :, :3] += np.linspace(0, 0.3, batch.horizon)[:, None]  # a wild trajectory
    odd = EpisodeBatch(**{**batch.__dict__, "states": states})
    for name in ("isolation_forest", "knn_distance", "trajectory_alignment"):
        scores = get_metric(name).fit_score(make_segments(odd, None))
        assert np.argmin(scores) == 4, name


def test_smoothness_prefers_the_smooth_episode(batch):
    states = batch.states.copy()
    t = np.arange(batch.horizon)
    states[2, :, 0] += 0.01 * np.sign(np.sin(t))  # jitter on x
    jittery = EpisodeBatch(**{**batch.__dict__, "states": states})
    scores = get_metric("smoothness").score(make_segments(jittery, None))
    assert np.argmin(scores) == 2


def test_episode_length_scores_distance_from_median(batch):
    scores = get_metric("episode_length").score(make_segments(batch, None))
    med = np.median(batch.lengths)
    assert np.allclose(scores, -np.abs(batch.lengths - med))


@pytest.mark.parametrize("name", METRIC_NAMES)
def test_every_metric_scores_a_batch_deterministically_with_nan_for_empty_segments(batch, name):
    bounds = batch.bounds.copy()
    bounds[0, Phase.TRANSPORT] = bounds[0, Phase.TRANSPORT, 0]  # empty TRANSPORT in episode 0
    emptied = EpisodeBatch(**{**batch.__dict__, "bounds": bounds})
    first = get_metric(name).fit_score(make_segments(emptied, Phase.TRANSPORT))
    second = get_metric(name).fit_score(make_segments(emptied, Phase.TRANSPORT))
    assert first.shape == (batch.num_episodes,)
    np.testing.assert_array_equal(first, second)
    if name != "episode_length":  # length 0 is a length, not a missing score
        assert np.isnan(first[0])
    assert np.isfinite(first[1:]).all()


def test_chunked_scoring_equals_one_batch(batch, monkeypatch):
    from lerobot_phasecure.engine import curation

    requests = [(p, m) for p in (None, Phase.LIFT) for m in METRIC_NAMES]
    built = []
    make_segments = curation.make_segments
    monkeypatch.setattr(
        curation, "make_segments", lambda b, p, rows, **kw: built.append(rows) or make_segments(b, p, rows, **kw)
    )
    curation._SCORE_CACHE.pop(batch, None)  # score afresh, not from an earlier test's cache
    whole = curation.score_segments(batch, requests, chunk_size=10_000)
    assert len(built) == 2  # one chunk per segment
    curation._SCORE_CACHE.pop(batch, None)
    chunked = curation.score_segments(batch, requests, chunk_size=7)
    assert len(built) - 2 == 2 * -(-batch.num_episodes // 7)  # really in chunks of 7
    for key in requests:
        np.testing.assert_allclose(whole[key], chunked[key], err_msg=str(key))


def test_unknown_metric_lists_the_metrics():
    with pytest.raises(ValueError, match="Unknown metric 'sparkle'.*gripper_timing"):
        get_metric("sparkle")


def test_holding_a_wide_object_counts_as_closed(batch, defective):
    # LIBERO's soup can stops the fingers at 0.063 of a 0.003-0.081 range, far above the
    # midpoint; an early release opens them back to 0.08. Closed means away from open.
    states = batch.states.copy()
    g = states[:, :, batch.gripper_channel]
    states[:, :, batch.gripper_channel] = np.where(g < 0.02, 0.063, 0.08)
    states[0, -1, batch.gripper_channel] = 0.003  # one reading closed on nothing sets the range
    wide = EpisodeBatch(**{**batch.__dict__, "states": states})
    for phase in (Phase.LIFT, None):
        scores = get_metric("gripper_timing").score(make_segments(wide, phase))
        assert scores[defective].max() < scores[~defective].min(), phase
