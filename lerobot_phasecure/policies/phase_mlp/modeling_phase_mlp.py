"""The phase-conditioned behaviour-cloning MLP as a LeRobot `PreTrainedPolicy`."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from lerobot.configs import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from .configuration_phase_mlp import PhaseMLPConfig

_ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "gelu": nn.GELU}


class PhaseMLPPolicy(PreTrainedPolicy):
    """Behaviour cloning with an MLP conditioned on the one-hot of the current task phase.

    `forward(batch)` takes a preprocessed batch (state features normalised, the phase
    index raw, the action MIN_MAX normalised) and returns the mean-squared error between
    the tanh output and the normalised action. `select_action(batch)` returns the
    normalised action for each observation; LeRobot's postprocessor unnormalises it.
    """

    config_class = PhaseMLPConfig
    name = "phase_mlp"

    def __init__(self, config: PhaseMLPConfig, **kwargs):
        """
        Args:
            config: The policy configuration with `input_features` and `output_features` set.
            **kwargs: Ignored; LeRobot's `make_policy` passes `dataset_stats` and
                `dataset_meta`, which this policy does not need (normalisation lives in the
                processors).
        """
        if not isinstance(config, PhaseMLPConfig):
            raise TypeError(
                f"PhaseMLPPolicy needs a PhaseMLPConfig (policy type 'phase_mlp'); got "
                f"{type(config).__name__} (policy type {getattr(config, 'type', '?')!r})."
            )
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.state_keys = config.state_feature_keys
        action_dim = int(config.output_features[ACTION].shape[0])
        layers: list[nn.Module] = []
        width = config.state_dim + config.num_phases
        for hidden in config.hidden_dims:
            layers += [nn.Linear(width, int(hidden)), _ACTIVATIONS[config.activation]()]
            width = int(hidden)
        layers += [nn.Linear(width, action_dim), nn.Tanh()]
        self.mlp = nn.Sequential(*layers)
        self.reset()

    @classmethod
    def from_pretrained(
        cls,
        pretrained_name_or_path: str | Path,
        *,
        config: PreTrainedConfig | None = None,
        strict: bool = True,
        **kwargs,
    ):
        """Load a `phase_mlp` checkpoint; raise ValueError if the checkpoint holds another policy type.

        Unlike LeRobot's default, missing or unexpected weights are an error (`strict=True`).
        """
        if config is None:
            config = PreTrainedConfig.from_pretrained(pretrained_name_or_path, **kwargs)
        if not isinstance(config, PhaseMLPConfig):
            raise ValueError(
                f"{pretrained_name_or_path} holds a {config.type!r} policy, not a 'phase_mlp' one; "
                "load it with its own policy class (lerobot.policies.get_policy_class)."
            )
        return super().from_pretrained(pretrained_name_or_path, config=config, strict=strict, **kwargs)

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self):
        """Nothing to reset: the policy is memoryless (the phase tracker lives outside it)."""

    def phase_one_hot(self, batch: dict[str, Tensor], batch_size: int) -> Tensor:
        """The one-hot (B, num_phases) of the batch's phase index; ValueError on an index outside the phases."""
        key = self.config.phase_key
        if key not in batch:
            raise ValueError(f"The batch has no phase index {key!r}; it has {sorted(batch)}.")
        phase = torch.as_tensor(batch[key])
        if phase.is_floating_point() and not torch.equal(phase, phase.round()):
            raise ValueError(f"{key!r} must hold integer phase indices; got {phase.flatten()[:5].tolist()}.")
        if phase.numel() != batch_size:
            raise ValueError(f"{key!r} holds {phase.numel()} phase indices for a batch of {batch_size}.")
        phase = phase.reshape(batch_size).long()
        bad = (phase < 0) | (phase >= self.config.num_phases)
        if bool(bad.any()):
            raise ValueError(
                f"Phase index {int(phase[bad][0])} is outside 0..{self.config.num_phases - 1} "
                "(PREGRASP, DESCEND, LIFT, TRANSPORT)."
            )
        return F.one_hot(phase, self.config.num_phases)

    def model_input(self, batch: dict[str, Tensor]) -> Tensor:
        """The MLP's input (B, state_dim + num_phases): state features then phase one-hot.

        Accepts unbatched state vectors (D,) as a batch of one.
        """
        missing = [key for key in self.state_keys if key not in batch]
        if missing:
            raise ValueError(f"The batch lacks the state features {missing}; it has {sorted(batch)}.")
        states = [batch[key] if batch[key].dim() > 1 else batch[key].unsqueeze(0) for key in self.state_keys]
        batch_size = states[0].shape[0]
        states = [s.reshape(batch_size, -1) for s in states]
        one_hot = self.phase_one_hot(batch, batch_size).to(device=states[0].device, dtype=states[0].dtype)
        return torch.cat([*states, one_hot], dim=-1)

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """MSE between the predicted and the demonstrated normalised action.

        Args:
            batch: preprocessed batch with the state features, the phase and "action".
            reduction: "mean" for the scalar loss; "none" for one loss per sample (B,), as
                `lerobot-train` asks for when it weights samples.

        Returns:
            The loss and a dict with its value as a float ("loss").
        """
        return self.loss(self.model_input(batch), batch[ACTION], reduction=reduction)

    def loss(self, model_input: Tensor, target: Tensor, reduction: str = "mean") -> tuple[Tensor, dict]:
        """The training loss from an already assembled `model_input` (see `forward`).

        The in-process trainer assembles the input of every frame once and calls this per
        batch, so both training paths share one loss.
        """
        prediction = self.mlp(model_input)
        per_sample = F.mse_loss(prediction, target.reshape(prediction.shape), reduction="none").mean(dim=-1)
        if reduction == "none":
            return per_sample, {"loss": float(per_sample.mean().detach())}
        if reduction != "mean":
            raise ValueError(f"reduction must be 'mean' or 'none'; got {reduction!r}.")
        loss = per_sample.mean()
        return loss, {"loss": float(loss.detach())}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The normalised action as a chunk of length one, (B, 1, action_dim)."""
        self.eval()
        return self.mlp(self.model_input(batch)).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The normalised action (B, action_dim) for each observation of the batch."""
        self.eval()
        return self.mlp(self.model_input(batch))
