"""A metric is a plugin: registered in-process with `register_metric`, or installed by
another package under the `lerobot_phasecure.metrics` entry-point group and found by
`curate`, `phasecure score` and a `lerobot-train --dataset.filter` subprocess."""

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import lerobot_train, phasecure

from lerobot_phasecure import curate
from lerobot_phasecure.engine import metrics
from lerobot_phasecure.engine.metrics import Metric, register_metric

PLUGIN = '''
import numpy as np
from lerobot_phasecure.engine.metrics import Metric


class Stillness(Metric):
    """Minus the mean speed of the arm: a still episode scores high."""

    name = "stillness"

    def score(self, segments):
        speed = segments.speed()
        return np.where(segments.length > 0, -speed.sum(axis=1) / np.maximum(segments.length, 1), np.nan)
'''


def python_path(site: Path) -> dict:
    return {"PYTHONPATH": os.pathsep.join(p for p in (str(site), os.environ.get("PYTHONPATH", "")) if p)}


@pytest.fixture
def installed_plugin(tmp_path, monkeypatch):
    """A package installed as pip would lay it out on a path entry: its module and a
    dist-info folder whose entry_points.txt names the metric."""
    site = tmp_path / "site"
    (site / "my_metrics-0.1.dist-info").mkdir(parents=True)
    (site / "my_metrics.py").write_text(PLUGIN)
    (site / "my_metrics-0.1.dist-info" / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: my-metrics\nVersion: 0.1\n"
    )
    (site / "my_metrics-0.1.dist-info" / "entry_points.txt").write_text(
        "[lerobot_phasecure.metrics]\nstillness = my_metrics:Stillness\n"
    )
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(metrics, "METRICS", dict(metrics.METRICS))
    monkeypatch.setattr(metrics, "_entry_points_loaded", False)
    return site


def test_register_metric_makes_a_metric_usable_by_name(contaminated_dataset, monkeypatch):
    monkeypatch.setattr(metrics, "METRICS", dict(metrics.METRICS))

    @register_metric
    class LastGripper(Metric):
        name = "last_gripper"

        def score(self, segments):
            last = np.maximum(segments.length - 1, 0)
            return segments.gripper[np.arange(segments.num), last]

    assert "last_gripper" in metrics.metric_names()
    result = curate(contaminated_dataset, "global", metric="last_gripper")
    assert "score.trajectory.last_gripper" in result.scores
    with pytest.raises(ValueError, match="already registered"):
        register_metric(type("Other", (Metric,), {"name": "last_gripper"}))
    with pytest.raises(TypeError):
        register_metric(object)


def test_an_installed_metric_is_found_by_curate_and_the_command_line(installed_plugin, contaminated_dataset, tmp_path):
    assert "stillness" in metrics.metric_names()
    result = curate(contaminated_dataset, "uniform", metric="stillness")
    assert np.isfinite(result.scores["score.LIFT.stillness"]).all()
    out = tmp_path / "scores"
    phasecure(
        "score",
        f"--dataset.root={contaminated_dataset}",
        f"--output={out}",
        "--curation.strategy=global",
        "--curation.metric=stillness",
        env=python_path(installed_plugin),
    )
    table = pd.read_parquet(out.with_suffix(".parquet"))
    assert "score.trajectory.stillness" in table and "score.LIFT.stillness" in table  # score_all sees it too


@pytest.mark.slow
def test_an_installed_metric_drives_the_lerobot_train_filter(installed_plugin, contaminated_dataset, tmp_path):
    out = tmp_path / "train"
    lerobot_train(
        "--policy.type=phase_mlp",
        "--dataset.repo_id=local/pick_place",
        f"--dataset.root={contaminated_dataset}",
        "--dataset.filter=global",
        "--dataset.filter_metric=stillness",
        "--dataset.filter_keep=0.5",
        f"--output_dir={out}",
        env=python_path(installed_plugin),
    )
    config = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text())
    expected = curate(contaminated_dataset, "global", metric="stillness", keep_fraction=0.5).kept_episodes
    assert config["dataset"]["filter_kept_episodes"] == expected
