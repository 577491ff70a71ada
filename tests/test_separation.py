"""Label-free separation, the weighted aggregate and the sweep-free metric choice."""

import numpy as np
import pytest

from lerobot_phasecure import curate, load_episodes
from lerobot_phasecure.separation import choose_metrics, separation

from conftest import clean_indices


def test_separation_of_hand_made_distributions():
    assert separation(np.array([0.0, 0.0, 1.0, 1.0])) == pytest.approx(1.0)
    assert separation(np.ones(10)) == 0.0
    # Evenly spread scores have only the 1/(n-1) gaps of a continuum.
    assert separation(np.linspace(0, 1, 101)) == pytest.approx(0.01)
    # Two groups, 0.2..0.5 and 0.9..1.0: the gap 0.4 over the range 0.8.
    two = np.concatenate([np.linspace(0.2, 0.5, 30), np.linspace(0.9, 1.0, 10), [np.nan]])
    assert separation(two) == pytest.approx(0.5)
    # A lone outlier is not a group.
    assert separation(np.concatenate([np.linspace(0, 1, 50), [10.0]])) < 0.05


def test_weighted_aggregate_follows_the_separating_phase(contaminated_dataset):
    batch = load_episodes(contaminated_dataset)
    clean = clean_indices(contaminated_dataset)
    selection = {"PREGRASP": "isolation_forest", "DESCEND": "knn_distance", "LIFT": "gripper_timing",
                 "TRANSPORT": "smoothness"}
    keep = len(clean) / batch.num_episodes
    weighted = curate(batch, "phase_gated", phase_metrics=selection, aggregate="weighted", keep_fraction=keep)
    mean = curate(batch, "phase_gated", phase_metrics=selection, keep_fraction=keep)
    weights = weighted.settings["weights"]
    assert max(weights, key=weights.get) == "LIFT"
    ranks = weighted.scores[[f"rank.{p}.{m}" for p, m in selection.items()]].to_numpy()
    w = np.array([weights[p] for p in selection])
    np.testing.assert_allclose(weighted.scores["aggregate"], ranks @ (w / w.sum()))
    assert len(set(weighted.kept_episodes) - set(clean)) <= len(set(mean.kept_episodes) - set(clean))


def test_choose_metrics_picks_gripper_timing_where_the_defect_is(contaminated_dataset):
    choice = choose_metrics(contaminated_dataset)
    assert choice["phase_metrics"]["LIFT"] == "gripper_timing"
    assert set(choice["phase_metrics"]) == {"PREGRASP", "DESCEND", "LIFT", "TRANSPORT"}
    result = curate(contaminated_dataset, "phase_gated", phase_metrics=choice["phase_metrics"])
    assert len(result.kept_episodes) == 18
    with pytest.raises(ValueError, match="Unknown metric 'vibes'"):
        choose_metrics(contaminated_dataset, candidates=["vibes"])
