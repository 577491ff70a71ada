"""The experiment as data: tasks, dataset sizes, seeds, rollouts, metric candidates and
the conditions to run. `load_experiment` validates everything before any work starts."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lerobot_phasecure.engine.metrics import METRIC_NAMES, metric_names
from lerobot_phasecure.engine.phases import PHASE_NAMES
from lerobot_phasecure.testbed.config import TaskConfigError, load_task
from lerobot_phasecure.testbed.defects import DEFECTS

CONDITIONS = (
    "oracle",  # trained on the clean episodes only (the ceiling)
    "global",  # the global baseline metric over the whole trajectory
    "uniform",  # the uniform metric in every phase, ranks averaged
    "phase_gated",  # the sweep's metric per phase, ranks averaged
    "phase_gated_threshold",  # phases below the threshold fall back to the uniform metric
    "contaminated",  # all episodes (the floor)
    "global_candidates",  # every candidate metric as a global strategy
    "worst_phase",  # the sweep's metric per phase, worst phase rank
    "weighted",  # the sweep's metric per phase, ranks weighted by each phase's separation
    "sweep_free",  # phase_gated with the label-free choice of metric per phase (no sweep)
    "sweep_free_global",  # global with the label-free choice of whole-trajectory metric
    "labels",  # phase_gated with the metrics `phasecure select` chooses from a few labelled episodes
    "global_swept",  # every candidate as global on the sweep seed, then the best of them on every seed
)
# Conditions that use the sweep's per-phase selection: they run once the sweep has finished.
SELECTION_DEPENDENT = ("phase_gated", "phase_gated_threshold", "worst_phase", "weighted")
EXPERIMENTS_DIR = Path(__file__).resolve().parents[1] / "configs" / "experiments"  # shipped in the package


class ExperimentConfigError(ValueError):
    """The experiment configuration is invalid; nothing has run."""


@dataclass
class MetricChoice:
    metric: str
    reason: str = ""


@dataclass
class ExperimentConfig:
    """One experiment. Every field is documented in lerobot_phasecure/configs/experiments/README.md."""

    name: str
    tasks: list[str]
    seeds: list[int]
    num_episodes: int = 80
    num_clean: int = 16
    keep: int = 60
    rollouts: int = 30
    epochs: int = 300
    batch_size: int = 256
    defect: str = "early_release"
    dataset_seed: int = 0
    action_noise: float = 0.0
    candidates: list[str] = field(default_factory=lambda: list(METRIC_NAMES))
    sweep_seed: int = 42
    sweep_rollouts: int | None = None
    threshold: float = 0.6
    global_metric: MetricChoice = field(default_factory=lambda: MetricChoice("smoothness"))
    uniform_metric: MetricChoice = field(default_factory=lambda: MetricChoice("gripper_timing"))
    conditions: list[str] = field(default_factory=lambda: list(CONDITIONS[:6]))
    # The labelled episodes of the `labels` condition: `good` clean and `bad` defective
    # episodes drawn with `seed` (the ground truth plays the person who labelled them).
    labels: dict = field(default_factory=lambda: {"good": 4, "bad": 4, "seed": 0})
    data_dir: str = "outputs/datasets"
    notes: str = ""

    @property
    def num_defective(self) -> int:
        return self.num_episodes - self.num_clean

    def to_dict(self) -> dict:
        return asdict(self)


def _fail(where: str, message: str):
    raise ExperimentConfigError(f"{where}: {message}")


def validate(raw: dict, where: str) -> ExperimentConfig:
    known = set(ExperimentConfig.__dataclass_fields__)
    unknown = sorted(set(raw) - known)
    if unknown:
        _fail(where, f"unknown field(s) {unknown}; fields are {sorted(known)}.")
    for required in ("name", "tasks", "seeds"):
        if required not in raw:
            _fail(where, f"missing field {required!r}.")
    data = dict(raw)
    for key in ("global_metric", "uniform_metric"):
        if key in data:
            value = data[key]
            data[key] = MetricChoice(**value) if isinstance(value, dict) else MetricChoice(str(value))
    cfg = ExperimentConfig(**data)
    if not cfg.tasks:
        _fail(where, "tasks is empty; name at least one task of lerobot_phasecure/configs/tasks/.")
    for task in cfg.tasks:
        try:
            load_task(task)
        except (TaskConfigError, FileNotFoundError, ValueError) as err:
            _fail(where, f"task {task!r}: {err}")
    if not cfg.seeds:
        _fail(where, "seeds is empty; give at least one training seed, e.g. [42, 0, 7, 1, 2].")
    if len(set(cfg.seeds)) != len(cfg.seeds):
        _fail(where, f"seeds {cfg.seeds} repeat a seed.")
    if not 0 < cfg.num_clean <= cfg.num_episodes:
        _fail(where, f"num_clean={cfg.num_clean} must be in 1..num_episodes={cfg.num_episodes}.")
    if not 1 <= cfg.keep <= cfg.num_episodes:
        _fail(where, f"keep={cfg.keep} must be in 1..num_episodes={cfg.num_episodes} (the set has {cfg.num_episodes}).")
    if cfg.rollouts < 1 or cfg.epochs < 1:
        _fail(where, "rollouts and epochs must be at least 1.")
    for metric in [*cfg.candidates, cfg.global_metric.metric, cfg.uniform_metric.metric]:
        if metric not in metric_names():
            _fail(where, f"unknown metric {metric!r}; metrics are {', '.join(metric_names())}.")
    if not cfg.candidates:
        _fail(where, "candidates is empty; the sweep needs at least one metric.")
    for condition in cfg.conditions:
        if condition not in CONDITIONS:
            _fail(where, f"unknown condition {condition!r}; conditions are {', '.join(CONDITIONS)}.")
    if not 0.0 <= cfg.threshold <= 1.0:
        _fail(where, f"threshold={cfg.threshold} is a success rate and must be in [0, 1].")

    if set(cfg.labels) != {"good", "bad", "seed"} or not all(isinstance(v, int) for v in cfg.labels.values()):
        _fail(where, f'labels={cfg.labels} must be {{"good": <int>, "bad": <int>, "seed": <int>}}.')
    enough = 1 <= cfg.labels["good"] <= cfg.num_clean and 1 <= cfg.labels["bad"] <= cfg.num_defective
    if "labels" in cfg.conditions and not enough:
        _fail(
            where,
            f"labels asks for {cfg.labels['good']} clean and {cfg.labels['bad']} defective episodes; the set has "
            f"{cfg.num_clean} clean and {cfg.num_defective} defective.",
        )
    if cfg.defect not in DEFECTS:
        _fail(where, f"unknown defect {cfg.defect!r}; defects are {', '.join(DEFECTS)}.")
    return cfg


def load_experiment(name_or_path: str | Path) -> ExperimentConfig:
    """Load and validate an experiment config: a path, or a name in lerobot_phasecure/configs/experiments/."""
    path = Path(name_or_path)
    if not path.is_file():
        candidate = EXPERIMENTS_DIR / f"{name_or_path}.json"
        if not candidate.is_file():
            names = sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.json"))
            raise ExperimentConfigError(f"No experiment config {name_or_path!r}; give a path or one of {names}.")
        path = candidate
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ExperimentConfigError(f"{path} is not valid JSON: {err}") from None
    return validate(raw, str(path))


PHASES = PHASE_NAMES
