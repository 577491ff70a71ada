"""Real-robot-shaped LeRobot data end to end: an SO-101 whose gripper rests closed, one that
starts open, a bimanual arm with two grippers and a dexterous-hand robot with no gripper
and odd feature names. Each is a real LeRobotDataset folder written by the fixtures."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import REST_CLOSED, phasecure

from lerobot_phasecure import curate
from lerobot_phasecure.engine.episodes import DatasetError, load_episodes
from lerobot_phasecure.engine.phases import Phase


def openings(episodes, e: int, level: float) -> tuple[int, int]:
    """From the generated signal: the first frame the gripper opens past `level` (the
    approach), and the first frame it opens past it again after the grasp (the release)."""
    g = episodes.states[e][:, -1]
    grasp = int(np.argmax(episodes.phases[e] == Phase.LIFT))
    above = g > level
    approach = int(np.argmax(above))
    closed = grasp + int(np.argmax(~above[grasp:]))  # the fingers are shut on the object
    after = np.flatnonzero(above[closed:])
    return approach, closed + int(after[0]) if after.size else -1


@pytest.mark.parametrize("fixture, level", [("so101_rest_closed", 20.0), ("so101_start_open", 20.0)])
def test_grasp_lies_after_the_approach_opening_and_before_the_release(fixture, level, request):
    root, episodes = request.getfixturevalue(fixture)
    batch = load_episodes(root)
    assert batch.phase_source == "gripper" and batch.gripper_name == "state:gripper.pos"
    never = np.flatnonzero(episodes.defect == "never_grasps")
    assert len(never) == 1
    for e in range(batch.num_episodes):
        if e in never:
            assert batch.unsegmented[e] != "" and (batch.full_bounds[e] == 0).all()
            continue
        approach, release_opening = openings(episodes, e, level)
        grasp, release = batch.events[e]
        true_grasp = int(np.argmax(episodes.phases[e] == Phase.LIFT))
        assert batch.unsegmented[e] == ""
        assert approach < grasp < release_opening, (e, approach, grasp, release_opening)
        assert abs(grasp - true_grasp) <= 3 and abs(release - release_opening) <= 3
        assert batch.full_bounds[e, Phase.LIFT, 0] == grasp
        assert batch.full_bounds[e, Phase.TRANSPORT, 1] == batch.lengths[e]
    if fixture == "so101_rest_closed":
        assert batch.meta["gripper_levels"]["start_closed"] is True
        assert 9 < batch.meta["gripper_levels"]["hold"] < 12


@pytest.mark.parametrize("fixture", ["so101_rest_closed", "so101_start_open"])
def test_the_episode_that_never_grasps_ranks_last_and_is_dropped(fixture, request, tmp_path, digest):
    root, episodes = request.getfixturevalue(fixture)
    never = int(np.flatnonzero(episodes.defect == "never_grasps")[0])
    before = digest(root)
    out = tmp_path / "scores"
    proc = phasecure(
        "score",
        f"--dataset.root={root}",
        f"--output={out}",
        "--curation.strategy=uniform",
        "--curation.metric=gripper_timing",
    )
    table = pd.read_parquet(out.with_suffix(".parquet"))
    row = table.set_index("episode_index").loc[never]
    assert row["unsegmented"] != "" and row["position"] == len(table) and not row["kept"]
    assert (row.filter(like="rank.LIFT.") == 0).all() and np.isfinite(row["score.trajectory.smoothness"])
    assert (table.drop(index=table.index[table.episode_index == never])["unsegmented"] == "").all()
    assert {"grasp_frame", "release_frame", "lowest_segment"} <= set(table.columns)
    settings = json.loads(out.with_suffix(".json").read_text())
    assert list(settings["unsegmented_episodes"]) == [str(never)]
    assert "1 of" in proc.stderr and "have no phases" in proc.stderr  # warned once, with the count
    assert proc.stderr.count("have no phases") == 1
    html = out.with_suffix(".html").read_text()
    assert "1 episode(s) without phases" in html and "Every episode, best first" in html
    assert "Gripper signal and the phases found" in html

    curated = tmp_path / "curated"
    phasecure(
        "curate",
        f"--dataset.root={root}",
        f"--output_root={curated}",
        "--curation.strategy=uniform",
        "--curation.metric=gripper_timing",
    )
    kept = json.loads((curated / "phasecure" / "curation.json").read_text())["kept_episodes"]
    assert never not in kept and len(kept) == int(0.75 * len(episodes.states))
    assert digest(root) == before


def test_bimanual_arm_uses_one_gripper_and_says_how_to_choose(bimanual_dataset, tmp_path, caplog):
    root, episodes = bimanual_dataset
    batch = load_episodes(root)
    assert batch.gripper_name == "state:left_gripper.pos"
    assert "left_gripper.pos, right_gripper.pos" in caplog.text and "--dataset.gripper_channel" in caplog.text
    assert batch.segmented.all()
    result = curate(
        batch, "uniform", metric="gripper_timing", keep=len(episodes.states) - int(episodes.defective.sum())
    )
    assert result.dropped_episodes == np.flatnonzero(episodes.defective).tolist()
    # The other gripper, chosen by name, never moves: no phases, and the error says what to do.
    right = load_episodes(root, gripper_channel="right_gripper.pos")
    assert not right.segmented.any() and set(right.unsegmented) == {"the gripper never moves"}
    with pytest.raises(DatasetError, match="--curation.strategy=global"):
        curate(right, "uniform", metric="gripper_timing")
    curated = tmp_path / "curated"
    phasecure(
        "curate",
        f"--dataset.root={root}",
        f"--output_root={curated}",
        "--curation.strategy=uniform",
        "--curation.metric=gripper_timing",
    )


def test_dexterous_hands_without_a_gripper_curate_over_the_whole_trajectory(dexterous_dataset, tmp_path):
    root, episodes = dexterous_dataset
    keys = ["--dataset.state_key=state", "--dataset.action_key=actions"]
    # The default strategy needs phases: refused with the way forward, no traceback.
    proc = phasecure("score", f"--dataset.root={root}", *keys, f"--output={tmp_path / 's'}", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "error:" in proc.stderr and "--curation.strategy=global" in proc.stderr
    # The default keys are wrong for this robot: the error names the flag and the keys it has.
    proc = phasecure("score", f"--dataset.root={root}", check=False)
    assert proc.returncode == 2 and "--dataset.state_key=" in proc.stderr and "'state'" in proc.stderr
    out = tmp_path / "scores"
    whole = ["--curation.strategy=global", "--curation.metric=smoothness"]
    phasecure("score", f"--dataset.root={root}", *keys, *whole, f"--output={out}")
    table = pd.read_parquet(out.with_suffix(".parquet"))
    planted = np.flatnonzero(episodes.defective).tolist()
    assert len(planted) == 5
    assert sorted(table.loc[~table["kept"], "episode_index"]) == planted
    curated = tmp_path / "curated"
    phasecure("curate", f"--dataset.root={root}", *keys, *whole, f"--output_root={curated}")
    assert json.loads((curated / "phasecure" / "curation.json").read_text())["dropped_episodes"] == planted


def test_refused_input_is_one_error_line_with_status_2(contaminated_dataset, tmp_path):
    proc = phasecure("score", f"--dataset.root={tmp_path / 'nowhere'}", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ") and "is not a LeRobotDataset" in proc.stderr
    proc = phasecure("score", f"--dataset.root={contaminated_dataset}", "--dataset.episodes=[0,99]", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "Episodes [99] are not in" in proc.stderr and "it has 24 episodes, indices 0-23" in proc.stderr
    proc = phasecure("curate", f"--dataset.root={contaminated_dataset}", check=False)
    assert proc.returncode == 2 and "error: Give the curated dataset's root: --output_root" in proc.stderr
    # --debug keeps the traceback for a bug report.
    proc = phasecure("score", f"--dataset.root={tmp_path / 'nowhere'}", "--debug", check=False)
    assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_select_chooses_metrics_from_four_good_and_four_bad(contaminated_dataset, tmp_path):
    truth = json.loads((contaminated_dataset / "phasecure_ground_truth.json").read_text())["episodes"]
    clean = [e["episode_index"] for e in truth if not e["defective"]]
    bad = [e["episode_index"] for e in truth if e["defective"]]
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps({"good": clean[:4], "bad": bad[:4]}))
    out = tmp_path / "selection.json"
    proc = phasecure("select", f"--dataset.root={contaminated_dataset}", f"--labels.file={labels}", f"--output={out}")
    assert "4 good and 4 bad" in proc.stdout
    selection = json.loads(out.read_text())
    assert set(selection["phase_metrics"]) == {p.name for p in Phase}
    # The early release lives in LIFT; the gripper separates those labels perfectly there, so
    # the metric chosen for LIFT does too (ties go to the label-free separation).
    assert selection["label_auroc"]["LIFT"]["gripper_timing"] == 1.0 and selection["label_separation"]["LIFT"] == 1.0
    assert selection["labels"] == {"good": 4, "bad": 4} and selection["uniform_metric"]
    # The same file drives curate (and the lerobot-train filter), ranking every episode.
    result = curate(contaminated_dataset, "phase_gated", selection=out, keep_fraction=0.25)
    assert result.settings["phase_metrics"] == selection["phase_metrics"]
    assert len(result.kept_episodes) == 6
    text = " ".join(phasecure("select", "--help").stdout.split())
    assert "ONLY to choose metrics" in text and "--labels.feature" in text


def test_select_takes_labels_from_a_success_flag_and_flips_a_metric_that_points_down(tmp_path):
    from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

    episodes = make_episodes(
        16, num_defective=8, seed=21, joint_space=True, gripper_profile="rest_closed", transport_frames=(30, 50)
    )
    success = {
        "next.success": (
            {"dtype": "bool", "shape": (1,), "names": None},
            lambda e, t: np.array([not episodes.defective[e] and t == len(episodes.states[e]) - 1]),
        )
    }
    root = write_dataset(episodes, tmp_path / "flagged", with_phase_labels=False, extra_features=success)
    out = tmp_path / "selection.json"
    phasecure("select", f"--dataset.root={root}", "--labels.feature=next.success", f"--output={out}")
    selection = json.loads(out.read_text())
    assert selection["labels"] == {"good": 8, "bad": 8}
    auroc = selection["label_auroc"]
    # Directions come from the labels: every pair below 0.5 that the selection uses is flipped.
    for key, sign in selection["directions"].items():
        segment, metric = key.split(".", 1)
        assert sign == -1 and auroc[segment][metric] < 0.5
    chosen = {**selection["phase_metrics"], "trajectory": selection["global_metric"]}
    for segment, metric in chosen.items():
        a = auroc[segment][metric]
        assert max(a, 1 - a) == max(max(v, 1 - v) for v in auroc[segment].values())
    result = curate(root, "phase_gated", selection=out, keep=8)
    assert sorted(result.kept_episodes) == np.flatnonzero(~episodes.defective).tolist()


def test_rest_closed_gripper_timing_sees_the_early_release(so101_rest_closed):
    # Closed is "nearer the held reading than the open one" when episodes start closed at
    # rest: the release to 25-30 is open, though far from the approach's 30-39.
    root, episodes = so101_rest_closed
    result = curate(
        root,
        "global",
        metric="gripper_timing",
        phase="LIFT",
        keep=REST_CLOSED["num_episodes"] - REST_CLOSED["num_defective"] - REST_CLOSED["never_grasp"],
    )
    assert result.dropped_episodes == np.flatnonzero(episodes.defective).tolist()


def test_the_online_tracker_follows_the_offline_phases_causally(so101_rest_closed):
    from lerobot_phasecure.engine.phases import GripperPhaseTracker, labels_from_bounds

    root, _ = so101_rest_closed
    batch = load_episodes(root)
    tracker = GripperPhaseTracker.from_batch(batch)
    agree = []
    for i in np.flatnonzero(batch.segmented):
        offline = labels_from_bounds(batch.full_bounds[i : i + 1], int(batch.lengths[i]))[0]
        offline[offline == Phase.DESCEND] = Phase.PREGRASP  # known only in hindsight
        tracker.reset()
        online = np.array([tracker.update(g) for g in batch.gripper_full[i]])
        lift = int(np.argmax(online == Phase.LIFT))
        assert batch.events[i, 0] <= lift <= batch.events[i, 0] + tracker.min_run  # never before the grasp
        assert (np.diff(online) >= 0).all() and online[-1] == Phase.TRANSPORT
        agree.append((online == offline).mean())
    assert min(agree) > 0.85
