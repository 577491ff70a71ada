"""CheckpointPolicy: a trained checkpoint behind the testbed evaluator's reset()/act(obs) interface."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import make_synthetic_dataset

from lerobot_phasecure.policies.phase_mlp.training import load_frames, train_policy
from lerobot_phasecure.testbed.checkpoint_policy import CheckpointPolicy


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = make_synthetic_dataset(tmp_path_factory.mktemp("data") / "ds", num_episodes=3)
    return root, train_policy(root, seed=0, output_dir=tmp_path_factory.mktemp("run"), epochs=40, batch_size=32)


def test_act_on_testbed_observations_matches_batched_inference(checkpoint):
    root, path = checkpoint
    policy = CheckpointPolicy(path)
    policy.reset()
    frames, _ = load_frames(root, ["observation.state", "observation.phase", "action"], [0])
    actions = []
    for state, phase in zip(frames["observation.state"], frames["observation.phase"]):
        # The frame exactly as testbed.env.policy_observation builds it, plus the instruction.
        obs = {
            "observation.state": state.astype(np.float32),
            "observation.phase": phase.astype(np.int64),
            "task": "pick",
        }
        action = policy.act(obs)
        assert action.dtype == np.float32 and action.shape == (4,)
        actions.append(action)
    actions = np.stack(actions)
    with torch.no_grad():
        batched = policy.postprocessor(
            policy.policy.select_action(
                policy.preprocessor(
                    {
                        "observation.state": torch.as_tensor(frames["observation.state"]),
                        "observation.phase": torch.as_tensor(frames["observation.phase"]),
                    }
                )
            )
        ).numpy()
    np.testing.assert_allclose(actions, batched, atol=1e-5)
    # Unnormalised: gripper commands come back near the demonstrated +-1, with the right sign.
    assert (np.sign(actions[:, 3]) == np.sign(frames["action"][:, 3])).all()


def test_bad_observations_and_checkpoints_are_clear_errors(checkpoint, tmp_path):
    _, path = checkpoint
    policy = CheckpointPolicy(path)
    with pytest.raises(KeyError, match="lacks \\['observation.phase'\\]"):
        policy.act({"observation.state": np.zeros(7, np.float32)})
    with pytest.raises(ValueError, match=r"outside 0\.\.3"):
        policy.act({"observation.state": np.zeros(7, np.float32), "observation.phase": np.array([5])})
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig

    DiffusionConfig(device="cpu", push_to_hub=False)._save_pretrained(tmp_path)
    with pytest.raises(ValueError, match="holds a 'diffusion' policy, not a 'phase_mlp' one"):
        CheckpointPolicy(tmp_path)
