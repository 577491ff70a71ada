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
from helpers import FEATURES, make_synthetic_dataset

from lerobot_phasecure.policies.phase_mlp.training import train_policy

VENV_BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}


def test_env_type_is_registered_by_plugin_discovery():
    from lerobot.envs.configs import EnvConfig

    import lerobot_policy_phasecure  # noqa: F401 - what LeRobot's plugin discovery imports
    from lerobot_phasecure.testbed.lerobot_env import PhasecureLiberoEnvConfig

    assert EnvConfig.get_choice_class("phasecure_libero") is PhasecureLiberoEnvConfig
    cfg = PhasecureLiberoEnvConfig(task="libero_object_0")
    assert set(cfg.features) == {"action", "observation.state", "observation.phase"}
    # LeRobot 0.7 builds envs from sim_settings(): its gym integration, our registered id.
    import gymnasium as gym
    from lerobot.sim import SimSettings

    settings = SimSettings(**cfg.sim_settings())
    assert settings.type == "gym" and settings.kwargs["gym_id"] in gym.registry
    assert settings.kwargs["gym_kwargs"] == {"task": "libero_object_0", "episode_length": None}
    with pytest.raises(ValueError, match="one testbed task"):
        PhasecureLiberoEnvConfig(task="libero_object_0,libero_goal_8").sim_settings()


def test_env_preprocessor_turns_the_phase_back_into_an_index():
    from lerobot.envs.utils import prepare_canonical_observation
    from lerobot.sim.integrations.gym import canonical_observation

    from lerobot_phasecure.testbed.lerobot_env import PhasecureLiberoEnvConfig

    # Two sub-environments' gym observations, as TestbedGymEnv emits them, through LeRobot 0.7's
    # simulation layer (canonical keys, float32 non-image observations, then a batch of tensors).
    frames = [
        canonical_observation(
            {
                "agent_pos": np.zeros(14, np.float32),
                "phase": np.array([p], np.int64),
                "pixels": np.zeros((96, 96, 3), np.uint8),
            }
        )
        for p in (1, 3)
    ]
    assert frames[0]["observation.phase"].dtype == np.float32
    batch = prepare_canonical_observation({k: np.stack([f[k] for f in frames]) for k in frames[0]})
    env_pre, _ = PhasecureLiberoEnvConfig().get_env_processors()
    obs = env_pre(batch)
    assert torch.equal(obs["observation.phase"], torch.tensor([[1], [3]]))
    assert obs["observation.state"].shape == (2, 14) and obs["observation.image"].shape == (2, 3, 96, 96)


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
    info = json.loads((out / "eval_info.json").read_text())
    overall = info["overall"]
    assert overall["n_episodes"] == 2
    assert 0.0 <= overall["pc_success"] <= 100.0
    # Rollout i is reset with seed --seed + i (the testbed's evaluation range), and the
    # videos (LeRobot 0.7 renders them from the observation's sketch) are written.
    episodes = info["per_task"][0]["metrics"]["per_episode"]
    assert [e["seed"] for e in episodes] == [1073741824, 1073741825]
    assert all(Path(p).is_file() for p in overall["video_paths"]) and len(overall["video_paths"]) == 2
