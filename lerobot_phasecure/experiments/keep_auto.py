"""What `keep_fraction="auto"` keeps on the experiment's datasets, against the fixed keep and
the clean set (ground truth, evaluation only). No training, no rollouts: the closed-loop
comparison with the oracle is a separate experiment.

    python -m lerobot_phasecure.experiments.keep_auto --datasets=DIR --output=results/keep_auto
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from lerobot_phasecure import curate, load_episodes
from lerobot_phasecure.engine.diagnostics import load_ground_truth
from lerobot_phasecure.engine.io import atomic_write_frame, atomic_write_text
from lerobot_phasecure.engine.metric_choice import choose_metrics
from lerobot_phasecure.experiments.tables import command_on_machine

TASKS = ("libero_object_0", "libero_spatial_0", "libero_goal_8")


def rows_for(root: Path, sweep: dict | None, fixed_keep: int) -> list[dict]:
    batch = load_episodes(root)
    truth = load_ground_truth(root)
    clean = set(truth.index[~truth["defective"].astype(bool)].tolist())
    rankings = {
        "uniform:gripper_timing": {"strategy": "uniform", "metric": "gripper_timing"},
        "sweep_free": {"strategy": "phase_gated", "phase_metrics": choose_metrics(batch)["phase_metrics"]},
    }
    if sweep is not None:
        rankings["phase_gated (sweep)"] = {"strategy": "phase_gated", "phase_metrics": sweep}
    rows = []
    for name, spec in rankings.items():
        auto = curate(batch, keep_fraction="auto", **spec)
        fixed = curate(batch, keep=fixed_keep, **spec)
        rule = auto.settings["keep_rule"]
        rows.append(
            {
                "task": root.name,
                "ranking": name,
                "clean": len(clean),
                "auto_kept": len(auto.kept_episodes),
                "auto_clean_kept": len(clean & set(auto.kept_episodes)),
                "auto_separated": rule["separated"],
                "bic_one": rule["bic_one"],
                "bic_two": rule["bic_two"],
                "fixed_kept": len(fixed.kept_episodes),
                "fixed_clean_kept": len(clean & set(fixed.kept_episodes)),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--datasets", required=True, help="folder with one contaminated dataset per task")
    parser.add_argument("--selections", default="results/paper/selection", help="the sweep's selection files")
    parser.add_argument("--output", default="results/keep_auto")
    parser.add_argument("--fixed_keep", type=int, default=60)
    args = parser.parse_args(argv)
    rows = []
    for task in TASKS:
        root = Path(args.datasets) / task
        if not (root / "meta" / "info.json").is_file():
            print(f"skip {task}: no dataset at {root}", file=sys.stderr)
            continue
        path = Path(args.selections) / f"{task}.json"
        sweep = json.loads(path.read_text())["phase_metrics"] if path.is_file() else None
        rows += rows_for(root, sweep, args.fixed_keep)
    frame = pd.DataFrame(rows)
    out = Path(args.output)
    atomic_write_frame(frame, out / "detection.csv")
    command = command_on_machine("lerobot_phasecure.experiments.keep_auto", argv)
    lines = [
        "# `keep_fraction=auto` on the paper's datasets: what it keeps (no training)",
        "",
        f"Command: {command}; the datasets of "
        "`phasecure reproduce --config=paper` (80 episodes, 16 clean, 64 with early release). `auto`: the cut "
        f"from the scores alone; `fixed`: the paper's {args.fixed_keep}. Clean counts from the ground truth.",
        "",
        "| task | ranking | auto kept | of them clean | two groups (BIC one / two) | fixed kept | of them clean |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in frame.itertuples():
        bic = f"{'yes' if r.auto_separated else 'no'} ({r.bic_one:.1f} / {r.bic_two:.1f})"
        lines.append(
            f"| {r.task} | {r.ranking} | {r.auto_kept} | {r.auto_clean_kept} of {r.clean} | {bic} | "
            f"{r.fixed_kept} | {r.fixed_clean_kept} of {r.clean} |"
        )
    atomic_write_text(out / "README.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
