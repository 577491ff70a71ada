"""`lerobot-train --dataset.filter=...`: real lerobot-train subprocesses on a dataset the
tests write; which episodes each run trained on and which statistics it normalised with."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import clean_indices
from safetensors.numpy import load_file

from lerobot_phasecure import Selection, curate
from lerobot_phasecure.integration.filter import FilterError, kept_episode_stats

LEROBOT_TRAIN = str(Path(sys.executable).parent / "lerobot-train")
SELECTION = {
    "PREGRASP": "isolation_forest",
    "DESCEND": "knn_distance",
    "LIFT": "gripper_timing",
    "TRANSPORT": "smoothness",
}


def train(dataset, out, *args, check=True):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "CUDA_VISIBLE_DEVICES": ""}
    cmd = [
        LEROBOT_TRAIN,
        "--dataset.repo_id=local/pick_place",
        f"--dataset.root={dataset}",
        "--policy.type=phase_mlp",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=8",
        "--num_workers=0",
        "--trackio.enable=false",
        "--save_freq=2",
        f"--output_dir={out}",
        *args,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"lerobot-train failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return proc


def trained_on(out: Path) -> tuple[dict, dict]:
    """The run's saved dataset config and the normaliser statistics it saved."""
    model = out / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((model / "train_config.json").read_text())["dataset"]
    stats = load_file(next(model.glob("policy_preprocessor_step_*_normalizer_processor.safetensors")))
    return config, stats


def assert_stats_over(stats: dict, dataset: Path, episodes: list[int]):
    expected = kept_episode_stats(dataset, episodes)
    np.testing.assert_allclose(stats["observation.state.mean"], expected["observation.state"]["mean"], rtol=1e-5)
    np.testing.assert_allclose(stats["action.std"], expected["action"]["std"], rtol=1e-5)


@pytest.mark.slow  # a lerobot-train subprocess
def test_uniform_filter_trains_on_the_clean_episodes_with_their_statistics(contaminated_dataset, tmp_path):
    out = tmp_path / "uniform"
    train(
        contaminated_dataset,
        out,
        "--dataset.filter=uniform",
        "--dataset.filter_metric=gripper_timing",
        "--dataset.filter_keep=0.25",
    )
    config, stats = trained_on(out)
    clean = clean_indices(contaminated_dataset)
    assert config["episodes"] == config["filter_kept_episodes"] == clean
    assert config["filter"] == "uniform" and config["filter_keep"] == 0.25
    assert_stats_over(stats, contaminated_dataset, clean)
    everything = kept_episode_stats(contaminated_dataset, list(range(24)))
    assert not np.allclose(stats["observation.state.mean"], everything["observation.state"]["mean"], rtol=1e-5)


@pytest.mark.slow  # a lerobot-train subprocess
def test_no_filter_is_stock_lerobot(contaminated_dataset, tmp_path):
    out = tmp_path / "none"
    train(contaminated_dataset, out)
    config, stats = trained_on(out)
    assert config["filter"] == "none" and config["episodes"] is None and config["filter_kept_episodes"] is None
    saved = json.loads((contaminated_dataset / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(stats["observation.state.mean"], saved["observation.state"]["mean"], rtol=1e-5)


@pytest.mark.slow  # a lerobot-train subprocess
def test_phase_gated_reads_the_sweep_selection_and_ranks_only_given_episodes(contaminated_dataset, tmp_path):
    selection = tmp_path / "selection.json"
    Selection(
        phase_metrics=SELECTION,
        phase_success={p: 0.9 for p in SELECTION},
        uniform_metric="gripper_timing",
        threshold=0.6,
    ).save(selection)
    subset = list(range(0, 24, 2))
    excluded = [4, 10, 11]  # LeRobot 0.7's --dataset.exclude_episodes, applied before ranking (11 is not in subset)
    ranked = [e for e in subset if e not in excluded]
    out = tmp_path / "gated"
    train(
        contaminated_dataset,
        out,
        "--dataset.filter=phase_gated",
        f"--dataset.filter_phase_metrics={selection}",
        "--dataset.filter_keep=0.5",
        f"--dataset.episodes={json.dumps(subset)}",
        f"--dataset.exclude_episodes={json.dumps(excluded)}",
    )
    config, stats = trained_on(out)
    expected = curate(contaminated_dataset, "phase_gated", selection=selection, keep_fraction=0.5, episodes=ranked)
    assert config["filter_source_episodes"] == ranked and config["exclude_episodes"] == excluded
    assert config["episodes"] == expected.kept_episodes and len(expected.kept_episodes) == 5
    assert set(config["episodes"]) <= set(ranked)
    assert_stats_over(stats, contaminated_dataset, expected.kept_episodes)


@pytest.mark.slow  # a lerobot-train subprocess
def test_global_filter_and_resume_keeps_the_saved_episodes(contaminated_dataset, tmp_path):
    out = tmp_path / "global"
    train(contaminated_dataset, out, "--dataset.filter=global", "--dataset.filter_metric=smoothness")
    config, _ = trained_on(out)
    assert config["episodes"] == curate(contaminated_dataset, "global", metric="smoothness").kept_episodes
    # Resume from a checkpoint whose saved list differs from what ranking would give now:
    # the run must train on the saved list, not rank again.
    saved = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    full = json.loads(saved.read_text())
    full["dataset"]["filter_kept_episodes"] = [1, 4, 9]
    saved.write_text(json.dumps(full))
    train(contaminated_dataset, out, "--resume=true", f"--config_path={saved}", "--steps=4")
    config, stats = trained_on(out)
    assert config["episodes"] == [1, 4, 9]


@pytest.mark.slow  # a lerobot-train subprocess
def test_bad_filter_options_stop_before_training(contaminated_dataset, tmp_path):
    out = tmp_path / "bad"
    proc = train(contaminated_dataset, out, "--dataset.filter=best", check=False)
    assert proc.returncode != 0 and "Unknown --dataset.filter='best'" in proc.stderr + proc.stdout
    assert not (out / "checkpoints").exists()


@pytest.mark.parametrize(
    "options, message",
    [
        (
            {"filter": "sharpest"},
            "Unknown --dataset.filter='sharpest'. Filters are: none, global, uniform, phase_gated",
        ),
        ({"filter": "uniform", "filter_metric": "magic"}, "Unknown metric 'magic'"),
        ({"filter": "phase_gated", "filter_phase_metrics": "/no/such/selection.json"}, "does not exist"),
        ({"filter": "global", "filter_metric": "smoothness", "filter_keep": 0.01}, "keeps no episode"),
    ],
)
def test_filter_errors_name_the_problem(contaminated_dataset, options, message):
    from lerobot_phasecure.integration import filter as dataset_filter

    dataset_filter.install()
    with pytest.raises(FilterError, match=message):
        dataset_filter.FilteredDatasetConfig(repo_id="local/pick_place", root=str(contaminated_dataset), **options)


def test_gripper_channel_and_truncate_reach_curate(so101_dataset):
    """Real-robot layout (no phase labels, joint-space state, episodes of different lengths):
    the filter passes --dataset.filter_gripper_channel and --dataset.filter_truncate on."""
    from lerobot_phasecure.integration import filter as dataset_filter

    dataset_filter.install()
    options = {
        "filter": "uniform",
        "filter_metric": "gripper_timing",
        "filter_phase_key": None,
        "filter_gripper_channel": "gripper.pos",
        "filter_truncate": 60,
    }
    cfg = dataset_filter.FilteredDatasetConfig(repo_id="someone/so101_pick", root=str(so101_dataset), **options)
    expected = curate(
        so101_dataset, "uniform", metric="gripper_timing", phase_key=None, gripper_channel="gripper.pos", truncate=60
    )
    assert cfg.episodes == cfg.filter_kept_episodes == expected.kept_episodes
    assert expected.settings["truncate"] == 60
    by_index = dataset_filter.FilteredDatasetConfig(
        repo_id="someone/so101_pick", root=str(so101_dataset), **{**options, "filter_gripper_channel": "5"}
    )
    assert by_index.episodes == cfg.episodes  # gripper.pos is state channel 5
    with pytest.raises(FilterError, match="gripper_channel='wrist' is neither a state nor an action channel"):
        dataset_filter.FilteredDatasetConfig(
            repo_id="someone/so101_pick", root=str(so101_dataset), **{**options, "filter_gripper_channel": "wrist"}
        )
    with pytest.raises(FilterError, match="truncate"):
        dataset_filter.FilteredDatasetConfig(
            repo_id="someone/so101_pick", root=str(so101_dataset), **{**options, "filter_truncate": 100_000}
        )


def test_exclude_episodes_are_not_ranked(contaminated_dataset):
    from lerobot_phasecure.integration import filter as dataset_filter

    dataset_filter.install()
    clean = clean_indices(contaminated_dataset)
    cfg = dataset_filter.FilteredDatasetConfig(
        repo_id="local/pick_place",
        root=str(contaminated_dataset),
        filter="uniform",
        filter_metric="gripper_timing",
        filter_keep=0.25,
        exclude_episodes=clean[:2],
    )
    assert cfg.filter_source_episodes == [e for e in range(24) if e not in clean[:2]]
    assert not set(cfg.episodes) & set(clean[:2]) and len(cfg.episodes) == 5  # 25% of 22
    with pytest.raises(FilterError, match="leave no episode"):
        dataset_filter.FilteredDatasetConfig(
            repo_id="local/pick_place",
            root=str(contaminated_dataset),
            filter="uniform",
            filter_metric="gripper_timing",
            episodes=[1, 2],
            exclude_episodes=[1, 2],
        )


def test_supported_lerobot_range_matches_the_package_pins():
    import tomllib

    from lerobot_phasecure.integration.filter import SUPPORTED_LEROBOT, unsupported_lerobot_message

    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
    pins = [
        d for d in project["dependencies"] + project["optional-dependencies"]["training"] if d.startswith("lerobot[")
    ]
    assert len(pins) == 2 and all(d.split("]", 1)[1] == SUPPORTED_LEROBOT for d in pins), pins
    from importlib.metadata import version

    assert unsupported_lerobot_message(version("lerobot")) is None  # the installed LeRobot is a supported one
    for ok in ("0.7.1", "0.7.3", "0.7.2rc1"):
        assert unsupported_lerobot_message(ok) is None, ok
    for old in ("0.6.1", "0.7.0", "0.8.0", "1.0.0"):
        assert f"found {old}" in unsupported_lerobot_message(old), old


def test_lerobot_0_6_stops_with_the_reason(monkeypatch):
    """LeRobot 0.6 (or any version outside the range) is not supported: the filter refuses
    to install, and a lerobot-train command line that asks for this plugin stops with the
    reason instead of LeRobot's bare 'unrecognized arguments'."""
    from lerobot_phasecure.integration import filter as dataset_filter
    from lerobot_phasecure.integration import plugin

    monkeypatch.setattr(dataset_filter, "_lerobot_version", lambda: "0.6.1")
    monkeypatch.setattr(dataset_filter, "_installed", False)
    with pytest.raises(RuntimeError, match=r"supports LeRobot 0\.7\.x .*found 0\.6\.1.*pip install"):
        dataset_filter.install()
    for argv in (
        ["lerobot-train", "--dataset.filter=uniform"],
        ["lerobot-train", "--policy.type", "phase_mlp"],
        ["lerobot-eval", "--env.type=phasecure_libero"],
    ):
        monkeypatch.setattr(sys, "argv", argv)
        with pytest.raises(SystemExit, match="found 0.6.1"):
            plugin.register()
    monkeypatch.setattr(sys, "argv", ["lerobot-train", "--policy.type=act"])
    plugin.register()  # another policy: a warning, nothing registered, no stop
