"""Label-free separation, the weighted aggregate and the sweep-free metric choice."""

import numpy as np
import pytest

from lerobot_phasecure import curate, load_episodes
from lerobot_phasecure.engine.metric_choice import choose_metrics
from lerobot_phasecure.engine.separation import separation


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


def test_weighted_aggregate_weights_each_phase_by_its_separation(contaminated_dataset):
    batch = load_episodes(contaminated_dataset)
    selection = {
        "PREGRASP": "isolation_forest",
        "DESCEND": "knn_distance",
        "LIFT": "gripper_timing",
        "TRANSPORT": "smoothness",
    }
    weighted = curate(batch, "phase_gated", phase_metrics=selection, aggregate="weighted")
    weights = weighted.settings["weights"]
    for phase, metric in selection.items():
        assert weights[phase] == pytest.approx(separation(weighted.scores[f"score.{phase}.{metric}"].to_numpy()))
    ranks = weighted.scores[[f"rank.{p}.{m}" for p, m in selection.items()]].to_numpy()
    w = np.array([weights[p] for p in selection])
    np.testing.assert_allclose(weighted.scores["aggregate"], ranks @ (w / w.sum()))
    # With every weight zero (no phase separates) it is the plain mean.
    from lerobot_phasecure.engine.strategies import aggregate_ranks

    np.testing.assert_allclose(aggregate_ranks(ranks, "weighted", np.zeros(4)), ranks.mean(axis=1))


def test_choose_metrics_picks_a_metric_that_sees_the_defect_in_lift(contaminated_dataset):
    from lerobot_phasecure.engine.diagnostics import detection_auroc, load_ground_truth

    choice = choose_metrics(contaminated_dataset)
    assert set(choice["phase_metrics"]) == {"PREGRASP", "DESCEND", "LIFT", "TRANSPORT"}
    lift = choice["phase_metrics"]["LIFT"]
    assert choice["separation"]["LIFT"][lift] == max(choice["separation"]["LIFT"].values())
    scores = curate(contaminated_dataset, "global", metric=lift, phase="LIFT").scores
    truth = load_ground_truth(contaminated_dataset)
    assert detection_auroc(scores[f"score.LIFT.{lift}"].to_numpy(), truth["defective"].to_numpy(bool)) > 0.95
    result = curate(contaminated_dataset, "phase_gated", phase_metrics=choice["phase_metrics"])
    assert len(result.kept_episodes) == 18
    with pytest.raises(ValueError, match="Unknown metric 'vibes'"):
        choose_metrics(contaminated_dataset, candidates=["vibes"])
