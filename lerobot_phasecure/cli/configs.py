"""draccus configurations of the `phasecure` subcommands. Field comments are the `--help`."""

from dataclasses import dataclass, field

from lerobot_phasecure.engine.errors import UsageError
from lerobot_phasecure.engine.settings import CurationSettings, ReadSettings


@dataclass
class DatasetSource(ReadSettings):
    """Which LeRobotDataset to read, and which of its features to use."""

    # Local root folder of the LeRobotDataset v3 (the folder holding meta/ and data/).
    root: str | None = None
    # Repo id of a dataset already in the local LeRobot cache (HF_LEROBOT_HOME); used when
    # `root` is not given. Nothing is downloaded.
    repo_id: str | None = None

    def location(self) -> str:
        if self.root:
            return self.root
        if self.repo_id:
            return self.repo_id
        raise UsageError("Give the dataset: --dataset.root=PATH (a LeRobotDataset folder) or --dataset.repo_id=ID.")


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
    # Write the phases found as a per-frame `observation.phase` feature (int64, 0-3:
    # PREGRASP, DESCEND, LIFT, TRANSPORT) in the curated copy, so that `lerobot-train
    # --policy.type=phase_mlp` trains on it. Default: when the phases came from the gripper
    # (the dataset has no phase labels).
    write_phases: bool | None = None


@dataclass
class LabelSource:
    """A few episodes known to be good or bad. Labels only choose the metrics; the ranking
    stays unsupervised."""

    # JSON file {"good": [episode indices], "bad": [episode indices]}; 4 of each are enough.
    file: str | None = None
    # A per-frame boolean feature of the dataset, e.g. next.success: an episode with it true on
    # any frame is good, the others bad. Used when `file` is not given.
    feature: str | None = None


@dataclass
class SelectConfig:
    """`phasecure select`: choose a metric per phase (and the uniform and global metric) from
    a few labelled episodes, without a simulator.

    For every phase and candidate metric, the AUROC of its scores at putting the good
    labelled episodes above the bad ones; the best per phase is chosen, its direction taken
    from the labels. The labels are used ONLY to choose metrics: `phasecure curate
    --curation.strategy=phase_gated --curation.selection=OUTPUT` then ranks every episode,
    labelled or not, by those metrics, unsupervised. The file is the one `phasecure curate
    --curation.selection=` and `lerobot-train --dataset.filter_phase_metrics=` read."""

    dataset: DatasetSource = field(default_factory=DatasetSource)
    labels: LabelSource = field(default_factory=LabelSource)
    # Candidate metrics (default: every metric but the episode-length probe).
    candidates: list[str] | None = None
    # Where the selection file goes (JSON).
    output: str = "outputs/selection.json"
