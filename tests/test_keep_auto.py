"""`keep_fraction="auto"`: how many episodes to keep, chosen from the scores alone."""

import numpy as np
import pytest
from conftest import phasecure

from lerobot_phasecure import curate, load_episodes
from lerobot_phasecure.engine.diagnostics import detection_auroc
from lerobot_phasecure.engine.strategies import auto_keep_count
from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

# Two metrics that see the early release (gripper timing in LIFT and TRANSPORT), two that do not.
MIXED = {
    "PREGRASP": "smoothness",
    "DESCEND": "knn_distance",
    "LIFT": "gripper_timing",
    "TRANSPORT": "gripper_timing",
}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """40 episodes at 0%, 20%, 50% and 80% contamination with the early release."""
    root = tmp_path_factory.mktemp("auto")
    out = {}
    for defective in (0, 8, 20, 32):
        episodes = make_episodes(40, num_defective=defective, seed=7)
        out[defective] = (load_episodes(write_dataset(episodes, root / f"c{defective}")), episodes)
    return out


@pytest.mark.parametrize("defective", [8, 20, 32])
@pytest.mark.parametrize("strategy", ["uniform", "global"])
def test_on_a_perfect_ranking_auto_keeps_the_clean_set(datasets, defective, strategy):
    batch, episodes = datasets[defective]
    result = curate(batch, strategy, metric="gripper_timing", keep_fraction="auto")
    clean = np.flatnonzero(~episodes.defective)
    assert detection_auroc(result.scores["aggregate"].to_numpy(), episodes.defective) == 1.0
    assert abs(len(result.kept_episodes) - len(clean)) <= 2
    assert set(result.kept_episodes) >= set(clean.tolist()) or set(result.kept_episodes) <= set(clean.tolist())
    rule = result.settings["keep_rule"]
    assert rule["separated"] and rule["bic_two"] + rule["margin"] < rule["bic_one"]
    assert result.settings["keep_count"] == len(result.kept_episodes)


def test_a_clean_dataset_keeps_nearly_everything(datasets):
    batch, _ = datasets[0]
    for strategy in ("uniform", "global"):
        result = curate(batch, strategy, metric="gripper_timing", keep_fraction="auto")
        assert len(result.kept_episodes) >= 36 and not result.settings["keep_rule"]["separated"]


def test_an_imperfect_ranking_keeps_everything_when_the_scores_do_not_separate(datasets):
    # Phase-gating with two metrics that see the defect and two that do not ranks well
    # (AUROC about 0.96 here), but the mean of its standardised segment scores does not split
    # into two groups by the BIC margin: auto keeps all 40 and records why, rather than cut
    # where the scores give no evidence. The rule is conservative: it cuts only on evidence.
    batch, episodes = datasets[20]
    result = curate(batch, "phase_gated", phase_metrics=MIXED, keep_fraction="auto")
    auroc = detection_auroc(result.scores["aggregate"].to_numpy(), episodes.defective)
    assert 0.9 < auroc < 1.0
    assert len(result.kept_episodes) == 40 and not result.settings["keep_rule"]["separated"]


def test_the_rule_has_a_floor_and_refuses_nonsense():
    count, rule = auto_keep_count(np.r_[np.full(2, 1.0), np.full(38, 0.0)])
    assert count == 4 and rule["floor"] == 4 and rule["separated"]  # 2 in the upper group, floor 10%
    assert auto_keep_count(np.full(10, 0.5))[0] == 10
    with pytest.raises(ValueError, match="keep_fraction must be in \\(0, 1\\] or 'auto'"):
        curate(np.zeros(3), keep_fraction="most")


def test_auto_on_the_command_line_and_in_the_filter(datasets, tmp_path):
    import json

    from lerobot_phasecure.integration import filter as dataset_filter

    batch, episodes = datasets[20]
    out = tmp_path / "scores"
    phasecure("score", f"--dataset.root={batch.root}", f"--output={out}", "--curation.keep_fraction=auto")
    settings = json.loads(out.with_suffix(".json").read_text())
    assert settings["keep_fraction"] == "auto" and settings["keep_count"] == 20
    assert "Keep rule: auto." in out.with_suffix(".html").read_text()
    dataset_filter.install()
    cfg = dataset_filter.FilteredDatasetConfig(
        repo_id="local/c20", root=str(batch.root), filter="uniform", filter_metric="gripper_timing", filter_keep="auto"
    )
    assert cfg.filter_kept_episodes == np.flatnonzero(~episodes.defective).tolist()


@pytest.mark.parametrize("num_defective, never_grasp", [(20, 3), (0, 0)])
def test_auto_on_an_so101_gripper_that_rests_closed(tmp_path, num_defective, never_grasp):
    """Data shaped like an SO-101 follower's (gripper resting closed, joint space, no phase
    labels, failed grasps): the rule keeps every clean episode of a clean set and, with a
    quarter defective, drops most of them while losing at most a tenth of the clean ones."""
    eps = make_episodes(80, num_defective=num_defective, never_grasp=never_grasp, seed=11, joint_space=True,
                        gripper_profile="rest_closed", transport_frames=(30, 60))  # fmt: skip
    root = tmp_path / "so101_rest_closed"
    write_dataset(eps, root, repo_id="someone/so101_rest_closed", with_phase_labels=False)
    result = curate(root, "uniform", metric="gripper_timing", keep_fraction="auto")
    kept = np.asarray(result.kept_episodes)
    clean_lost = int((~eps.defective).sum() - (~eps.defective[kept]).sum())
    assert clean_lost <= 0.1 * (~eps.defective).sum()
    if num_defective:
        assert result.settings["keep_rule"]["separated"]
        assert eps.defective[kept].sum() <= 0.5 * eps.defective.sum()
    else:
        assert len(kept) == 80
