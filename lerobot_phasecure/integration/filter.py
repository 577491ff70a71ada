"""Curation as a stage of stock `lerobot-train`: the `--dataset.filter*` options.

LeRobot imports this package at start-up (plugin discovery, see `lerobot_policy_phasecure`)
and `install()` then

1. swaps LeRobot's `DatasetConfig` in `TrainPipelineConfig` for `FilteredDatasetConfig`,
   the same dataclass plus the filter options, so `lerobot-train --dataset.filter=...`
   parses and the options land in the run's `train_config.json` (LeRobot 0.7 still has no
   hook for dataset options: draccus rejects an unknown one);
2. resolves the filter into `dataset.episodes` while the configuration is built, before
   any dataset is, by calling `lerobot_phasecure.curate` (the function `phasecure curate`
   calls) on the episodes LeRobot itself would train on: `--dataset.episodes` minus
   `--dataset.exclude_episodes`, resolved by LeRobot's own `resolve_episode_indices` (0.7).
   The kept list is saved as `filter_kept_episodes`, so a resumed run reuses it instead of
   ranking again;
3. wraps LeRobot's `make_train_eval_datasets` so that the normalisation statistics of a
   filtered run are aggregated over the episodes it trains on, not the whole dataset
   (LeRobot 0.7's `make_dataset` still keeps the whole dataset's `meta.stats` when episodes
   are selected).

Supported: LeRobot 0.7.x (`SUPPORTED_LEROBOT`, the same range as the package's
dependency). On any other version `install()` raises with the reason and what to install.
"""

import json
import logging
import sys
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import numpy as np
from packaging.specifiers import SpecifierSet
from packaging.version import InvalidVersion, Version

from lerobot_phasecure.engine import settings
from lerobot_phasecure.engine.phases import PHASE_KEY

# LeRobot imports this module at every start-up (the plugin), so LeRobot's own modules,
# pyarrow and the curation engine are imported by the functions that use them: a
# `lerobot-train` without --dataset.filter (or a `lerobot-eval`) does not pay for them.

# The LeRobot releases this package is written against and tested on, as a PEP 440
# specifier; pyproject.toml's pins name the same range (tests/test_filter.py checks).
SUPPORTED_LEROBOT = ">=0.7.1,<0.8"
FILTERS = ("none", "global", "uniform", "phase_gated")

_installed = False


class FilterError(ValueError):
    """The --dataset.filter options are invalid; raised before training starts."""


def _lerobot_version() -> str:
    return version("lerobot")


def unsupported_lerobot_message(found: str) -> str | None:
    """Why LeRobot `found` cannot run this plugin, or None when it can."""
    try:
        if SpecifierSet(SUPPORTED_LEROBOT).contains(Version(found), prereleases=True):
            return None
    except InvalidVersion:
        pass
    return (
        f"lerobot-phasecure supports LeRobot 0.7.x ({SUPPORTED_LEROBOT}), found {found}. "
        f"Upgrade with: pip install 'lerobot[dataset]{SUPPORTED_LEROBOT}' "
        "(LeRobot 0.6 is no longer supported), or curate first with `phasecure curate` and train "
        "on the curated copy with your LeRobot."
    )


def check_lerobot_version() -> None:
    message = unsupported_lerobot_message(_lerobot_version())
    if message is not None:
        raise RuntimeError(message)


def kept_episode_stats(root: str | Path, episodes: list[int]) -> dict:
    """Normalisation statistics over `episodes` only, aggregated from the per-episode
    statistics that LeRobot stores in meta/episodes (the aggregation LeRobot itself uses
    when it writes or edits a dataset)."""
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
        raise FilterError(
            f"Per-episode statistics were found for {len(per_episode)} of {len(wanted)} kept episodes in {root}."
        )
    return aggregate_stats(per_episode)


def _check_filter(name: str) -> None:
    if name not in FILTERS:
        raise FilterError(f"Unknown --dataset.filter={name!r}. Filters are: {', '.join(FILTERS)}.")


def _dataset_location(cfg) -> str:
    if cfg.root:
        # LeRobot 0.7: with a subfolder, the dataset lives in root/subfolder.
        return str(Path(cfg.root) / cfg.subfolder) if cfg.subfolder else str(cfg.root)
    if cfg.subfolder:
        raise FilterError(
            "--dataset.filter with --dataset.subfolder needs --dataset.root (the local copy of the repository)."
        )
    return cfg.repo_id


def source_episodes(cfg, total_episodes: int) -> list[int] | None:
    """The episodes the filter ranks: those LeRobot would train on without it, i.e.
    `--dataset.episodes` minus `--dataset.exclude_episodes`, resolved by LeRobot's own
    `resolve_episode_indices` (None: every episode)."""
    from lerobot.datasets.utils import resolve_episode_indices

    return resolve_episode_indices(cfg.episodes, total_episodes, cfg.exclude_episodes)


def resolve(cfg) -> list[int] | None:
    """The episode list of a `FilteredDatasetConfig`'s filter (None for `none`); sets
    `cfg.filter_source_episodes` to the episodes it ranked."""
    from lerobot_phasecure.engine.curation import curate
    from lerobot_phasecure.engine.episodes import DatasetError, read_info, resolve_root
    from lerobot_phasecure.engine.strategies import CurationConfigError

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
        root = resolve_root(_dataset_location(cfg))
        episodes = source_episodes(cfg, int(read_info(root)["total_episodes"]))
        if episodes is not None and not episodes:
            raise FilterError(
                "--dataset.filter: --dataset.episodes / --dataset.exclude_episodes leave no episode to rank."
            )
        cfg.filter_source_episodes = None if episodes is None else list(episodes)
        result = curate(
            root,
            cfg.filter,
            metric=cfg.filter_metric,
            phase_metrics=phase_metrics,
            selection=selection,
            threshold=cfg.filter_threshold,
            aggregate=cfg.filter_aggregate,
            keep_fraction=cfg.filter_keep,
            episodes=episodes,
            state_key=cfg.filter_state_key,
            action_key=cfg.filter_action_key,
            phase_key=cfg.filter_phase_key,
            gripper_channel=cfg.filter_gripper_channel,
            truncate=cfg.filter_truncate,
        )
    except (CurationConfigError, DatasetError) as err:
        raise FilterError(f"--dataset.filter: {err}") from None
    logging.info(
        "phasecure filter %s kept %d of %d episodes",
        cfg.filter,
        len(result.kept_episodes),
        result.settings["num_episodes"],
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
        # Fraction of episodes the filter keeps, in (0, 1], or "auto" (the cut placed where
        # the aggregate scores separate; see curate).
        filter_keep: float | str = settings.KEEP_FRACTION
        # Metric of the global and uniform filters (default gripper_timing, as for curate
        # and phasecure; a selection's uniform metric for a thresholded phase_gated): a name
        # of lerobot_phasecure.engine.metrics.metric_names().
        filter_metric: str | None = None
        # phase_gated: a selection file written by the experiments' sweep, or inline JSON
        # such as '{"PREGRASP": "isolation_forest", ...}'.
        filter_phase_metrics: str | None = None
        # phase_gated: phases whose sweep success is below this fall back to filter_metric.
        filter_threshold: float | None = None
        # How per-phase ranks combine: mean, worst_phase or weighted (by each phase's
        # label-free score separation).
        filter_aggregate: str = settings.AGGREGATE
        # Features the filter reads (defaults match the LIBERO testbed and most datasets).
        filter_state_key: str = settings.STATE_KEY
        filter_action_key: str = settings.ACTION_KEY
        filter_phase_key: str | None = PHASE_KEY
        # Gripper channel of the state, by index or name (default: the first channel whose
        # name contains "gripper"), e.g. "gripper.pos" on an SO-101 or an index on a robot
        # whose channels have no such name. Used by gripper_timing and, on a dataset without
        # phase labels, by the gripper-transition segmentation.
        filter_gripper_channel: str | None = None
        # Frames kept per episode before scoring (default: the shortest episode's length).
        filter_truncate: int | None = None
        # Set by the filter: the episodes it ranked (`episodes` minus `exclude_episodes`;
        # None: all) and the ones it kept. A resumed run reads them from train_config.json
        # and trains on the same episodes.
        filter_source_episodes: list[int] | None = None
        filter_kept_episodes: list[int] | None = None

        def __post_init__(self) -> None:
            super().__post_init__()
            _check_filter(self.filter)
            if self.filter == "none":
                return
            if self.streaming:
                raise FilterError(
                    "--dataset.filter needs a map-style dataset; it does not work with --dataset.streaming=true."
                )
            if self.filter_kept_episodes is not None:
                # Resolved before (a resumed run): train on exactly those episodes again.
                self.episodes = list(self.filter_kept_episodes)
                return
            if self.filter_truncate is not None and self.filter_truncate < 1:
                raise FilterError(f"--dataset.filter_truncate must be at least 1 frame; got {self.filter_truncate}.")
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
