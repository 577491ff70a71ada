"""How well a selection chosen from a few labelled episodes ranks the rest.

For each task's contaminated dataset: draw `good` clean and `bad` defective episodes
(ground truth plays the person who labelled them), choose metrics with
`phasecure select`'s `select_from_labels`, rank every episode phase-gated with that
selection, and measure the detection AUROC on the episodes that were NOT labelled. Beside
it, on the same unlabelled episodes: the sweep's selection (from the committed results)
and the label-free choice (`choose_metrics`). No training, no rollouts.

    python -m lerobot_phasecure.experiments.label_draws --datasets=DIR --output=results/label_selection

Over the replication's dataset draws (each with its own datasets and sweep), with k labelled
episodes (half clean, half defective) for each k:

    python -m lerobot_phasecure.experiments.label_draws --configs=replication_draw0,replication_draw1 \
        --k=4,8 --output=results/label_selection/replication
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_phasecure.engine.curation import curate
from lerobot_phasecure.engine.diagnostics import detection_auroc, load_ground_truth
from lerobot_phasecure.engine.episodes import load_episodes
from lerobot_phasecure.engine.io import atomic_write_frame, atomic_write_text
from lerobot_phasecure.engine.metric_choice import choose_metrics, select_from_labels
from lerobot_phasecure.engine.strategies import Selection
from lerobot_phasecure.experiments.cells import dataset_dir, draw_labels
from lerobot_phasecure.experiments.config import load_experiment
from lerobot_phasecure.experiments.tables import command_on_machine


def run_task(
    root: Path, sweep: Selection | None, draws: int, good: int, bad: int, seed: int, candidates: list[str] | None = None
) -> list[dict]:
    batch = load_episodes(root)
    truth = load_ground_truth(root)
    defective = truth.loc[batch.episode_index, "defective"].to_numpy(dtype=bool)
    clean_idx = batch.episode_index[~defective]
    bad_idx = batch.episode_index[defective]
    free = choose_metrics(batch, candidates)
    rows = []
    for draw in range(draws):
        labels = draw_labels(clean_idx, bad_idx, good, bad, seed + draw)
        unlabelled = ~np.isin(batch.episode_index, labels["good"] + labels["bad"])
        chosen = select_from_labels(batch, labels, candidates)
        rankings = {
            "labels:phase_gated": curate(batch, "phase_gated", selection=chosen),
            "labels:uniform": curate(batch, "uniform", metric=chosen.uniform_metric, selection=chosen),
            "labels:global": curate(batch, "global", metric=chosen.extra["global_metric"], selection=chosen),
            "sweep_free:phase_gated": curate(batch, "phase_gated", phase_metrics=free["phase_metrics"]),
            "sweep_free:global": curate(batch, "global", metric=free["global_metric"]),
        }
        if sweep is not None:
            rankings["sweep:phase_gated"] = curate(batch, "phase_gated", phase_metrics=sweep.phase_metrics)
        for name, result in rankings.items():
            agg = result.scores["aggregate"].to_numpy()
            rows.append(
                {
                    "task": root.name,
                    "draw": draw,
                    "ranking": name,
                    "metrics": json.dumps(result.settings["assignments"]),
                    "directions": json.dumps(result.settings.get("directions") or {}),
                    "auroc_unlabelled": detection_auroc(agg[unlabelled], defective[unlabelled]),
                    "num_unlabelled": int(unlabelled.sum()),
                    "labels": json.dumps(labels) if name.startswith("labels") else "",
                }
            )
    return rows


def summarise(frame: pd.DataFrame) -> pd.DataFrame:
    group = frame.groupby(["task", "ranking"], sort=False)["auroc_unlabelled"]
    out = group.agg(["mean", "min", "max", "count"]).reset_index()
    return out.rename(columns={"count": "draws"})


def run_configs(args) -> int:
    """Every dataset draw of `args.configs` (its datasets, its sweep's selection) and every k."""
    rows = []
    for name in args.configs.split(","):
        cfg = load_experiment(name)
        for task in cfg.tasks:
            root = dataset_dir(cfg) / task
            if not (root / "meta" / "info.json").is_file():
                print(f"skip {name} {task}: no dataset at {root}", file=sys.stderr)
                continue
            sel_path = Path(args.results_dir) / cfg.name / "selection" / f"{task}.json"
            sweep = Selection.load(sel_path) if sel_path.is_file() else None
            for k in (int(x) for x in args.k.split(",")):
                found = run_task(root, sweep, args.draws, k // 2, k - k // 2, args.seed, list(cfg.candidates))
                rows += [{"dataset_draw": cfg.name, "k": k, **r} for r in found]
    frame = pd.DataFrame(rows).rename(columns={"draw": "label_draw"})
    out = Path(args.output)
    atomic_write_frame(frame, out / "draws.csv")
    keys = ["k", "task", "ranking"]
    summary = frame.groupby(keys, sort=False)["auroc_unlabelled"].agg(["mean", "min", "max", "count"]).reset_index()
    per_draw = frame.groupby([*keys, "dataset_draw"], sort=False)["auroc_unlabelled"].mean().unstack("dataset_draw")
    atomic_write_frame(summary, out / "summary.csv")
    command = command_on_machine("lerobot_phasecure.experiments.label_draws", args.argv)
    text = [
        "# Metrics chosen from k labelled episodes, on every dataset draw: detection on the rest",
        "",
        f"Command: {command}, after "
        "`phasecure reproduce --config=<draw>` for each draw (its datasets and its sweep's selection).",
        "",
        f"Per dataset draw and task, {args.draws} label draws (seeds {args.seed} to {args.seed + args.draws - 1}) of "
        "k labelled episodes, half clean and half defective (the ground truth plays the labeller); AUROC on the "
        "episodes not labelled. `labels:*`: the metrics `phasecure select` chose from the labels; "
        "`sweep:phase_gated`: that draw's own sweep (trained and rolled out in simulation); `sweep_free:*`: the "
        "label-free choice. `count` is dataset draws x label draws. The closed-loop `labels` condition of the "
        "replication is `labels:phase_gated` with k = 8 and label seed 0.",
        "",
        "| k | task | ranking | mean AUROC | min | max | count |",
        "|---|---|---|---|---|---|---|",
    ]
    text += [
        f"| {r.k} | {r.task} | {r.ranking} | {r.mean:.3f} | {r.min:.3f} | {r.max:.3f} | {r.count} |"
        for r in summary.itertuples()
    ]
    text += ["", "Mean AUROC per dataset draw:", "", "| k | task | ranking | " + " | ".join(per_draw.columns) + " |"]
    text.append("|---|---|---|" + "---|" * len(per_draw.columns))
    for idx, r in per_draw.iterrows():
        text.append("| " + " | ".join(map(str, idx)) + " | " + " | ".join(f"{v:.3f}" for v in r) + " |")
    atomic_write_text(out / "README.md", "\n".join(text) + "\n")
    print("\n".join(text))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--datasets", help="folder with one contaminated dataset per task")
    parser.add_argument("--configs", help="experiment configs, comma-separated: every draw's datasets and sweep")
    parser.add_argument("--k", default="4,8", help="with --configs: labelled episodes, comma-separated")
    parser.add_argument("--results_dir", default="results", help="with --configs: where the sweeps' selections are")
    parser.add_argument("--tasks", nargs="*", default=["libero_object_0", "libero_spatial_0", "libero_goal_8"])
    parser.add_argument("--selections", default="results/paper/selection", help="the sweep's selection files")
    parser.add_argument("--output", default="results/label_selection")
    parser.add_argument("--draws", type=int, default=5)
    parser.add_argument("--good", type=int, default=4)
    parser.add_argument("--bad", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    args.argv = argv if argv is not None else sys.argv[1:]
    if args.configs:
        return run_configs(args)
    if not args.datasets:
        parser.error("give --datasets (one dataset folder) or --configs (the replication's draws)")
    rows = []
    for task in args.tasks:
        root = Path(args.datasets) / task
        if not (root / "meta" / "info.json").is_file():
            print(f"skip {task}: no dataset at {root}", file=sys.stderr)
            continue
        sel_path = Path(args.selections) / f"{task}.json"
        sweep = Selection.load(sel_path) if sel_path.is_file() else None
        rows += run_task(root, sweep, args.draws, args.good, args.bad, args.seed)
    frame = pd.DataFrame(rows)
    out = Path(args.output)
    atomic_write_frame(frame, out / "draws.csv")
    summary = summarise(frame)
    atomic_write_frame(summary, out / "summary.csv")
    command = command_on_machine("lerobot_phasecure.experiments.label_draws", argv)
    text = [
        "# Metrics chosen from a few labelled episodes: detection on the rest",
        "",
        f"{args.draws} draws of {args.good} clean + {args.bad} defective labelled episodes per task (ground truth "
        "plays the labeller); AUROC of each ranking at putting clean above defective episodes, on the "
        "episodes not labelled. `labels:*` use the metrics `phasecure select` chose from the draw; "
        "`sweep:phase_gated` the sweep's selection (train and roll out in simulation, `results/paper/selection`); "
        "`sweep_free:*` the label-free choice (`choose_metrics`). The sweep and sweep-free selections do not "
        "depend on the draw; their range comes from which episodes are left unlabelled.",
        "",
        f"Command: {command}; the datasets "
        "are those of `phasecure reproduce --config=paper` (`phasecure generate --output_dir=DIR "
        "--action_noise=0.3 --seed=0`: 80 episodes, 64 with early release).",
        "",
        "| task | ranking | mean AUROC | min | max | draws |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        text.append(f"| {r.task} | {r.ranking} | {r.mean:.3f} | {r.min:.3f} | {r.max:.3f} | {r.draws} |")
    chosen = frame[frame.ranking == "labels:phase_gated"][["task", "draw", "metrics", "directions"]]
    text += [
        "",
        "Metrics chosen per draw (phase-gated):",
        "",
        "| task | draw | metrics | flipped |",
        "|---|---|---|---|",
    ]
    text += [f"| {r.task} | {r.draw} | {r.metrics} | {r.directions} |" for r in chosen.itertuples()]
    atomic_write_text(out / "README.md", "\n".join(text) + "\n")
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
