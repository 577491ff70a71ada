"""`curate`: the one function that every entry point (the CLI, the lerobot-train filter,
the experiments) calls to score a dataset's episodes and choose which to keep."""

from __future__ import annotations

import json
import logging
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from lerobot_phasecure.engine import settings as defaults
from lerobot_phasecure.engine.episodes import (
    DEFAULT_ACTION_KEY,
    DEFAULT_PHASE_KEY,
    DEFAULT_STATE_KEY,
    DatasetError,
    EpisodeBatch,
    load_episodes,
)
from lerobot_phasecure.engine.metrics import (
    dataset_context,
    get_metric,
    make_segments,
    metric_names,
    usable_metrics,
)
from lerobot_phasecure.engine.phases import Phase
from lerobot_phasecure.engine.separation import separation
from lerobot_phasecure.engine.strategies import (
    AUTO,
    CurationConfigError,
    Selection,
    aggregate_ranks,
    auto_keep_count,
    check_keep_fraction,
    keep_count,
    make_plan,
    rank_normalise,
    ranking,
    segment_name,
    select_top,
)

log = logging.getLogger(__name__)

CHUNK_SIZE = 1024
ALL_SEGMENTS: tuple[Phase | None, ...] = (None, *Phase)


def _few(names: list[str], count: int = 8) -> str:
    return ", ".join(names[:count]) + (f", ... ({len(names)} in all)" if len(names) > count else "")


def score_column(phase: Phase | None, metric: str) -> str:
    return f"score.{segment_name(phase)}.{metric}"


def rank_column(phase: Phase | None, metric: str) -> str:
    return f"rank.{segment_name(phase)}.{metric}"


# Scores are a pure function of the batch and the (segment, metric) pair (fitted metrics
# use fixed random states), so every curate() call on the same loaded batch shares them:
# a sweep over strategies scores each pair once.
_SCORE_CACHE: "weakref.WeakKeyDictionary[EpisodeBatch, dict]" = weakref.WeakKeyDictionary()
_REFERENCES = "references"  # the cache's entry for the batch's `DatasetContext` references


def score_segments(
    batch: EpisodeBatch,
    requests: list[tuple[Phase | None, str]],
    *,
    chunk_size: int = CHUNK_SIZE,
    progress: bool = False,
) -> dict[tuple[Phase | None, str], np.ndarray]:
    """Score every episode of `batch` for each (segment, metric) request.

    Segments are built chunk by chunk of `chunk_size` episodes, once per chunk for all the
    metrics of that segment. Unfitted metrics score each chunk; fitted metrics describe
    each chunk, then fit once on every episode's description and score them all in one
    call. Working memory is bounded by the chunk, not the dataset (fitted metrics keep
    their fixed-size descriptions of every episode).

    Returns:
        {(segment, metric): (E,) scores}, higher = better, NaN for an absent segment.
    """
    cache = _SCORE_CACHE.setdefault(batch, {})
    todo: dict[Phase | None, list[str]] = {}
    for phase, name in dict.fromkeys(requests):
        if (phase, name) not in cache:
            todo.setdefault(phase, []).append(name)
    if todo:
        # The dataset-wide references, computed on first use and shared by every segment.
        shared = cache.setdefault(_REFERENCES, {})
        bar = tqdm(total=sum(map(len, todo.values())), desc="scoring", unit="metric", disable=not progress, leave=False)
        for phase, names in todo.items():
            context = dataset_context(batch, phase, shared)
            metrics = {name: get_metric(name) for name in names}
            parts: dict[str, list[np.ndarray]] = {name: [] for name in names}
            for start in range(0, batch.num_episodes, chunk_size):
                segments = make_segments(batch, phase, slice(start, start + chunk_size), context=context)
                for name, metric in metrics.items():
                    parts[name].append(metric.describe(segments) if metric.fitted else metric.score(segments))
            for name, metric in metrics.items():
                values = np.concatenate(parts[name])
                cache[(phase, name)] = metric.fit(values).score_described(values) if metric.fitted else values
                bar.update()
        bar.close()
    return {key: cache[key] for key in dict.fromkeys(requests)}


@dataclass
class CurationResult:
    """What `curate` decided, and why.

    Attributes:
        kept_episodes: sorted episode indices to keep.
        dropped_episodes: sorted episode indices to drop.
        scores: one row per episode: `length`, `frames.<phase>`, the `grasp_frame` and
            `release_frame` found (-1: none), `unsegmented` (why its phases could not be
            found, "" when they were), `score.<segment>.<metric>` raw scores,
            `rank.<segment>.<metric>` per-segment ranks in [0, 1] (higher = better; 0 for
            an unsegmented episode in every phase), the `aggregate`, its `position`
            (1 = best), the `lowest_segment` of its plan and `kept`.
        settings: the exact settings, JSON-serialisable, to reproduce the decision.
        batch: the episodes as read (for plots and for writing phase labels).
    """

    kept_episodes: list[int]
    dropped_episodes: list[int]
    scores: pd.DataFrame
    settings: dict = field(default_factory=dict)
    batch: EpisodeBatch | None = field(default=None, repr=False, compare=False)

    def settings_json(self) -> str:
        return json.dumps(self.settings, indent=2, sort_keys=True) + "\n"


def curate(
    dataset: str | Path | EpisodeBatch,
    strategy: str = defaults.STRATEGY,
    *,
    metric: str | None = None,
    phase_metrics: dict[str, str] | None = None,
    selection: str | Path | Selection | None = None,
    threshold: float | None = None,
    phase_success: dict[str, float] | None = None,
    aggregate: str = defaults.AGGREGATE,
    keep_fraction: float | str = defaults.KEEP_FRACTION,
    keep: int | None = None,
    phase: str | None = None,
    state_key: str = DEFAULT_STATE_KEY,
    action_key: str = DEFAULT_ACTION_KEY,
    phase_key: str | None = DEFAULT_PHASE_KEY,
    gripper_channel: int | str | None = None,
    truncate: int | None = None,
    episodes: list[int] | None = None,
    score_all: bool = False,
    chunk_size: int = CHUNK_SIZE,
    progress: bool = False,
) -> CurationResult:
    """Score the episodes of a LeRobotDataset and keep the best `keep_fraction`.

    Args:
        dataset: a dataset root, a repo id in the local LeRobot cache, or an
            already-loaded `EpisodeBatch`.
        strategy: ``global``, ``uniform`` or ``phase_gated``.
        metric: the metric of ``global`` and ``uniform`` (default, as everywhere:
            ``gripper_timing``), and the fallback of a thresholded ``phase_gated``.
        phase_metrics: {phase: metric} for ``phase_gated``.
        selection: a selection file (or `Selection`) giving phase_metrics, and optionally
            phase_success, threshold and the fallback metric; explicit arguments win.
        threshold: with ``phase_gated``, phases whose `phase_success` is below it use
            `metric` instead of their selected metric.
        aggregate: how per-phase ranks combine: ``mean``, ``worst_phase`` or ``weighted``
            (by each phase's label-free `separation`).
        keep_fraction: fraction of episodes kept, in (0, 1] (the count is rounded down), or
            ``"auto"``: the cut placed where the aggregate scores separate
            (`strategies.auto_keep_count`); the evidence is in the settings (`keep_rule`).
        keep: keep exactly this many episodes instead of a fraction.
        phase: with ``global``, score this phase alone instead of the whole trajectory.
        state_key, action_key, phase_key, gripper_channel, truncate, episodes: how to read
            the dataset (see `load_episodes`).
        score_all: also score every metric on every segment, for the scores table.
        chunk_size: episodes per chunk for the metrics that score chunk by chunk.
        progress: show progress bars.

    Returns:
        A `CurationResult`.

    Raises:
        CurationConfigError: invalid settings, raised before the dataset is read.
        DatasetError: a dataset that cannot be curated as asked.
    """
    if isinstance(selection, (str, Path)):
        selection = Selection.load(selection)
    directions: dict[str, int] = {}
    if selection is not None:
        directions = dict(selection.directions)
        phase_metrics = phase_metrics or selection.phase_metrics
        phase_success = phase_success or selection.phase_success or None
        threshold = threshold if threshold is not None else selection.threshold
        if strategy == "global":
            metric = metric or selection.extra.get("global_metric")
        metric = metric or selection.uniform_metric
    if metric is None and strategy in ("global", "uniform"):
        metric = defaults.METRIC
    keep_fraction = check_keep_fraction(keep_fraction)
    plan = make_plan(
        strategy,
        metric=metric,
        phase_metrics=phase_metrics,
        threshold=threshold,
        phase_success=phase_success,
        aggregate=aggregate,
        phase=phase,
    )
    if keep is not None and (int(keep) != keep or keep < 1):
        raise CurationConfigError(f"keep must be a positive number of episodes, got {keep}.")

    if isinstance(dataset, EpisodeBatch):
        batch = dataset
    else:
        batch = load_episodes(
            dataset,
            state_key=state_key,
            action_key=action_key,
            phase_key=phase_key,
            gripper_channel=gripper_channel,
            truncate=truncate,
            episodes=episodes,
        )
    auto = keep is None and keep_fraction == AUTO
    count = keep_count(batch.num_episodes, keep_fraction) if keep is None and not auto else int(keep or 1)
    if count > batch.num_episodes:
        raise CurationConfigError(f"keep={count} is more than the {batch.num_episodes} episodes to rank.")
    segmented = batch.segmented
    unsegmented = {int(batch.episode_index[i]): str(batch.unsegmented[i]) for i in np.flatnonzero(~segmented)}
    uses_phases = any(p is not None for p, _ in plan.assignments)
    if uses_phases and not segmented.any():
        why = sorted(set(unsegmented.values()))
        raise DatasetError(
            f"No episode's phases could be found ({'; '.join(why)}), so strategy={plan.strategy} has no "
            "phase to score. Use a whole-trajectory strategy, --curation.strategy=global "
            "--curation.metric=smoothness (any metric), or give the phases: --dataset.phase_key= a "
            "per-frame phase feature, or --dataset.gripper_channel= the gripper channel."
        )
    if any(get_metric(m).needs_gripper for _, m in plan.assignments) and batch.gripper is None:
        raise DatasetError(
            f"gripper_timing needs the gripper, and no state channel ({_few(batch.state_names)}) nor action "
            "channel is named like 'gripper'. Pass --dataset.gripper_channel= (index or name), or choose another "
            "--curation.metric."
        )
    if unsegmented:
        log.warning(
            "%d of %d episodes have no phases (%s); %s",
            len(unsegmented),
            batch.num_episodes,
            "; ".join(f"{r}: {sum(v == r for v in unsegmented.values())}" for r in sorted(set(unsegmented.values()))),
            "they rank last in every phase." if uses_phases else "whole-trajectory scores are unaffected.",
        )

    requests = list(plan.assignments)
    if score_all:
        usable = usable_metrics(metric_names(), batch.gripper is not None)
        segments = ALL_SEGMENTS if segmented.any() else (None,)
        requests += [(p, m) for p in segments for m in usable]
    scores = score_segments(batch, requests, chunk_size=chunk_size, progress=progress)

    table = {"episode_index": batch.episode_index, "length": batch.lengths}
    for phase in Phase:
        table[f"frames.{phase.name}"] = batch.bounds[:, phase, 1] - batch.bounds[:, phase, 0]
    table["grasp_frame"] = batch.events[:, 0]
    table["release_frame"] = batch.events[:, 1]
    # An object array of str goes into the table as it is; anything else becomes str.
    reasons = batch.unsegmented
    table["unsegmented"] = reasons if reasons.dtype == object else reasons.astype(str)
    used_directions = {}
    for (phase, name), values in scores.items():
        key = f"{segment_name(phase)}.{name}"
        sign = int(directions.get(key, 1)) if (phase, name) in plan.assignments else 1
        if sign != 1:
            used_directions[key] = sign
        table[score_column(phase, name)] = values
        ranks = rank_normalise(sign * values)
        if phase is not None:
            ranks[~segmented] = 0.0  # no phases found: last in every phase
        table[rank_column(phase, name)] = ranks
    # A metric that scores every episode alike in its segment (gripper timing where the
    # gripper never moves) ranks nothing there: say so, it is easy to select by accident.
    flat = [
        f"{segment_name(p)}.{m}"
        for p, m in plan.assignments
        if np.allclose(scores[(p, m)], scores[(p, m)][0], rtol=0, atol=1e-12, equal_nan=True)
    ]
    if flat:  # uniform uses one metric everywhere by design: a note, not a warning
        log.log(
            logging.INFO if plan.strategy == "uniform" else logging.WARNING,
            "%s: every episode has the same score, so %s nothing and the other segments decide; "
            "choose another metric there.",
            ", ".join(flat),
            "they rank" if len(flat) > 1 else "it ranks",
        )
    ranks = np.stack([table[rank_column(p, m)] for p, m in plan.assignments], axis=1)
    # weighted: each phase counts by how cleanly its scores split into two groups.
    weights = np.array([separation(scores[a]) for a in plan.assignments]) if plan.aggregate == "weighted" else None
    agg = aggregate_ranks(ranks, plan.aggregate, weights)
    keep_rule = None
    if auto:
        # Ranks spread any scores evenly, so the cut is placed on the scores themselves: the
        # raw scores of a one-segment plan, else the mean of each segment's standardised
        # scores (an episode without phases at the bottom of every segment).
        columns = []
        for p, m in plan.assignments:
            values = int(directions.get(f"{segment_name(p)}.{m}", 1)) * np.asarray(scores[(p, m)], dtype=np.float64)
            finite = np.isfinite(values)
            if p is not None:
                finite &= segmented
            spread = values[finite].std() if finite.sum() > 1 else 0.0
            z = (values - values[finite].mean()) / spread if spread > 1e-12 else np.zeros_like(values)
            columns.append(np.where(finite, z, np.nan))
        evidence = np.stack(columns, axis=1)
        evidence = np.where(
            np.isfinite(evidence), evidence, np.nanmin(evidence) if np.isfinite(evidence).any() else 0.0
        )
        count, keep_rule = auto_keep_count(evidence.mean(axis=1))
    order = ranking(agg, batch.episode_index)
    kept = select_top(agg, batch.episode_index, count, order)
    table["aggregate"] = agg
    position = np.empty(batch.num_episodes, dtype=np.int64)
    position[order] = np.arange(1, batch.num_episodes + 1)
    table["position"] = position
    names = [segment_name(p) for p, _ in plan.assignments]
    table["lowest_segment"] = np.array(names, dtype=object)[ranks.argmin(axis=1)]
    table["kept"] = kept
    frame = pd.DataFrame(table)

    settings = {
        **plan.describe(),
        "no_signal": flat,
        "weights": None
        if weights is None
        else {segment_name(p): float(w) for (p, _), w in zip(plan.assignments, weights)},
        "metric": metric,
        "phase_metrics": {segment_name(p): m for p, m in plan.assignments} if strategy == "phase_gated" else None,
        "threshold": threshold,
        "phase_success": phase_success,
        "keep_fraction": keep_fraction if keep is None else None,
        "keep_rule": keep_rule,
        "keep_count": count,
        "phase": phase,
        "num_episodes": batch.num_episodes,
        "truncate": batch.horizon,
        "phase_source": batch.phase_source,
        "state_key": state_key,
        "action_key": action_key,
        "phase_key": phase_key,
        "gripper_channel": batch.gripper_name,
        "unsegmented_episodes": unsegmented,
        "directions": used_directions or None,
        "episodes": None if episodes is None else sorted(int(e) for e in episodes),
        "dataset": None if batch.root is None else str(batch.root),
    }
    return CurationResult(
        kept_episodes=np.sort(batch.episode_index[kept]).tolist(),
        dropped_episodes=np.sort(batch.episode_index[~kept]).tolist(),
        scores=frame,
        settings=settings,
        batch=batch,
    )
