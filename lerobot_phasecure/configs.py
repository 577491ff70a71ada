"""draccus configurations of the `phasecure` subcommands. Field comments are the `--help`."""


from dataclasses import dataclass, field

from lerobot_phasecure.episodes import DEFAULT_ACTION_KEY, DEFAULT_PHASE_KEY, DEFAULT_STATE_KEY


@dataclass
class DatasetSource:
    """Which LeRobotDataset to read, and which of its features to use."""

    # Local root folder of the LeRobotDataset v3 (the folder holding meta/ and data/).
    root: str | None = None
    # Repo id of a dataset already in the local LeRobot cache (HF_LEROBOT_HOME); used when
    # `root` is not given. Nothing is downloaded.
    repo_id: str | None = None
    # Feature holding the state vector.
    state_key: str = DEFAULT_STATE_KEY
    # Feature holding the action vector.
    action_key: str = DEFAULT_ACTION_KEY
    # Feature holding the per-frame phase index (0-3: PREGRASP, DESCEND, LIFT, TRANSPORT).
    # When the dataset has no such feature, phases come from gripper-state transitions.
    phase_key: str | None = DEFAULT_PHASE_KEY
    # Gripper channel of the state, by index or name (default: the first channel whose name
    # contains "gripper").
    gripper_channel: str | None = None
    # Frames kept per episode before scoring (default: the shortest episode's length).
    truncate: int | None = None
    # Only these episode indices, e.g. "[0,1,2]" (default: all).
    episodes: list[int] | None = None

    def location(self) -> str:
        if self.root:
            return self.root
        if self.repo_id:
            return self.repo_id
        raise ValueError("Give the dataset: --dataset.root=PATH (a LeRobotDataset folder) or --dataset.repo_id=ID.")

    def read_kwargs(self) -> dict:
        return {
            "state_key": self.state_key,
            "action_key": self.action_key,
            "phase_key": self.phase_key,
            "gripper_channel": self.gripper_channel,
            "truncate": self.truncate,
            "episodes": self.episodes,
        }


@dataclass
class CurationSettings:
    """How episodes are scored and which are kept."""

    # global (one metric over the whole trajectory), uniform (one metric in every phase,
    # ranks averaged) or phase_gated (a metric per phase, ranks averaged).
    strategy: str = "uniform"
    # Metric of global and uniform, and the fallback of a thresholded phase_gated. One of:
    # gripper_timing, isolation_forest, knn_distance, smoothness, action_entropy,
    # trajectory_alignment, episode_length.
    metric: str | None = "gripper_timing"
    # Metric per phase for phase_gated, e.g. '{"PREGRASP": "isolation_forest", "DESCEND":
    # "knn_distance", "LIFT": "gripper_timing", "TRANSPORT": "smoothness"}'.
    phase_metrics: dict[str, str] | None = None
    # Selection file written by the experiments' sweep (phase_metrics, phase_success,
    # threshold); explicit options win over it.
    selection: str | None = None
    # With phase_gated: a phase whose sweep success is below this falls back to `metric`.
    threshold: float | None = None
    # How per-phase ranks combine: mean, worst_phase (an episode is as good as its worst
    # phase) or weighted (phases weighted by how cleanly their scores split in two groups).
    aggregate: str = "mean"
    # Fraction of episodes kept, in (0, 1]; the count is rounded down.
    keep_fraction: float = 0.75

    def curate_kwargs(self) -> dict:
        return {
            "strategy": self.strategy,
            "metric": self.metric,
            "phase_metrics": self.phase_metrics,
            "selection": self.selection,
            "threshold": self.threshold,
            "aggregate": self.aggregate,
            "keep_fraction": self.keep_fraction,
        }


@dataclass
class ScoreConfig:
    """`phasecure score`: score every episode with every metric in every phase."""

    dataset: DatasetSource = field(default_factory=DatasetSource)
    curation: CurationSettings = field(default_factory=CurationSettings)
    # Where the scores table goes: OUTPUT.parquet and OUTPUT.csv are written.
    output: str = "outputs/scores"
    # Also write an HTML report beside the table (OUTPUT.html).
    report: bool = True


@dataclass
class CurateConfig:
    """`phasecure curate`: write the kept episodes as a new LeRobotDataset."""

    dataset: DatasetSource = field(default_factory=DatasetSource)
    curation: CurationSettings = field(default_factory=CurationSettings)
    # Root folder of the curated dataset; must not exist (unless `overwrite`) and must not
    # be, contain or lie inside the source.
    output_root: str | None = None
    # Repo id of the curated dataset (default: the source's with a "_curated" suffix).
    output_repo_id: str | None = None
    # Replace an existing output root.
    overwrite: bool = False
    # Push the curated dataset, with a dataset card recording its provenance, to the hub.
    push_to_hub: bool = False
    # Create the hub repository as private.
    private: bool = False
    # Write report.html (plots of scores, kept against dropped) into the curated dataset's
    # phasecure/ folder.
    report: bool = True
