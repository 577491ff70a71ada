"""Training the phase_mlp policy: a real `lerobot-train` run, the in-process trainer, bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import FEATURES, make_synthetic_dataset
from safetensors.torch import load_file

from lerobot_phasecure.policies.phase_mlp.modeling_phase_mlp import PhaseMLPPolicy
from lerobot_phasecure.policies.phase_mlp.training import TrainingDataError, load_frames, train_policy

VENV_BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory) -> Path:
    return make_synthetic_dataset(tmp_path_factory.mktemp("data") / "synthetic", num_episodes=6, seed=0)


def _run_policy(path: Path, frames: dict[str, np.ndarray]) -> np.ndarray:
    """Actions of a checkpoint (policy + its saved processors) for every frame, unnormalised."""
    from lerobot.policies import make_pre_post_processors

    policy = PhaseMLPPolicy.from_pretrained(path)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(path))
    batch = {
        "observation.state": torch.as_tensor(frames["observation.state"]),
        "observation.phase": torch.as_tensor(frames["observation.phase"]),
    }
    return post(policy.select_action(pre(batch))).numpy()


@pytest.mark.slow
def test_lerobot_train_finds_and_trains_the_policy(dataset_root, tmp_path):
    """Stock lerobot-train, no plugin flag: discovery imports lerobot_policy_phasecure."""
    out = tmp_path / "run"
    cmd = [
        str(VENV_BIN / "lerobot-train"),
        "--policy.type=phase_mlp",
        "--dataset.repo_id=local/synthetic",
        f"--dataset.root={dataset_root}",
        "--policy.device=cpu",
        "--steps=20",
        "--batch_size=32",
        "--trackio.enable=false",
        f"--output_dir={out}",
        "--policy.push_to_hub=false",
        "--num_workers=0",
        "--save_freq=20",
        "--log_freq=10",
    ]
    result = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((ckpt / "config.json").read_text())["type"] == "phase_mlp"
    pre_cfg = json.loads((ckpt / "policy_preprocessor.json").read_text())
    normaliser = next(s for s in pre_cfg["steps"] if s["registry_name"] == "normalizer_processor")
    assert normaliser["config"]["normalize_observation_keys"] == ["observation.state"]

    # Reload with the policy class, and as lerobot-eval does, through LeRobot's factory.
    from lerobot.configs import PreTrainedConfig
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies import make_policy

    policy = PhaseMLPPolicy.from_pretrained(ckpt)
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    cfg.pretrained_path = ckpt
    factory_policy = make_policy(cfg, ds_meta=LeRobotDatasetMetadata("local/synthetic", root=dataset_root))
    assert isinstance(factory_policy, PhaseMLPPolicy)
    for a, b in zip(policy.state_dict().values(), factory_policy.state_dict().values()):
        assert torch.equal(a, b)
    frames, _ = load_frames(dataset_root, ["observation.state", "observation.phase", "action"], [0])
    actions = _run_policy(ckpt, frames)
    assert actions.shape == frames["action"].shape and np.isfinite(actions).all()


def test_in_process_trainer_fits_and_writes_a_lerobot_checkpoint(dataset_root, tmp_path):
    path = train_policy(dataset_root, seed=0, output_dir=tmp_path / "a", epochs=60, batch_size=32, num_threads=1)
    assert path == tmp_path / "a" / "pretrained_model"
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (path / name).is_file(), name
    summary = json.loads((tmp_path / "a" / "phasecure_training.json").read_text())
    assert summary["optimizer_steps"] == 60 * int(np.ceil(summary["num_frames"] / 32))
    assert summary["epoch_losses"][-1] < 0.1 * summary["epoch_losses"][0]
    frames, _ = load_frames(dataset_root, ["observation.state", "observation.phase", "action"])
    actions = _run_policy(path, frames)
    # The gripper command flips with the phase; the fit must get its sign right everywhere.
    assert (np.sign(actions[:, 3]) == np.sign(frames["action"][:, 3])).all()
    assert np.abs(actions[:, :3] - frames["action"][:, :3]).mean() < 0.01


def test_in_process_trainer_is_deterministic_per_seed(dataset_root, tmp_path):
    kw = dict(episodes=[0, 2, 4], epochs=3, batch_size=32, num_threads=1)
    a = load_file(train_policy(dataset_root, seed=7, output_dir=tmp_path / "a", **kw) / "model.safetensors")
    b = load_file(train_policy(dataset_root, seed=7, output_dir=tmp_path / "b", **kw) / "model.safetensors")
    c = load_file(train_policy(dataset_root, seed=8, output_dir=tmp_path / "c", **kw) / "model.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_statistics_come_from_the_kept_episodes(dataset_root, tmp_path):
    kept = [1, 3]
    path = train_policy(dataset_root, kept, seed=0, output_dir=tmp_path / "kept", epochs=1, batch_size=32)
    saved = load_file(path / "policy_preprocessor_step_3_normalizer_processor.safetensors")
    frames, episode_index = load_frames(dataset_root, ["observation.state", "action"], kept)
    assert set(np.unique(episode_index).tolist()) == set(kept)
    np.testing.assert_allclose(
        saved["observation.state.mean"].numpy(), frames["observation.state"].mean(0), rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(saved["action.min"].numpy(), frames["action"].min(0), rtol=1e-6)
    everything, _ = load_frames(dataset_root, ["observation.state"])
    assert not np.allclose(saved["observation.state.mean"].numpy(), everything["observation.state"].mean(0))
    assert not any(k.startswith("observation.phase") for k in saved)
    summary = json.loads((tmp_path / "kept" / "phasecure_training.json").read_text())
    assert summary["episodes"] == kept


def test_dataset_without_the_phase_is_a_clear_error(tmp_path):
    features = {k: v for k, v in FEATURES.items() if k != "observation.phase"}
    root = make_synthetic_dataset(tmp_path / "nophase", num_episodes=1, features=features)
    with pytest.raises(TrainingDataError, match="needs the per-frame phase index 'observation.phase'"):
        train_policy(root, seed=0, output_dir=tmp_path / "out", epochs=1)


def test_phase_label_outside_the_phases_is_a_clear_error(tmp_path):
    root = make_synthetic_dataset(tmp_path / "badphase", num_episodes=2, phase_offset=1)  # labels 1..4
    with pytest.raises(TrainingDataError, match=r"Episode 0 has phase label 4 .* outside 0\.\.3"):
        train_policy(root, seed=0, output_dir=tmp_path / "out", epochs=1)


def test_unknown_episode_and_missing_dataset_are_clear_errors(dataset_root, tmp_path):
    with pytest.raises(TrainingDataError, match=r"Episode\(s\) \[99\] are not in dataset"):
        train_policy(dataset_root, [0, 99], seed=0, output_dir=tmp_path / "out", epochs=1)
    with pytest.raises(TrainingDataError, match="is not a LeRobotDataset"):
        train_policy(tmp_path / "nowhere", seed=0, output_dir=tmp_path / "out", epochs=1)


def test_phasecure_train_cli(dataset_root, tmp_path):
    episodes_file = tmp_path / "kept.json"
    episodes_file.write_text(json.dumps({"kept_episodes": [0, 1, 2]}))
    cmd = [
        str(VENV_BIN / "phasecure"),
        "train",
        f"--dataset_root={dataset_root}",
        f"--output_dir={tmp_path / 'cli'}",
        f"--episodes_file={episodes_file}",
        "--epochs=2",
        "--batch_size=64",
        "--num_threads=1",
    ]
    result = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().endswith("pretrained_model")
    assert json.loads((tmp_path / "cli" / "phasecure_training.json").read_text())["episodes"] == [0, 1, 2]
    helped = subprocess.run([str(VENV_BIN / "phasecure"), "train", "--help"], env=ENV, capture_output=True, text=True)
    assert helped.returncode == 0 and "--episodes_file" in helped.stdout
