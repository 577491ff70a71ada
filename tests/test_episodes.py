"""Reading LeRobotDataset folders: columnar, truncated, with phases; bad input refused."""

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lerobot_phasecure import curate
from lerobot_phasecure.engine.episodes import DatasetError, load_episodes
from lerobot_phasecure.engine.phases import Phase


def test_reads_every_episode_truncated_to_the_shortest(contaminated_dataset):
    batch = load_episodes(contaminated_dataset)
    info = json.loads((contaminated_dataset / "meta" / "info.json").read_text())
    assert batch.num_episodes == info["total_episodes"] == 24
    assert batch.horizon == batch.lengths.min()
    assert batch.lengths.sum() == info["total_frames"]
    assert batch.phase_source == "labels"
    assert batch.state_names[batch.gripper_channel] == "gripper"
    # The frames are the dataset's own, in order: compare episode 5 with its parquet rows.
    table = pq.read_table(next((contaminated_dataset / "data").rglob("*.parquet"))).to_pandas()
    rows = table[table.episode_index == 5].sort_values("frame_index")
    np.testing.assert_array_equal(batch.states[5], np.stack(rows["observation.state"])[: batch.horizon])


def test_truncation_length_is_configurable_and_checked(contaminated_dataset):
    assert load_episodes(contaminated_dataset, truncate=20).horizon == 20
    with pytest.raises(DatasetError, match="shorter than the truncation length 10000.*truncate<="):
        load_episodes(contaminated_dataset, truncate=10_000)


def test_episode_subset(contaminated_dataset):
    batch = load_episodes(contaminated_dataset, episodes=[3, 1, 7])
    assert batch.episode_index.tolist() == [1, 3, 7]
    with pytest.raises(DatasetError, match=r"Episodes \[99\] are not in"):
        load_episodes(contaminated_dataset, episodes=[1, 99])


def test_so101_layout_scores_without_labels_or_videos(so101_dataset, digest):
    before = digest(so101_dataset)
    batch = load_episodes(so101_dataset)
    assert batch.phase_source == "gripper"
    assert batch.state_names[batch.gripper_channel] == "gripper.pos"
    assert len(set(batch.lengths.tolist())) > 1
    # Every phase found over the whole episode, in order, none empty; the scored bounds are
    # those cut at the truncation length (a long episode's TRANSPORT may lie beyond it).
    assert batch.segmented.all()
    assert (batch.full_bounds[:, :, 1] > batch.full_bounds[:, :, 0]).all()
    assert (batch.full_bounds[:, -1, 1] == batch.lengths).all()
    assert (batch.bounds == np.minimum(batch.full_bounds, batch.horizon)).all()
    result = curate(so101_dataset, "uniform", metric="gripper_timing", score_all=True)
    assert len(result.kept_episodes) == 9
    assert result.scores.filter(regex="^score\\.(trajectory|PREGRASP|DESCEND|LIFT)\\.").notna().all().all()
    assert digest(so101_dataset) == before


def test_gripper_channel_override(so101_dataset):
    assert load_episodes(so101_dataset, gripper_channel="gripper.pos").gripper_channel == 5
    assert load_episodes(so101_dataset, gripper_channel=5).gripper_channel == 5
    with pytest.raises(DatasetError, match="gripper_channel='claw' is neither a state nor an action channel"):
        load_episodes(so101_dataset, gripper_channel="claw")


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="is not a LeRobotDataset: no meta/info.json"):
        load_episodes(tmp_path)


def test_missing_keys_name_the_fix(contaminated_dataset):
    with pytest.raises(DatasetError, match="no feature 'observation.joints' \\(state_key\\).*observation.state"):
        load_episodes(contaminated_dataset, state_key="observation.joints")
    with pytest.raises(DatasetError, match="action_key"):
        load_episodes(contaminated_dataset, action_key="act")


def _copy_with(source, tmp_path, edit):
    root = tmp_path / "copy"
    shutil.copytree(source, root)
    path = next((root / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    pq.write_table(edit(table), path)
    return root


def test_nan_and_inf_are_refused_with_the_episode(contaminated_dataset, tmp_path):
    def poison(table):
        states = table["observation.state"].to_pylist()
        idx = table["episode_index"].to_pylist().index(2)
        states[idx + 4][0] = float("nan")
        col = table.schema.get_field_index("observation.state")
        return table.set_column(col, "observation.state", pa.array(states, type=table.schema.field(col).type))

    root = _copy_with(contaminated_dataset, tmp_path, poison)
    with pytest.raises(DatasetError, match=r"observation.state has NaN or inf values in episodes \[2\]"):
        load_episodes(root)


def test_one_episode_is_refused(contaminated_dataset):
    with pytest.raises(DatasetError, match="1 episode\\(s\\) to rank; curation needs at least two"):
        load_episodes(contaminated_dataset, episodes=[0])


def test_no_labels_and_no_gripper_names_the_fix(contaminated_dataset, tmp_path):
    root = tmp_path / "nolabels"
    shutil.copytree(contaminated_dataset, root)
    info = json.loads((root / "meta" / "info.json").read_text())
    info["features"]["observation.state"]["names"] = [f"s{i}" for i in range(7)]
    # With the state's gripper unnamed, the action's gripper command is read instead.
    (root / "meta" / "info.json").write_text(json.dumps(info))
    from_action = load_episodes(root, phase_key=None)
    assert from_action.gripper_name == "action:gripper" and from_action.gripper_channel is None
    labelled = load_episodes(contaminated_dataset)
    assert np.abs(from_action.events[:, 0] - labelled.events[:, 0]).max() <= 2
    assert len(curate(from_action, "uniform", metric="gripper_timing").kept_episodes) == 18
    info["features"]["action"]["names"] = [f"a{i}" for i in range(4)]
    (root / "meta" / "info.json").write_text(json.dumps(info))
    batch = load_episodes(root, phase_key=None)
    assert batch.phase_source == "none" and batch.gripper is None
    assert set(batch.unsegmented) == {"no phase labels and no gripper channel"}
    # A phase-based strategy has nothing to score and says what to do instead ...
    with pytest.raises(DatasetError, match="--curation.strategy=global.*--dataset.gripper_channel="):
        curate(batch, "uniform", metric="smoothness")
    # ... a whole-trajectory one needs no phases and no gripper.
    assert len(curate(batch, "global", metric="smoothness").kept_episodes) == 18
    assert load_episodes(root, phase_key=None, gripper_channel=3).phase_source == "gripper"


def test_gripper_phases_match_labels_at_the_grasp(contaminated_dataset):
    labelled = load_episodes(contaminated_dataset)
    found = load_episodes(contaminated_dataset, phase_key=None)
    # The gripper closes within a frame or two of the labelled start of LIFT.
    gap = np.abs(found.bounds[:, Phase.LIFT, 0] - labelled.bounds[:, Phase.LIFT, 0])
    assert gap.max() <= 2


def test_a_repo_id_in_the_local_lerobot_cache_is_found(contaminated_dataset, tmp_path, monkeypatch):
    import lerobot.utils.constants as constants

    monkeypatch.setattr(constants, "HF_LEROBOT_HOME", tmp_path)
    (tmp_path / "someone").mkdir()
    (tmp_path / "someone" / "pick_place").symlink_to(contaminated_dataset)
    batch = load_episodes("someone/pick_place")
    assert batch.num_episodes == 24
    with pytest.raises(DatasetError, match="nothing is downloaded at curation time"):
        load_episodes("someone/not_downloaded")
