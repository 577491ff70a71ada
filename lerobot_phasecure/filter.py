"""Curation as a stage of stock `lerobot-train`: the `--dataset.filter*` options.

LeRobot imports this package at start-up (plugin discovery, see `lerobot_policy_phasecure`)
and `install()` then

1. swaps LeRobot's `DatasetConfig` in `TrainPipelineConfig` for `FilteredDatasetConfig`,
   the same dataclass plus the filter options, so `lerobot-train --dataset.filter=...`
   parses and the options land in the run's `train_config.json`;
2. resolves the filter into `dataset.episodes` while the configuration is built, before
   any dataset is, by calling `lerobot_phasecure.curate` (the function `phasecure curate`
   calls); the kept list is saved as `filter_kept_episodes`, so a resumed run reuses it
   instead of ranking again;
3. wraps LeRobot's `make_train_eval_datasets` so that the normalisation statistics of a
   filtered run are aggregated over the episodes it trains on, not the whole dataset.
"""


import json
import logging
from dataclasses import dataclass
from pathlib import Path

SUPPORTED_LEROBOT = ("0.6.",)
FILTERS = ("none", "global", "uniform", "phase_gated")

_installed = False


class FilterError(ValueError):
    """The --dataset.filter options are invalid; raised before training starts."""


def _lerobot_version() -> str:
    from importlib.metadata import version

    return version("lerobot")


def check_lerobot_version() -> None:
    found = _lerobot_version()
    if not found.startswith(SUPPORTED_LEROBOT):
        raise RuntimeError(
            f"lerobot-phasecure's --dataset.filter supports LeRobot {', '.join(v + 'x' for v in SUPPORTED_LEROBOT)}, "
            f"found {found}. Install lerobot==0.6.1, or curate first with `phasecure curate` and "
            "train on the curated copy."
        )


def kept_episode_stats(root: str | Path, episodes: list[int]) -> dict:
    """Normalisation statistics over `episodes` only, aggregated from the per-episode
    statistics that LeRobot stores in meta/episodes (the aggregation LeRobot itself uses
    when it writes or edits a dataset)."""
    import numpy as np
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import aggregate_stats

    files = sorted((Path(root) / "meta" / "episodes").glob("**/*.parquet"))
    tables = [pq.read_table(f) for f in files]
    wanted = set(int(e) for e in episodes)
    per_episode = []
    for table in tables:
        columns = [c for c in table.column_names if c.startswith("stats/")]
        data = table.select(["episode_index", *columns]).to_pydict()
        for row, ep in enumerate(data["episode_index"]):
            if int(ep) not in wanted:
                continue
            stats: dict[str, dict] = {}
            for col in columns:
                _, key, stat = col.split("/", 2)
                stats.setdefault(key, {})[stat] = np.asarray(data[col][row], dtype=np.float64)
            per_episode.append(stats)
    if len(per_episode) != len(wanted):
        raise FilterError(f"Per-episode statistics were found for {len(per_episode)} of {len(wanted)} kept episodes in {root}.")
    return aggregate_stats(per_episode)


def _check_filter(name: str) -> None:
    if name not in FILTERS:
        raise FilterError(f"Unknown --dataset.filter={name!r}. Filters are: {', '.join(FILTERS)}.")


def _dataset_location(cfg) -> str:
    if cfg.root:
        return str(cfg.root)
    return cfg.repo_id


def resolve(cfg) -> list[int] | None:
    """The episode list of a `FilteredDatasetConfig`'s filter (None for `none`)."""
    from lerobot_phasecure.curation import curate
    from lerobot_phasecure.strategies import CurationConfigError

    _check_filter(cfg.filter)
    if cfg.filter == "none":
        return None
    phase_metrics, selection = None, None
    if cfg.filter_phase_metrics:
        text = cfg.filter_phase_metrics.strip()
        if text.startswith("{"):
            try:
                phase_metrics = json.loads(text)
            except json.JSONDecodeError as err:
                raise FilterError(f"--dataset.filter_phase_metrics is neither a file nor valid JSON: {err}.") from None
        else:
            selection = text
    try:
        result = curate(
            _dataset_location(cfg),
            cfg.filter,
            metric=cfg.filter_metric,
            phase_metrics=phase_metrics,
            selection=selection,
            threshold=cfg.filter_threshold,
            aggregate=cfg.filter_aggregate,
            keep_fraction=cfg.filter_keep,
            episodes=cfg.episodes,
            state_key=cfg.filter_state_key,
            action_key=cfg.filter_action_key,
            phase_key=cfg.filter_phase_key,
        )
    except CurationConfigError as err:
        raise FilterError(f"--dataset.filter: {err}") from None
    logging.info(
        "phasecure filter %s kept %d of %d episodes", cfg.filter, len(result.kept_episodes), result.settings["num_episodes"]
    )
    return result.kept_episodes


def _make_filtered_config_class():
    from lerobot.configs.default import DatasetConfig

    @dataclass
    class FilteredDatasetConfig(DatasetConfig):
        # Curation filter applied before training (lerobot-phasecure): none, global (one
        # metric over the whole trajectory), uniform (one metric in every phase) or
        # phase_gated (a metric per phase).
        filter: str = "none"
        # Fraction of episodes the filter keeps, in (0, 1].
        filter_keep: float = 0.75
        # Metric of the global and uniform filters (and the fallback of a thresholded
        # phase_gated): gripper_timing, isolation_forest, knn_distance, smoothness,
        # action_entropy, trajectory_alignment or episode_length.
        filter_metric: str | None = None
        # phase_gated: a selection file written by the experiments' sweep, or inline JSON
        # such as '{"PREGRASP": "isolation_forest", ...}'.
        filter_phase_metrics: str | None = None
        # phase_gated: phases whose sweep success is below this fall back to filter_metric.
        filter_threshold: float | None = None
        # How per-phase ranks combine: mean, worst_phase or weighted (by each phase's
        # label-free score separation).
        filter_aggregate: str = "mean"
        # Features the filter reads (defaults match the LIBERO testbed and most datasets).
        filter_state_key: str = "observation.state"
        filter_action_key: str = "action"
        filter_phase_key: str | None = "observation.phase"
        # Set by the filter: the episodes it ranked and the ones it kept. A resumed run
        # reads them from train_config.json and trains on the same episodes.
        filter_source_episodes: list[int] | None = None
        filter_kept_episodes: list[int] | None = None

        def __post_init__(self) -> None:
            super().__post_init__()
            _check_filter(self.filter)
            if self.filter == "none":
                return
            if self.streaming:
                raise FilterError("--dataset.filter needs a map-style dataset; it does not work with --dataset.streaming=true.")
            if self.filter_kept_episodes is not None:
                # Resolved before (a resumed run): train on exactly those episodes again.
                self.episodes = list(self.filter_kept_episodes)
                return
            self.filter_source_episodes = None if self.episodes is None else list(self.episodes)
            kept = resolve(self)
            self.filter_kept_episodes = kept
            self.episodes = list(kept)

    FilteredDatasetConfig.__module__ = __name__
    FilteredDatasetConfig.__qualname__ = "FilteredDatasetConfig"
    return FilteredDatasetConfig


FilteredDatasetConfig = None  # set by install()


def _wrap_dataset_factory() -> None:
    import lerobot.datasets.factory as factory

    original = factory.make_train_eval_datasets
    if getattr(original, "_phasecure", False):
        return

    def make_train_eval_datasets(cfg):
        dataset, eval_dataset = original(cfg)
        ds_cfg = cfg.dataset
        if getattr(ds_cfg, "filter", "none") != "none":
            episodes = dataset.episodes if dataset.episodes is not None else list(range(dataset.meta.total_episodes))
            stats = kept_episode_stats(dataset.root, episodes)
            for key in dataset.meta.camera_keys:  # keep LeRobot's (ImageNet) image stats
                if key in dataset.meta.stats:
                    stats[key] = dataset.meta.stats[key]
            dataset.meta.stats = stats
            logging.info("phasecure filter: normalisation statistics over the %d kept episodes", len(episodes))
        return dataset, eval_dataset

    make_train_eval_datasets._phasecure = True
    factory.make_train_eval_datasets = make_train_eval_datasets
    import sys

    train_module = sys.modules.get("lerobot.scripts.lerobot_train")
    if train_module is not None:
        train_module.make_train_eval_datasets = make_train_eval_datasets


def install() -> None:
    """Add the filter options to lerobot-train's configuration (idempotent)."""
    global _installed, FilteredDatasetConfig
    if _installed:
        return
    check_lerobot_version()
    from lerobot.configs import train as train_config

    FilteredDatasetConfig = _make_filtered_config_class()
    pipeline = train_config.TrainPipelineConfig
    pipeline.__annotations__["dataset"] = FilteredDatasetConfig
    pipeline.__dataclass_fields__["dataset"].type = FilteredDatasetConfig
    _wrap_dataset_factory()
    _installed = True
