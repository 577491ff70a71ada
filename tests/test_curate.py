"""curate(): strategies, ranks, ties, selection files, and bad settings."""

import json

import numpy as np
import pytest
from conftest import clean_indices

from lerobot_phasecure import CurationConfigError, Selection, curate, load_episodes
from lerobot_phasecure.engine.episodes import EpisodeBatch
from lerobot_phasecure.engine.strategies import rank_normalise

SELECTION = {
    "PREGRASP": "isolation_forest",
    "DESCEND": "knn_distance",
    "LIFT": "gripper_timing",
    "TRANSPORT": "smoothness",
}


@pytest.fixture(scope="module")
def batch(contaminated_dataset):
    return load_episodes(contaminated_dataset)


@pytest.mark.parametrize("strategy", ["global", "uniform"])
def test_gripper_timing_keeps_exactly_the_clean_episodes(contaminated_dataset, batch, strategy):
    clean = clean_indices(contaminated_dataset)
    result = curate(batch, strategy, metric="gripper_timing", keep_fraction=len(clean) / batch.num_episodes)
    assert result.kept_episodes == clean
    # At the default 75%, every clean episode survives.
    default = curate(batch, strategy, metric="gripper_timing")
    assert set(clean) <= set(default.kept_episodes)
    assert len(default.kept_episodes) == 18


def test_scores_table_has_raw_scores_ranks_aggregate_and_kept(batch):
    result = curate(batch, "phase_gated", phase_metrics=SELECTION, score_all=True)
    table = result.scores
    assert len(table) == batch.num_episodes
    assert table["episode_index"].tolist() == batch.episode_index.tolist()
    for phase, metric in SELECTION.items():
        assert f"score.{phase}.{metric}" in table and f"rank.{phase}.{metric}" in table
    # score_all adds every metric in every segment, the whole trajectory included.
    assert "score.trajectory.action_entropy" in table and "rank.TRANSPORT.episode_length" in table
    ranks = table[[f"rank.{p}.{m}" for p, m in SELECTION.items()]].to_numpy()
    np.testing.assert_allclose(table["aggregate"], ranks.mean(axis=1))
    assert table["kept"].sum() == 18
    assert sorted(table.loc[table.kept, "episode_index"]) == result.kept_episodes
    assert set(result.kept_episodes).isdisjoint(result.dropped_episodes)
    assert sorted(table["position"]) == list(range(1, 25))


def test_phase_gating_dilutes_the_lift_signal(contaminated_dataset, batch):
    # The mechanism the paper reports: averaging LIFT's clean signal with three
    # uninformative phases keeps defective episodes that uniform gripper timing drops.
    clean = clean_indices(contaminated_dataset)
    frac = len(clean) / batch.num_episodes
    gated = curate(batch, "phase_gated", phase_metrics=SELECTION, keep_fraction=frac)
    uniform = curate(batch, "uniform", metric="gripper_timing", keep_fraction=frac)
    assert len(set(gated.kept_episodes) - set(clean)) > len(set(uniform.kept_episodes) - set(clean)) == 0


def test_worst_phase_aggregate_is_the_minimum_rank(batch):
    result = curate(batch, "phase_gated", phase_metrics=SELECTION, aggregate="worst_phase")
    ranks = result.scores[[f"rank.{p}.{m}" for p, m in SELECTION.items()]].to_numpy()
    np.testing.assert_allclose(result.scores["aggregate"], ranks.min(axis=1))


def test_ranks_average_ties_and_put_nan_in_the_middle():
    np.testing.assert_allclose(rank_normalise(np.array([1.0, 2.0, 2.0, 3.0])), [0.25, 0.625, 0.625, 1.0])
    np.testing.assert_allclose(rank_normalise(np.array([np.nan, 1.0, 2.0])), [0.5, 0.5, 1.0])


def test_ties_are_broken_by_episode_index(batch):
    same = EpisodeBatch(
        **{
            **batch.__dict__,
            "states": np.repeat(batch.states[:1], batch.num_episodes, 0),
            "actions": np.repeat(batch.actions[:1], batch.num_episodes, 0),
            "bounds": np.repeat(batch.bounds[:1], batch.num_episodes, 0),
            "episode_index": np.arange(batch.num_episodes)[::-1].copy(),
        }
    )
    result = curate(same, "uniform", metric="smoothness", keep_fraction=0.25)
    assert result.kept_episodes == [0, 1, 2, 3, 4, 5]


def test_threshold_falls_back_to_the_uniform_metric_below_it(batch):
    success = {"PREGRASP": 0.9, "DESCEND": 0.4, "LIFT": 0.95, "TRANSPORT": 0.7}
    result = curate(
        batch, "phase_gated", phase_metrics=SELECTION, threshold=0.6, phase_success=success, metric="gripper_timing"
    )
    assert result.settings["fallbacks"] == ["DESCEND"]
    assert result.settings["assignments"]["DESCEND"] == "gripper_timing"
    # A threshold every phase clears selects the same episodes as plain phase-gating.
    high = curate(
        batch, "phase_gated", phase_metrics=SELECTION, threshold=0.3, phase_success=success, metric="gripper_timing"
    )
    plain = curate(batch, "phase_gated", phase_metrics=SELECTION)
    assert high.kept_episodes == plain.kept_episodes and high.settings["fallbacks"] == []


def test_selection_file_is_read_as_written(batch, tmp_path):
    path = tmp_path / "selection.json"
    Selection(
        phase_metrics=SELECTION,
        phase_success={"PREGRASP": 0.5, "DESCEND": 0.9, "LIFT": 0.9, "TRANSPORT": 0.9},
        uniform_metric="gripper_timing",
        threshold=0.6,
        extra={"task": "t"},
    ).save(path)
    assert json.loads(path.read_text())["task"] == "t"
    result = curate(batch, "phase_gated", selection=path)
    assert result.settings["fallbacks"] == ["PREGRASP"]
    with pytest.raises(CurationConfigError, match="Selection file .*missing.json does not exist"):
        curate(batch, "phase_gated", selection=tmp_path / "missing.json")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"strategy": "best"}, "Unknown strategy 'best'. Strategies are: global, uniform, phase_gated"),
        ({"strategy": "global", "metric": "magic"}, "Unknown metric 'magic'"),
        ({"strategy": "uniform", "metric": ""}, "metric \\(for strategy=uniform\\) is required"),
        ({"strategy": "phase_gated"}, "phase_gated needs phase_metrics"),
        ({"strategy": "phase_gated", "phase_metrics": {**SELECTION, "GRASP": "smoothness"}}, "Unknown phase 'GRASP'"),
        (
            {"strategy": "phase_gated", "phase_metrics": {"LIFT": "smoothness"}},
            "no metric for PREGRASP, DESCEND, TRANSPORT",
        ),
        (
            {"strategy": "phase_gated", "phase_metrics": SELECTION, "threshold": 0.6, "metric": "smoothness"},
            "phase_success lacks",
        ),
        ({"strategy": "global", "metric": "smoothness", "keep_fraction": 0.0}, "keep_fraction must be in \\(0, 1\\]"),
        ({"strategy": "global", "metric": "smoothness", "keep_fraction": 1.5}, "keep_fraction must be in \\(0, 1\\]"),
        ({"strategy": "global", "metric": "smoothness", "aggregate": "median"}, "Unknown aggregate 'median'"),
    ],
)
def test_bad_settings_are_refused_before_reading_the_dataset(tmp_path, kwargs, message):
    # The dataset does not exist: the settings error must come first.
    with pytest.raises(CurationConfigError, match=message):
        curate(tmp_path / "nowhere", **kwargs)


def test_a_fraction_that_keeps_nothing_is_refused(batch):
    with pytest.raises(CurationConfigError, match="keeps no episode. Use keep_fraction >= 0.04167"):
        curate(batch, "global", metric="smoothness", keep_fraction=0.01)


def test_global_on_one_phase_scores_that_phase_alone(batch):
    result = curate(batch, "global", metric="gripper_timing", phase="LIFT", keep=6)
    assert result.settings["assignments"] == {"LIFT": "gripper_timing"}
    assert len(result.kept_episodes) == 6
    np.testing.assert_allclose(result.scores["aggregate"], result.scores["rank.LIFT.gripper_timing"])
    with pytest.raises(CurationConfigError, match="goes with strategy=global"):
        curate(batch, "uniform", metric="gripper_timing", phase="LIFT")
    with pytest.raises(CurationConfigError, match="keep=99 is more than the 24 episodes"):
        curate(batch, "global", metric="gripper_timing", keep=99)


def test_a_metric_that_scores_every_episode_alike_is_named(batch, caplog):
    # Gripper timing before the grasp: the gripper never moves, every episode ties.
    pregrasp = curate(batch, "global", metric="gripper_timing", phase="PREGRASP").scores
    assert pregrasp["score.PREGRASP.gripper_timing"].nunique() == 1
    with caplog.at_level("WARNING", logger="lerobot_phasecure.engine.curation"):
        result = curate(batch, "phase_gated", phase_metrics={**SELECTION, "PREGRASP": "gripper_timing"})
    assert result.settings["no_signal"] == ["PREGRASP.gripper_timing"]
    assert "PREGRASP.gripper_timing: every episode has the same score" in caplog.text
    assert curate(batch, "phase_gated", phase_metrics=SELECTION).settings["no_signal"] == []


def test_without_a_metric_global_and_uniform_use_the_default_one(batch):
    # One set of defaults: curate(), `phasecure` and the filter all default to gripper timing.
    assert (
        curate(batch).settings["assignments"]
        == curate(batch, "uniform", metric="gripper_timing").settings["assignments"]
    )
    assert curate(batch, "global").settings["assignments"] == {"trajectory": "gripper_timing"}
