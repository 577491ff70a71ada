"""Pre- and post-processing pipelines of the `phase_mlp` policy."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from .configuration_phase_mlp import PhaseMLPConfig


def floor_state_std(stats: dict | None, config: PhaseMLPConfig) -> dict | None:
    """A copy of `stats` whose state-feature `std` entries are at least `config.min_state_std`."""
    if not stats:
        return stats
    out = {key: dict(value) for key, value in stats.items()}
    for key in config.state_feature_keys:
        if key in out and "std" in out[key]:
            std = np.asarray(torch.as_tensor(out[key]["std"]).cpu(), dtype=np.float64)
            out[key]["std"] = np.maximum(std, config.min_state_std)
    return out


def make_phase_mlp_pre_post_processors(
    config: PhaseMLPConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default pipelines (rename, batch, device, normalise / unnormalise, to CPU),
    with the phase index kept out of normalisation.

    LeRobot normalises every non-image `observation.*` feature as state; the phase index
    must reach the policy as an integer to be one-hot encoded, so the normaliser is built
    with `normalize_observation_keys` set to the state features only. The setting is saved
    with the processor and survives `from_pretrained` and lerobot-train's overrides.
    State standard deviations are floored at `config.min_state_std` (see `floor_state_std`).

    Args:
        config: The policy configuration (its input/output features must be set).
        dataset_stats: Per-feature statistics (mean, std, min, max, ...) for normalisation;
            the in-process trainer passes statistics of the episodes it trains on.

    Returns:
        The preprocessor and the postprocessor.
    """
    steps = make_default_policy_processor_steps(
        config, floor_state_std(dataset_stats, config), normalizer_device=config.device
    )
    steps.normalize.normalize_observation_keys = set(config.state_feature_keys)
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, steps.to_device, steps.normalize],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
