"""A trained `phase_mlp` checkpoint as a testbed policy: `reset()` and `act(obs) -> action`.

The testbed's evaluator (`lerobot_phasecure.testbed.rollout.run_episode`) hands the policy
one frame at a time as a dict of numpy arrays, `observation.state` (float32) and
`observation.phase` (int64, shape (1,), from the online phase tracker), plus "task". This
adapter runs the checkpoint's own saved preprocessor, the policy and the postprocessor, so
a rollout sees exactly the normalisation the policy was trained with.

    policy = CheckpointPolicy("runs/x/pretrained_model")
    episode = run_episode(env, policy, seed=1000)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


class CheckpointPolicy:
    """A `phase_mlp` LeRobot checkpoint acting on single testbed observations.

    Args:
        path: a checkpoint folder (`config.json`, `model.safetensors` and the
            `policy_preprocessor.json` / `policy_postprocessor.json` pipelines), as written by
            `lerobot-train` (`.../checkpoints/last/pretrained_model`) or by `train_policy`.
        device: torch device to run on.

    Raises:
        ValueError: the checkpoint is not a `phase_mlp` policy.
    """

    def __init__(self, path: str | Path, device: str = "cpu"):
        # LeRobot's policy stack (about 3 s) is imported when a checkpoint is loaded, not when
        # a test or a benchmark imports this module.
        from lerobot.policies import make_pre_post_processors

        from lerobot_phasecure.policies.phase_mlp.modeling_phase_mlp import PhaseMLPPolicy

        self.path = Path(path)
        self.policy = PhaseMLPPolicy.from_pretrained(self.path)
        self.policy.to(device)
        self.preprocessor, self.postprocessor = make_pre_post_processors(
            self.policy.config,
            pretrained_path=str(self.path),
            preprocessor_overrides={"device_processor": {"device": device}},
        )
        self.input_keys = [*self.policy.state_keys, self.policy.config.phase_key]

    def reset(self) -> None:
        """Start a new episode."""
        self.policy.reset()

    @torch.inference_mode()
    def act(self, obs: dict) -> np.ndarray:
        """The unnormalised action (float32, action_dim) for one observation frame."""
        missing = [key for key in self.input_keys if key not in obs]
        if missing:
            raise KeyError(f"The observation lacks {missing}, which the policy reads; it has {sorted(obs)}.")
        batch = {key: torch.as_tensor(np.asarray(obs[key])).unsqueeze(0) for key in self.input_keys}
        action = self.postprocessor(self.policy.select_action(self.preprocessor(batch)))
        return action[0].numpy().astype(np.float32, copy=False)
