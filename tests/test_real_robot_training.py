"""Training on curated real-robot-shaped data with stock `lerobot-train` subprocesses: the
phase-conditioned policy on an SO-101 copy whose phases `phasecure curate` wrote, and a
stock LeRobot policy (ACT) through `--dataset.filter`."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import lerobot_train

from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

pytestmark = pytest.mark.slow

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled", "CUDA_VISIBLE_DEVICES": ""}


def test_phase_mlp_trains_on_a_curated_so101_copy_with_its_phases_written(so101_rest_closed, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, episodes = so101_rest_closed
    curated = tmp_path / "curated"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "lerobot_phasecure.cli",
            "curate",
            f"--dataset.root={root}",
            f"--output_root={curated}",
            "--output_repo_id=someone/so101_curated",
            "--curation.strategy=uniform",
            "--curation.metric=gripper_timing",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((curated / "meta" / "info.json").read_text())
    assert info["features"]["observation.phase"]["dtype"] == "int64"
    assert info["features"]["observation.phase"]["shape"] == [1]
    scores = json.loads((curated / "phasecure" / "curation.json").read_text())
    dataset = LeRobotDataset("someone/so101_curated", root=curated)
    frames = dataset.hf_dataset.with_format("numpy")[:]
    # The phases written are the ones found: LIFT starts at each kept episode's grasp.
    from lerobot_phasecure.engine.episodes import load_episodes

    batch = load_episodes(root)
    row = {int(e): i for i, e in enumerate(batch.episode_index)}
    for new, old in enumerate(scores["kept_episodes"]):
        phase = frames["observation.phase"][frames["episode_index"] == new].reshape(-1)
        assert phase.min() == 0 and phase.max() == 3 and (np.diff(phase) >= 0).all()
        assert int(np.argmax(phase == 2)) == batch.events[row[old], 0]
    out = tmp_path / "train"
    lerobot_train(
        "--policy.type=phase_mlp",
        "--dataset.repo_id=someone/so101_curated",
        f"--dataset.root={curated}",
        f"--output_dir={out}",
    )
    assert (out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()


def test_act_trains_through_the_filter_on_a_dataset_with_images(tmp_path):
    episodes = make_episodes(
        6,
        num_defective=2,
        seed=31,
        joint_space=True,
        gripper_profile="rest_closed",
        pregrasp_frames=(20, 24),
        transport_frames=(24, 30),
    )
    rng = np.random.default_rng(0)
    camera = {
        "observation.images.front": (
            {"dtype": "image", "shape": (32, 32, 3), "names": ["height", "width", "channels"]},
            lambda e, t: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8),
        )
    }
    root = write_dataset(
        episodes,
        tmp_path / "with_camera",
        repo_id="someone/with_camera",
        with_phase_labels=False,
        extra_features=camera,
    )
    out = tmp_path / "act"
    lerobot_train(
        "--policy.type=act",
        "--policy.pretrained_backbone_weights=null",
        "--policy.chunk_size=5",
        "--policy.n_action_steps=5",
        "--policy.dim_model=64",
        "--policy.dim_feedforward=128",
        "--dataset.repo_id=someone/with_camera",
        f"--dataset.root={root}",
        "--dataset.filter=uniform",
        "--dataset.filter_metric=gripper_timing",
        "--dataset.filter_keep=0.5",
        f"--output_dir={out}",
    )
    model = out / "checkpoints" / "last" / "pretrained_model"
    assert (model / "model.safetensors").is_file()
    config = json.loads((model / "train_config.json").read_text())
    kept = config["dataset"]["filter_kept_episodes"]
    assert len(kept) == 3 and config["dataset"]["episodes"] == kept
    assert not set(kept) & set(np.flatnonzero(episodes.defective).tolist())
