"""Curation never reads ground truth.

A generated dataset keeps its ground truth (which episodes are defective, where the release
happened) in `phasecure_ground_truth.json` beside the data (`engine.diagnostics`,
`testbed/generate.py`). Only the report, the experiments' detection tables and the cells'
AUROC may read it. Here two copies of one dataset are curated, one with that file and one
without it, and everything curation decides must be the same: the kept episodes, every
score and rank, the settings, the curated copy's data. Checked for `curate()`, for
`phasecure curate` (a real subprocess) and for the `lerobot-train --dataset.filter` path:
`FilteredDatasetConfig.__post_init__`, which is what a `lerobot-train` subprocess runs when
draccus builds its dataset config, so no training subprocess is needed.

How it fails: if anything on these paths read the ground truth to score or rank, the copy
without it would score differently or raise. The scores cache (`curation._SCORE_CACHE`) is
keyed by the loaded batch, and each call here loads its own copy, so neither copy is served
the other's scores. The file is checked to be present (and to name defective episodes) in
one copy and gone from the other, and the `phasecure curate` report shows its
"Against ground truth" section for the first copy only: the CLI does read the file when it
is there, for the report, and for nothing else.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from conftest import phasecure, tree_digest

from lerobot_phasecure import curate
from lerobot_phasecure.engine.diagnostics import GROUND_TRUTH_FILE, load_ground_truth

SELECTION = {
    "PREGRASP": "isolation_forest",
    "DESCEND": "knn_distance",
    "LIFT": "gripper_timing",
    "TRANSPORT": "smoothness",
}
# Strategies that between them use every candidate metric, the fitted ones included, each
# aggregation and the automatic keep rule.
CASES = [
    {"strategy": "uniform", "metric": "gripper_timing", "keep_fraction": 0.75},
    {"strategy": "global", "metric": "smoothness", "keep_fraction": 0.5},
    {"strategy": "global", "metric": "trajectory_alignment", "keep_fraction": 0.5},
    {"strategy": "global", "metric": "action_entropy", "keep_fraction": 0.5},
    {"strategy": "phase_gated", "phase_metrics": SELECTION, "keep_fraction": 0.75},
    {"strategy": "phase_gated", "phase_metrics": SELECTION, "aggregate": "weighted", "keep_fraction": 0.75},
    {"strategy": "phase_gated", "phase_metrics": SELECTION, "aggregate": "worst_phase", "keep_fraction": 0.75},
    {"strategy": "uniform", "metric": "gripper_timing", "keep_fraction": "auto"},
]


@pytest.fixture
def two_copies(contaminated_dataset, tmp_path) -> tuple[Path, Path]:
    """The same dataset twice: with its ground-truth file, and with that file deleted."""
    with_truth = tmp_path / "with_truth" / "pick_place"
    without_truth = tmp_path / "without_truth" / "pick_place"
    shutil.copytree(contaminated_dataset, with_truth)
    shutil.copytree(contaminated_dataset, without_truth)
    (without_truth / GROUND_TRUTH_FILE).unlink()

    truth = load_ground_truth(with_truth)
    assert (with_truth / GROUND_TRUTH_FILE).is_file()
    assert truth is not None and truth["defective"].any() and not truth["defective"].all()
    assert not (without_truth / GROUND_TRUTH_FILE).exists()
    assert load_ground_truth(without_truth) is None
    # Apart from that one file the two copies are the same bytes.
    (tmp_path / "probe").mkdir()
    shutil.copytree(with_truth, tmp_path / "probe" / "pick_place", ignore=shutil.ignore_patterns(GROUND_TRUTH_FILE))
    assert tree_digest(tmp_path / "probe" / "pick_place") == tree_digest(without_truth)
    return with_truth, without_truth


def comparable_settings(settings: dict) -> dict:
    """The settings without the dataset's path, the one thing that must differ."""
    return {k: v for k, v in settings.items() if k not in ("dataset", "source")}


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(str(v) for v in c.values() if not isinstance(v, dict)))
def test_curate_is_the_same_without_the_ground_truth(two_copies, case):
    with_truth, without_truth = two_copies
    a = curate(with_truth, **case)
    b = curate(without_truth, **case)
    assert 0 < len(a.kept_episodes) <= 24
    assert a.kept_episodes == b.kept_episodes
    pd.testing.assert_frame_equal(a.scores, b.scores, check_exact=True)
    assert comparable_settings(a.settings) == comparable_settings(b.settings)


def test_filter_keeps_the_same_episodes_without_the_ground_truth(two_copies):
    from lerobot_phasecure.integration import filter as dataset_filter

    dataset_filter.install()
    with_truth, without_truth = two_copies
    options = [
        {"filter": "uniform", "filter_metric": "gripper_timing", "filter_keep": 0.25},
        {"filter": "global", "filter_metric": "knn_distance", "filter_keep": 0.5},
        {"filter": "phase_gated", "filter_phase_metrics": json.dumps(SELECTION), "filter_keep": 0.75},
    ]
    for option in options:
        kept = []
        for root in (with_truth, without_truth):
            cfg = dataset_filter.FilteredDatasetConfig(repo_id="local/pick_place", root=str(root), **option)
            assert cfg.episodes == cfg.filter_kept_episodes
            kept.append(cfg.filter_kept_episodes)
        assert kept[0] == kept[1], option
        assert kept[0] and len(kept[0]) < 24


def test_phasecure_curate_is_the_same_without_the_ground_truth(two_copies, tmp_path):
    with_truth, without_truth = two_copies
    selection = tmp_path / "selection.json"
    selection.write_text(json.dumps({"phase_metrics": SELECTION}))
    outputs = []
    for root in (with_truth, without_truth):
        out = root.parent / "curated"
        phasecure(
            "curate",
            f"--dataset.root={root}",
            f"--output_root={out}",
            "--curation.strategy=phase_gated",
            f"--curation.selection={selection}",
        )
        outputs.append(out)
    a, b = outputs
    settings = [json.loads((o / "phasecure" / "curation.json").read_text()) for o in outputs]
    assert settings[0]["kept_episodes"] == settings[1]["kept_episodes"]
    assert comparable_settings(settings[0]) == comparable_settings(settings[1])
    pd.testing.assert_frame_equal(
        pd.read_parquet(a / "phasecure" / "scores.parquet"),
        pd.read_parquet(b / "phasecure" / "scores.parquet"),
        check_exact=True,
    )
    assert tree_digest(a / "data") == tree_digest(b / "data")
    assert tree_digest(a / "meta") == tree_digest(b / "meta")
    # The report is the one consumer of the ground truth: present for the first copy only.
    assert "Against ground truth" in (a / "phasecure" / "report.html").read_text()
    assert "Against ground truth" not in (b / "phasecure" / "report.html").read_text()
