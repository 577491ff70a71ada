"""The detection study: how well each strategy's ranking finds the defective episodes,
from the datasets and their ground truth alone (no training, no rollouts).

For every task of an experiment and every curation condition that ranks episodes, the
same `curate` call a cell makes; the ranking's detection AUROC and how many defective
episodes the kept set still holds. Seconds per dataset, so it runs before any cell and
answers the dilution question (does averaging over phases wash out a one-phase signal?)
for a new defect before hours of rollouts are spent on it.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pandas as pd

from lerobot_phasecure.engine.diagnostics import load_ground_truth
from lerobot_phasecure.engine.episodes import load_episodes
from lerobot_phasecure.engine.phases import PHASE_NAMES
from lerobot_phasecure.experiments.cells import Cell, curate_cell, curation_spec, dataset_dir
from lerobot_phasecure.experiments.config import SELECTION_DEPENDENT, ExperimentConfig
from lerobot_phasecure.experiments.tables import write_table

log = logging.getLogger(__name__)
# Conditions whose curation is a ranking, in table order; the selection-dependent ones
# only where the task's sweep has written its selection.
RANKING = (
    "uniform",
    "sweep_free",
    "sweep_free_global",
    "phase_gated",
    "phase_gated_threshold",
    "worst_phase",
    "weighted",
)


def _selection(results: Path, task: str) -> dict | None:
    path = results / "selection" / f"{task}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def detection_frame(cfg: ExperimentConfig, results: Path) -> pd.DataFrame:
    """One row per (task, strategy): AUROC, defective kept, and the metrics it used."""
    rows = []
    for task in cfg.tasks:
        root = dataset_dir(cfg) / task
        truth = load_ground_truth(root)
        if truth is None:
            log.warning("detection: no dataset with ground truth at %s yet; %s left out.", root, task)
            continue
        # Read once and passed as a batch: curate keeps a batch's scores, so the ~40
        # rankings below score each (segment, metric) once instead of once per ranking.
        batch = load_episodes(root)
        selection = _selection(results, task)
        conditions = [f"global:{m}" for m in cfg.candidates] + [
            c for c in RANKING if c not in SELECTION_DEPENDENT or selection is not None
        ]
        specs = [(c, curation_spec(Cell(task, c, cfg.sweep_seed), cfg, selection)) for c in conditions]
        # The label-free choice under the other aggregations, and, as the upper bound of
        # any per-phase choice, the metric that detects best in each phase by the labels
        # (an analysis, never a curation strategy).
        for aggregate in ("worst_phase", "weighted"):
            specs.append(
                ("sweep_free", {**curation_spec(Cell(task, "sweep_free", 0), cfg, None), "aggregate": aggregate})
            )
        best = _best_per_phase(batch, cfg, truth)
        for aggregate in ("mean", "worst_phase", "weighted"):
            specs.append(("label_best", {"strategy": "phase_gated", "phase_metrics": best, "aggregate": aggregate}))
        for condition, spec in specs:
            kept, auroc = curate_cell(batch, spec, cfg.keep, truth)
            rows.append(_row(task, cfg, condition, spec, kept, auroc, truth))
    return pd.DataFrame(rows)


def _best_per_phase(batch, cfg: ExperimentConfig, truth) -> dict[str, str]:
    """Per phase, the candidate whose single-phase ranking has the highest AUROC."""
    best = {}
    for phase in PHASE_NAMES:
        aurocs = {
            m: curate_cell(batch, {"strategy": "global", "metric": m, "phase": phase}, cfg.keep, truth)[1]
            for m in cfg.candidates
        }
        best[phase] = max(cfg.candidates, key=lambda m: (aurocs[m], -cfg.candidates.index(m)))
    return best


def _row(task, cfg, condition, spec, kept, auroc, truth) -> dict:
    used = spec.get("phase_metrics") or spec.get("metric")
    return {
        "task": task,
        "dataset": dataset_dir(cfg).name,
        "defect": cfg.defect,
        "strategy": condition,
        "aggregate": spec.get("aggregate", "mean" if spec["strategy"] != "global" else ""),
        "metrics": json.dumps(used) if isinstance(used, dict) else used,
        "auroc": round(float(auroc), 3),
        "defective_kept": int(truth.loc[kept, "defective"].astype(bool).sum()),
        "of_defective": int(truth["defective"].astype(bool).sum()),
    }


def _keep_absent_tasks(frame: pd.DataFrame, cfg: ExperimentConfig, previous: Path) -> pd.DataFrame:
    """A run of some tasks (a part, or a machine that has only some datasets) must not
    drop the other tasks from the table: their rows are kept from the previous table when
    they were computed from the same dataset (same folder name, so the same generation
    parameters)."""
    absent = [t for t in cfg.tasks if frame.empty or t not in set(frame["task"])]
    if not absent or not previous.is_file():
        return frame
    old = pd.read_csv(previous)
    if "dataset" not in old.columns:
        return frame
    kept = old[old["task"].isin(absent) & (old["dataset"] == dataset_dir(cfg).name)]
    if kept.empty:
        return frame
    log.info("detection: %s kept from %s (no dataset here to recompute them).", sorted(set(kept["task"])), previous)
    merged = pd.concat([frame, kept], ignore_index=True)
    order = {t: i for i, t in enumerate(cfg.tasks)}
    return merged.sort_values("task", key=lambda col: col.map(order), kind="stable").reset_index(drop=True)


def choice_frame(detection: pd.DataFrame) -> pd.DataFrame:
    """Per task and phase: the metric the sweep chose, the sweep-free choice, the label-best
    metric, and whether the first two agree (the sweep column empty until the task's sweep
    has finished)."""

    def chosen(task, strategy):
        rows = detection[
            (detection["task"] == task) & (detection["strategy"] == strategy) & (detection["aggregate"] == "mean")
        ]
        return json.loads(rows.iloc[0]["metrics"]) if len(rows) else None

    rows = []
    for task in detection["task"].unique():
        sweep, free, best = chosen(task, "phase_gated"), chosen(task, "sweep_free"), chosen(task, "label_best")
        for phase in PHASE_NAMES:
            rows.append(
                {
                    "task": task,
                    "phase": phase,
                    "sweep": sweep[phase] if sweep else "",
                    "sweep_free": free[phase] if free else "",
                    "label_best": best[phase] if best else "",
                    "sweep_free_agrees": (free[phase] == sweep[phase]) if sweep and free else None,
                }
            )
    return pd.DataFrame(rows)


def write_detection(cfg: ExperimentConfig, results_dir: str | Path = "results") -> pd.DataFrame:
    """Write `results/<name>/detection.{md,csv}` and return the table."""
    results = Path(results_dir) / cfg.name
    frame = _keep_absent_tasks(detection_frame(cfg, results), cfg, results / "detection.csv")
    write_table(results, "detection", frame,
           f"Detection of {cfg.defect} by each ranking (no training; keep {cfg.keep} of {cfg.num_episodes})",
           "AUROC: probability that a clean episode ranks above a defective one. Selection-dependent rows "
           "use the sweep's selection file and appear once the task's sweep has finished. `label_best` is an "
           "analysis, not a strategy: per phase the metric whose ranking detects best by the ground truth, "
           "the upper bound of any per-phase metric choice.")  # fmt: skip
    if len(frame):
        write_table(results, "metric_choice", choice_frame(frame),
               "Metric per phase: the sweep's choice, the sweep-free choice, the best by the labels",
               "`sweep`: best closed-loop success of the per-phase sweep (the selection file); `sweep_free`: "
               "the highest gap statistic of the scores alone; `label_best`: the highest single-phase AUROC by "
               "the ground truth (an analysis, not a strategy).")  # fmt: skip
    return frame
