"""The phase-conditioned behaviour-cloning MLP (`--policy.type=phase_mlp`).

Laid out as LeRobot lays out its own policies: `configuration_phase_mlp.py` (the config,
registered on import), `modeling_phase_mlp.py` (the `PreTrainedPolicy`) and
`processor_phase_mlp.py` (the pre/post-processing pipelines).
"""

from .configuration_phase_mlp import PhaseMLPConfig

__all__ = ["PhaseMLPConfig", "PhaseMLPPolicy", "make_phase_mlp_pre_post_processors"]


def __getattr__(name: str):
    # The model and processors import torch-heavy modules; load them on first use only.
    if name == "PhaseMLPPolicy":
        from .modeling_phase_mlp import PhaseMLPPolicy

        return PhaseMLPPolicy
    if name == "make_phase_mlp_pre_post_processors":
        from .processor_phase_mlp import make_phase_mlp_pre_post_processors

        return make_phase_mlp_pre_post_processors
    raise AttributeError(name)
