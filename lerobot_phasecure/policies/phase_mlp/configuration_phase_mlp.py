"""Configuration of the phase-conditioned behaviour-cloning MLP policy (`phase_mlp`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig
from lerobot.utils.constants import ACTION

from lerobot_phasecure.engine.phases import NUM_PHASES, PHASE_KEY


@PreTrainedConfig.register_subclass("phase_mlp")
@dataclass
class PhaseMLPConfig(PreTrainedConfig):
    """Configuration of the phase-conditioned behaviour-cloning MLP of the paper.

    The policy maps one observation to one action: the normalised state features,
    concatenated with the one-hot encoding of the current task phase, go through an MLP
    whose tanh output is the action in normalised units. The phase index is never
    normalised; the action is MIN_MAX normalised so that the tanh range [-1, 1] covers
    the range of the demonstrated actions.

    Inputs and outputs:
        - `phase_key` (default "observation.phase"): int64 phase index per frame, shape
          (1,) in the dataset, values 0..num_phases-1 (PREGRASP, DESCEND, LIFT, TRANSPORT).
        - Every other non-image `observation.*` input feature (or exactly those named in
          `state_keys`) is a float vector; they are normalised and concatenated in the
          order of `input_features`.
        - "action" is the only output.
    `input_features` and `output_features` are filled from the dataset by LeRobot's
    `make_policy` (or by the in-process trainer).

    Args:
        n_obs_steps: Number of observation steps the policy sees. Only 1 is supported.
        normalization_mapping: Normalisation per feature type. STATE and ENV are MEAN_STD;
            ACTION is MIN_MAX, which maps the demonstrated action range onto the tanh
            output range. The phase feature is excluded from normalisation whatever
            this says (see `processor_phase_mlp.py`).
        phase_key: Name of the observation feature that holds the phase index.
        num_phases: Number of task phases, the length of the phase one-hot.
        state_keys: Observation features the MLP reads besides the phase, in order. None
            means every non-image `observation.*` input feature other than `phase_key`.
        min_state_std: Floor on the standard deviation used to normalise state features:
            a channel that is (nearly) constant in the training data (an object's resting
            height, a placement that never varies) is centred but not amplified, so
            simulator jitter of 1e-6 does not become an input of hundreds.
        hidden_dims: Widths of the hidden layers. The paper uses two layers of 256.
        activation: Hidden-layer non-linearity, one of "relu", "tanh", "gelu".
        optimizer_lr: Adam learning rate (the paper: 1e-3).
        optimizer_weight_decay: Adam weight decay, L2 on all parameters (the paper: 1e-4).
        optimizer_grad_clip_norm: Gradient-norm clip applied by `lerobot-train` and by the
            in-process trainer alike.
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    phase_key: str = PHASE_KEY
    num_phases: int = NUM_PHASES
    state_keys: list[str] | None = None
    min_state_std: float = 1e-3

    hidden_dims: list[int] = field(default_factory=lambda: [256, 256])
    activation: str = "relu"

    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 10.0

    def __post_init__(self):
        super().__post_init__()
        if self.n_obs_steps != 1:
            raise ValueError(f"phase_mlp sees one observation step; got n_obs_steps={self.n_obs_steps}.")
        if self.activation not in ("relu", "tanh", "gelu"):
            raise ValueError(f"activation must be 'relu', 'tanh' or 'gelu'; got {self.activation!r}.")
        if not self.hidden_dims or any(int(d) <= 0 for d in self.hidden_dims):
            raise ValueError(f"hidden_dims must be positive layer widths; got {self.hidden_dims}.")
        if self.num_phases < 1:
            raise ValueError(f"num_phases must be at least 1; got {self.num_phases}.")

    @property
    def state_feature_keys(self) -> list[str]:
        """The observation features concatenated (after normalisation) ahead of the phase one-hot."""
        if self.state_keys is not None:
            return list(self.state_keys)
        return [
            key
            for key, ft in (self.input_features or {}).items()
            if ft.type in (FeatureType.STATE, FeatureType.ENV) and key != self.phase_key
        ]

    @property
    def state_dim(self) -> int:
        """Total width of the state features."""
        total = 0
        for key in self.state_feature_keys:
            shape = self.input_features[key].shape
            if len(shape) != 1:
                raise ValueError(f"phase_mlp reads flat vectors; feature {key!r} has shape {tuple(shape)}.")
            total += int(shape[0])
        return total

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        """Raise ValueError naming what is missing when the features cannot feed this policy."""
        inputs = self.input_features or {}
        outputs = self.output_features or {}
        have = ", ".join(sorted(inputs)) or "none"
        if self.phase_key not in inputs:
            raise ValueError(
                f"phase_mlp needs the per-frame phase index {self.phase_key!r} (int64, shape (1,), "
                f"values 0..{self.num_phases - 1}) among the observation features; the dataset has: {have}."
            )
        phase_shape = tuple(inputs[self.phase_key].shape)
        if phase_shape not in ((1,), ()):
            raise ValueError(f"{self.phase_key!r} must hold one phase index per frame; its shape is {phase_shape}.")
        if self.image_features:
            raise ValueError(
                f"phase_mlp reads state vectors only; drop the image features {sorted(self.image_features)}."
            )
        keys = self.state_feature_keys
        if not keys:
            raise ValueError(
                "phase_mlp needs at least one state feature besides the phase (e.g. 'observation.state'); "
                f"the dataset has: {have}."
            )
        missing = [key for key in keys if key not in inputs]
        if missing:
            raise ValueError(f"state_keys names features the dataset lacks: {missing}; it has: {have}.")
        self.state_dim
        if ACTION not in outputs:
            raise ValueError(
                f"phase_mlp needs an {ACTION!r} output feature; the dataset has: {sorted(outputs) or 'none'}."
            )
        if len(outputs[ACTION].shape) != 1:
            raise ValueError(f"phase_mlp predicts a flat action vector; 'action' has shape {outputs[ACTION].shape}.")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
