"""Choosing the metric of each phase without the simulator sweep: from how cleanly each
metric's scores split in two (`choose_metrics`, no labels), or from a few episodes a person
labelled good or bad (`select_from_labels`).

Phase-gated curation needs a metric per phase. The experiments choose it with a sweep that
trains and rolls out policies in simulation; a real robot's user has no simulator, but
often knows a few episodes are good or bad (they watched them, or the recorder kept a
success flag). `select_from_labels` scores every episode with every candidate metric in
every segment, and per segment keeps the metric whose scores best separate the labelled
episodes (the AUROC of good against bad, the direction taken from the labels).

The labels only choose metrics. The ranking itself stays unsupervised: `curate` ranks every
episode, labelled or not, by the chosen metrics fitted on the whole dataset.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lerobot_phasecure.engine.curation import ALL_SEGMENTS, score_segments
from lerobot_phasecure.engine.diagnostics import detection_auroc
from lerobot_phasecure.engine.episodes import (
    DatasetError,
    EpisodeBatch,
    column_to_numpy,
    load_episodes,
    read_info,
    resolve_root,
)
from lerobot_phasecure.engine.metrics import metric_names, usable_metrics
from lerobot_phasecure.engine.phases import Phase
from lerobot_phasecure.engine.separation import separation
from lerobot_phasecure.engine.strategies import Selection, check_metric, rank_normalise, segment_name

MIN_LABELS = 4  # per class; fewer works, with a warning


def _candidates(batch: EpisodeBatch, candidates: list[str] | None) -> list[str]:
    """The metrics to choose among: `candidates` (checked), by default every metric but the
    length probe; those that need a gripper only when the batch has one."""
    names = [m for m in metric_names() if m != "episode_length"] if candidates is None else list(candidates)
    for name in names:
        check_metric(name, "candidates")
    return usable_metrics(names, batch.gripper is not None)


def labels_from_file(path: str | Path) -> dict[str, list[int]]:
    """{"good": [...], "bad": [...]} episode indices from a JSON file."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f'Labels file {path} does not exist. Write one: {{"good": [0, 3], "bad": [5, 9]}}.')
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"Labels file {path} is not valid JSON: {err}.") from None
    if not isinstance(data, dict) or not all(isinstance(data.get(k), list) for k in ("good", "bad")):
        raise DatasetError(f'Labels file {path} needs two lists of episode indices: {{"good": [...], "bad": [...]}}.')
    return {k: sorted(int(e) for e in data[k]) for k in ("good", "bad")}


def labels_from_feature(dataset: str | Path, feature: str) -> dict[str, list[int]]:
    """Episodes whose boolean per-frame `feature` (e.g. `next.success`) is true on any frame
    are good; the others bad."""
    root = resolve_root(dataset)
    features = read_info(root).get("features", {})
    if feature not in features:
        flags = [k for k, f in features.items() if f.get("dtype") in ("bool", "int64", "float32") and "success" in k]
        raise DatasetError(
            f"{root} has no feature {feature!r} to take labels from"
            + (f"; features named like a success flag: {flags}" if flags else "")
            + '. Pass --labels.file= a JSON file {"good": [...], "bad": [...]} instead.'
        )
    good: set[int] = set()
    seen: set[int] = set()
    for path in sorted((root / "data").glob("**/*.parquet")):
        table = pq.read_table(path, columns=["episode_index", feature])
        seen.update(pc.unique(table["episode_index"]).to_pylist())
        flag = column_to_numpy(table[feature])[:, 0].astype(bool)
        good.update(np.asarray(table["episode_index"].to_numpy())[flag].tolist())
    return {"good": sorted(good), "bad": sorted(seen - good)}


def _check_labels(batch: EpisodeBatch, labels: dict[str, list[int]]) -> tuple[np.ndarray, np.ndarray]:
    good, bad = set(labels.get("good", [])), set(labels.get("bad", []))
    both = sorted(good & bad)
    if both:
        raise DatasetError(f"Episodes {both[:10]} are labelled both good and bad.")
    present = set(batch.episode_index.tolist())
    absent = sorted((good | bad) - present)
    if absent:
        raise DatasetError(f"Labelled episodes {absent[:10]} are not among the {len(present)} episodes read.")
    if not good or not bad:
        raise DatasetError(
            f"Choosing metrics needs at least one good and one bad episode; got {len(good)} good and {len(bad)} bad."
        )
    index = batch.episode_index
    return np.isin(index, sorted(good)), np.isin(index, sorted(bad))


def select_from_labels(
    dataset: str | Path | EpisodeBatch,
    labels: dict[str, list[int]],
    candidates: list[str] | None = None,
    **read_kwargs,
) -> Selection:
    """A selection (a metric per phase, the uniform and the global metric, and the
    direction of each) chosen by how well each metric separates the labelled episodes.

    For every segment (each phase and the whole trajectory) and candidate metric, the
    AUROC of its scores at putting the good labelled episodes above the bad ones. A metric
    with an AUROC below 0.5 separates too, the other way round: its direction is -1 and its
    separation 1 - AUROC. Per segment the metric with the highest separation is chosen;
    ties go to the label-free `separation` of its scores over the whole dataset, then to
    the earlier candidate. The uniform metric is the one whose mean of per-phase ranks
    separates the labels best; the global metric the best over the whole trajectory. An
    unsegmented episode counts as the worst in every phase, as `curate` ranks it.

    Returns:
        A `Selection` that `curate(strategy="phase_gated", selection=...)` takes as is,
        with `label_auroc` ({segment: {metric: AUROC}}) and the label counts in `extra`.
    """
    batch = dataset if isinstance(dataset, EpisodeBatch) else load_episodes(dataset, **read_kwargs)
    names = _candidates(batch, candidates)
    good, bad = _check_labels(batch, labels)
    labelled = good | bad
    segments = ALL_SEGMENTS if batch.segmented.any() else (None,)
    scores = score_segments(batch, [(p, m) for p in segments for m in names])

    def oriented(phase, name) -> np.ndarray:
        values = np.asarray(scores[(phase, name)], dtype=np.float64)
        if phase is not None:
            values = np.where(batch.segmented, values, -np.inf)  # last, as curate ranks it
        return values

    auroc = {
        segment_name(p): {m: detection_auroc(oriented(p, m)[labelled], bad[labelled]) for m in names} for p in segments
    }
    directions = {f"{seg}.{m}": (1 if a >= 0.5 else -1) for seg, row in auroc.items() for m, a in row.items()}

    def best(seg: str, phase) -> str:
        def key(m: str):
            a = auroc[seg][m]
            # Label-free tie-break on the raw scores (an unsegmented episode's phase is NaN).
            return (max(a, 1 - a), separation(scores[(phase, m)]), -names.index(m))

        return max(names, key=key)

    chosen = {segment_name(p): best(segment_name(p), p) for p in segments}
    uniform_auroc = {}
    if batch.segmented.any():
        for m in names:
            ranks = np.mean([rank_normalise(directions[f"{p.name}.{m}"] * oriented(p, m)) for p in Phase], axis=0)
            uniform_auroc[m] = detection_auroc(ranks[labelled], bad[labelled])
        uniform = max(names, key=lambda m: (uniform_auroc[m], -names.index(m)))
    else:
        uniform = chosen[segment_name(None)]
    phase_metrics = {p.name: chosen[p.name] for p in Phase} if batch.segmented.any() else {}
    used = {f"{seg}.{m}" for seg, m in chosen.items()} | {f"{p.name}.{uniform}" for p in Phase}
    return Selection(
        phase_metrics=phase_metrics,
        uniform_metric=uniform,
        directions={k: v for k, v in directions.items() if v != 1 and k in used},
        extra={
            "global_metric": chosen[segment_name(None)],
            "method": "labels",
            "labels": {"good": int(good.sum()), "bad": int(bad.sum())},
            "label_separation": {seg: max(auroc[seg][m], 1 - auroc[seg][m]) for seg, m in chosen.items()},
            "uniform_label_auroc": uniform_auroc or None,
            "label_auroc": auroc,
            "note": "Labels chose the metrics only; curate ranks every episode without them.",
        },
    )


def choose_metrics(dataset, candidates: list[str] | None = None, **read_kwargs) -> dict:
    """Choose, without the sweep, the metric per phase (and over the whole trajectory)
    whose scores split most cleanly into two groups (highest `separation`); ties go to the
    earlier candidate.

    Args:
        dataset: a dataset root, a repo id in the local cache, or an `EpisodeBatch`.
        candidates: metric names (default: every metric but the length probe).
        read_kwargs: how to read the dataset (see `load_episodes`).

    Returns:
        {"phase_metrics": {phase: metric}, "global_metric": metric,
         "separation": {segment: {metric: value}}}; `phase_metrics` is a selection that
        `curate(strategy="phase_gated", phase_metrics=...)` takes as is.
    """
    batch = dataset if isinstance(dataset, EpisodeBatch) else load_episodes(dataset, **read_kwargs)
    names = _candidates(batch, candidates)
    scores = score_segments(batch, [(p, m) for p in ALL_SEGMENTS for m in names])
    table = {segment_name(p): {m: separation(scores[(p, m)]) for m in names} for p in ALL_SEGMENTS}
    best = {seg: max(names, key=lambda m: (table[seg][m], -names.index(m))) for seg in table}
    trajectory = segment_name(None)
    return {
        "phase_metrics": {seg: m for seg, m in best.items() if seg != trajectory},
        "global_metric": best[trajectory],
        "separation": table,
    }
