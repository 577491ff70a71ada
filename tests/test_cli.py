"""`phasecure score` and `phasecure curate` as a user runs them, in real subprocesses."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from conftest import clean_indices

KEEP_CLEAN = ["--curation.strategy=uniform", "--curation.metric=gripper_timing", "--curation.keep_fraction=0.25"]


def phasecure(*args, check=True):
    proc = subprocess.run(
        [sys.executable, "-m", "lerobot_phasecure.cli", *args], capture_output=True, text=True, timeout=300
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"phasecure {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def test_score_writes_table_and_report(contaminated_dataset, tmp_path):
    out = tmp_path / "scores"
    phasecure("score", f"--dataset.root={contaminated_dataset}", f"--output={out}")
    table = pd.read_parquet(out.with_suffix(".parquet"))
    assert len(table) == 24 and "score.LIFT.gripper_timing" in table
    csv = pd.read_csv(out.with_suffix(".csv"))
    csv["unsegmented"] = csv["unsegmented"].fillna("")  # an empty reason reads back as NaN
    pd.testing.assert_frame_equal(table, csv, check_dtype=False)
    html = out.with_suffix(".html").read_text()
    assert "Against ground truth" in html and "Length confound check" in html and "data:image/png" in html


def test_curate_keeps_the_clean_episodes_in_a_new_dataset(contaminated_dataset, tmp_path, digest):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    before = digest(contaminated_dataset)
    out = tmp_path / "curated"
    phasecure("curate", f"--dataset.root={contaminated_dataset}", f"--output_root={out}", *KEEP_CLEAN)
    assert digest(contaminated_dataset) == before

    settings = json.loads((out / "phasecure" / "curation.json").read_text())
    clean = clean_indices(contaminated_dataset)
    assert settings["kept_episodes"] == clean
    assert settings["strategy"] == "uniform" and settings["keep_fraction"] == 0.25
    assert (out / "phasecure" / "scores.parquet").is_file() and (out / "phasecure" / "report.html").is_file()

    curated = LeRobotDataset("local/curated", root=out)
    source = LeRobotDataset("local/source", root=contaminated_dataset)
    assert curated.meta.total_episodes == len(clean)
    # Statistics are recomputed over the kept episodes only.
    kept_states = np.concatenate(
        [np.stack(source.hf_dataset.filter(lambda e: e["episode_index"] == i)["observation.state"]) for i in clean]
    )
    np.testing.assert_allclose(
        curated.meta.stats["observation.state"]["mean"], kept_states.mean(axis=0), rtol=1e-4, atol=1e-6
    )
    assert not np.allclose(
        source.meta.stats["observation.state"]["mean"], kept_states.mean(axis=0), rtol=1e-4, atol=1e-6
    )


def test_existing_or_overlapping_output_is_refused_and_nothing_written(contaminated_dataset, tmp_path, digest):
    before = digest(contaminated_dataset)
    existing = tmp_path / "exists"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    proc = phasecure("curate", f"--dataset.root={contaminated_dataset}", f"--output_root={existing}", check=False)
    assert proc.returncode != 0 and "already exists" in proc.stderr and "--overwrite=true" in proc.stderr
    assert (existing / "keep.txt").read_text() == "mine"
    for bad in (contaminated_dataset, contaminated_dataset / "curated"):
        proc = phasecure("curate", f"--dataset.root={contaminated_dataset}", f"--output_root={bad}", check=False)
        assert proc.returncode != 0 and "overlaps the source dataset" in proc.stderr
    assert digest(contaminated_dataset) == before
    # With --overwrite the old folder is replaced in one step.
    phasecure(
        "curate", f"--dataset.root={contaminated_dataset}", f"--output_root={existing}", "--overwrite=true", *KEEP_CLEAN
    )
    assert not (existing / "keep.txt").exists() and (existing / "meta" / "info.json").is_file()
    assert not list(tmp_path.glob(".exists.tmp-*"))


def test_bad_input_errors_name_the_problem(contaminated_dataset, tmp_path):
    proc = phasecure("score", f"--dataset.root={tmp_path}", check=False)
    assert proc.returncode != 0 and "is not a LeRobotDataset" in proc.stderr
    proc = phasecure("score", f"--dataset.root={contaminated_dataset}", "--curation.metric=sparkle", check=False)
    assert proc.returncode != 0 and "Unknown metric 'sparkle'" in proc.stderr
    assert not (tmp_path / "scores.parquet").exists()
    proc = phasecure("nonsense", check=False)
    assert proc.returncode == 2 and "unknown subcommand" in proc.stderr


@pytest.mark.parametrize("sub", ["score", "curate"])
def test_help_explains_every_option(sub):
    text = " ".join(phasecure(sub, "--help").stdout.split())  # undo argparse line wrapping
    for option in (
        "--dataset.root",
        "--dataset.phase_key",
        "--dataset.truncate",
        "--curation.strategy",
        "--curation.keep_fraction",
        "--curation.selection",
    ):
        assert option in text
    assert "Fraction of episodes kept" in text and "gripper-state transitions" in text


def test_push_to_hub_uploads_with_a_provenance_card(contaminated_dataset, tmp_path, monkeypatch):
    # Only the hub is mocked: the dataset is really written and really read back.
    import huggingface_hub

    from lerobot_phasecure.cli import curate as curate_script
    from lerobot_phasecure.cli.configs import CurateConfig, CurationSettings, DatasetSource

    calls = {}
    monkeypatch.setattr(huggingface_hub.HfApi, "create_repo", lambda self, **kw: calls.setdefault("create_repo", kw))
    monkeypatch.setattr(huggingface_hub.HfApi, "upload_folder", lambda self, **kw: calls.setdefault("upload", kw))
    monkeypatch.setattr(huggingface_hub.HfApi, "create_tag", lambda self, *a, **kw: calls.setdefault("tag", kw))
    monkeypatch.setattr(huggingface_hub.HfApi, "delete_tag", lambda self, *a, **kw: None)
    monkeypatch.setattr(
        huggingface_hub.DatasetCard, "push_to_hub", lambda self, **kw: calls.setdefault("card", (str(self), kw))
    )
    out = tmp_path / "pushed"
    cfg = CurateConfig(
        dataset=DatasetSource(root=str(contaminated_dataset)),
        output_root=str(out),
        output_repo_id="me/pick_place_curated",
        push_to_hub=True,
        private=True,
        curation=CurationSettings(strategy="uniform", metric="gripper_timing"),
    )
    curate_script.run(cfg)
    assert calls["create_repo"]["repo_id"] == "me/pick_place_curated" and calls["create_repo"]["private"] is True
    assert calls["upload"]["folder_path"] == out
    card, kw = calls["card"]
    assert kw["repo_id"] == "me/pick_place_curated"
    assert "phasecure" in card and "`uniform`" in card and "gripper_timing" in card and "18 episodes" in card
