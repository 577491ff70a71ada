"""The one description of how to read a dataset and how to curate it: names, defaults and
what each setting means. `curate()`, every `phasecure` subcommand (`cli/configs.py`) and the
`lerobot-train --dataset.filter_*` options take their defaults from here."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from lerobot_phasecure.engine.phases import PHASE_KEY

STATE_KEY = "observation.state"
ACTION_KEY = "action"
STRATEGY = "uniform"
METRIC = "gripper_timing"
AGGREGATE = "mean"
KEEP_FRACTION = 0.75


@dataclass
class ReadSettings:
    """Which features of a LeRobotDataset to read, and how."""

    # Feature holding the state vector.
    state_key: str = STATE_KEY
    # Feature holding the action vector.
    action_key: str = ACTION_KEY
    # Feature holding the per-frame phase index (0-3: PREGRASP, DESCEND, LIFT, TRANSPORT).
    # When the dataset has no such feature, phases come from gripper-state transitions.
    phase_key: str | None = PHASE_KEY
    # Gripper channel, by index or name: a state channel, or an action channel's name when the
    # state has none (default: the first state channel whose name contains "gripper", else
    # the first such action channel). Phases come from it when the dataset has no labels.
    gripper_channel: str | None = None
    # Frames kept per episode before scoring (default: the shortest episode's length).
    truncate: int | None = None
    # Only these episode indices, e.g. "[0,1,2]" (default: all).
    episodes: list[int] | None = None

    def read_kwargs(self) -> dict:
        """The keyword arguments of `load_episodes` / `curate` that these settings give."""
        return {name: getattr(self, name) for name in ReadSettings.__dataclass_fields__}


@dataclass
class CurationSettings:
    """How episodes are scored and which are kept."""

    # global (one metric over the whole trajectory), uniform (one metric in every phase,
    # ranks averaged) or phase_gated (a metric per phase, ranks averaged).
    strategy: str = STRATEGY
    # Metric of global and uniform, and the fallback of a thresholded phase_gated: a name of
    # `lerobot_phasecure.engine.metrics.metric_names()` (the built-in ones and any installed).
    metric: str | None = METRIC
    # Metric per phase for phase_gated, e.g. '{"PREGRASP": "isolation_forest", "DESCEND":
    # "knn_distance", "LIFT": "gripper_timing", "TRANSPORT": "smoothness"}'.
    phase_metrics: dict[str, str] | None = None
    # Selection file (`phasecure select`, or the experiments' sweep): phase_metrics, and
    # optionally phase_success, threshold, directions; explicit options win over it.
    selection: str | None = None
    # With phase_gated: a phase whose sweep success is below this falls back to `metric`.
    threshold: float | None = None
    # How per-phase ranks combine: mean, worst_phase (an episode is as good as its worst
    # phase) or weighted (phases weighted by how cleanly their scores split in two groups).
    aggregate: str = AGGREGATE
    # Fraction of episodes kept, in (0, 1] (the count is rounded down), or "auto": the cut is
    # placed where the aggregate scores separate into two groups (one- against two-component
    # Gaussian mixture, BIC), keeping everything when they do not.
    keep_fraction: float | str = KEEP_FRACTION

    def curate_kwargs(self) -> dict:
        """The keyword arguments of `curate` that these settings give."""
        return asdict(self)
