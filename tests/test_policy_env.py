"""The testbed as a LeRobot environment (`--env.type=phasecure_libero`) and lerobot-eval on it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from test_policy_data import FEATURES, make_synthetic_dataset

from lerobot_phasecure.training import train_policy

VENV_BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}


def test_env_type_is_registered_by_plugin_discovery():
    import lerobot_policy_phasecure  # noqa: F401 - what LeRobot's plugin discovery imports
    from lerobot.envs.configs import EnvConfig

    from lerobot_phasecure.lerobot_env import PhasecureLiberoEnvConfig

    assert EnvConfig.get_choice_class("phasecure_libero") is PhasecureLiberoEnvConfig
    cfg = PhasecureLiberoEnvConfig(task="libero_object_0")
    assert cfg.features_map["phase"] == "observation.phase"


def test_env_preprocessor_moves_the_phase_to_observation_phase():
    from lerobot.envs.utils import preprocess_observation

    from lerobot_phasecure.lerobot_env import PhasecureLiberoEnvConfig

    # A vectorised gym observation of two sub-environments, as TestbedGymEnv emits it.
    gym_obs = {"agent_pos": np.zeros((2, 14), np.float32), "robot_state": {"phase": np.array([[1], [3]], np.int64)}}
    env_pre, _ = PhasecureLiberoEnvConfig().get_env_processors()
    obs = env_pre(preprocess_observation(gym_obs))
    assert torch.equal(obs["observation.phase"], torch.tensor([[1], [3]]))
    assert obs["observation.state"].shape == (2, 14)
    assert "observation.robot_state" not in obs


@pytest.mark.libero
@pytest.mark.slow
def test_lerobot_eval_rolls_a_checkpoint_out_on_a_testbed_task(tmp_path):
    """Plumbing: stock lerobot-eval, no plugin flag, a phase_mlp checkpoint, two short rollouts."""
    pytest.importorskip("libero")
    names = [f"s{i}" for i in range(14)]
    features = {**FEATURES, "observation.state": {"dtype": "float32", "shape": (14,), "names": names}}
    root = make_synthetic_dataset(tmp_path / "ds", num_episodes=2, features=features, state_dim=14)
    ckpt = train_policy(root, seed=0, output_dir=tmp_path / "run", epochs=1)
    out = tmp_path / "eval"
    cmd = [
        str(VENV_BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--env.type=phasecure_libero",
        "--env.task=libero_object_0", "--env.episode_length=15", "--eval.n_episodes=2", "--eval.batch_size=1",
        "--policy.device=cpu", f"--output_dir={out}", "--seed=1073741824",
    ]  # fmt: skip
    result = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    overall = json.loads((out / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2
    assert 0.0 <= overall["pc_success"] <= 100.0
