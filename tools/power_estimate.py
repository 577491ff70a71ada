"""How many independent dataset draws the replication needs: the 95% half-width of the pooled
paired differences (phase-gated minus uniform, phase-gated minus the swept global) as a
function of the number of dataset draws per task, estimated from the committed cells.

With D draws per task, S training seeds per draw and T tasks, a hierarchical bootstrap
(draws within each task, then seeds within a draw) has, for the pooled mean difference,
    Var = sigma2_draw / (T D) + sigma2_seed / (T D S).
sigma2_seed is estimated from the seed-to-seed spread within each task (pooled over the
tasks); sigma2_draw cannot be estimated from one draw per task, so the spread of the task
means (minus its seed part) stands in for it: an upper bound if draws of one task differ
less than tasks do, which is the open question the replication answers.

    python tools/power_estimate.py --results results/paper --out results/replication/power.md
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
from pathlib import Path

import pandas as pd


def successes(cells: Path) -> pd.DataFrame:
    rows = []
    for path in sorted(cells.glob("*/*.json")):
        r = json.loads(path.read_text())
        if r["condition"] == "sweep":
            continue
        rows.append(
            {"task": r["task"], "condition": r["condition"], "seed": r["seed"], "success": 100 * r["success_rate"]}
        )
    return pd.DataFrame(rows)


def swept_global(results: Path) -> dict[str, str]:
    cand = pd.read_csv(results / "global_candidates.csv")
    return {r.task: f"global:{r.metric}" for r in cand[cand["chosen_on_sweep_seed"]].itertuples()}


def differences(runs: pd.DataFrame, a: str, b: dict[str, str] | str) -> pd.DataFrame:
    out = []
    for task, group in runs.groupby("task", sort=False):
        other = b[task] if isinstance(b, dict) else b
        x = group[group.condition == a].set_index("seed")["success"]
        y = group[group.condition == other].set_index("seed")["success"]
        for seed in sorted(set(x.index) & set(y.index)):
            out.append({"task": task, "seed": seed, "diff": x[seed] - y[seed]})
    return pd.DataFrame(out)


def components(diff: pd.DataFrame) -> tuple[float, float, int, int]:
    by_task = diff.groupby("task")["diff"]
    seeds = int(by_task.size().min())
    sigma2_seed = float(by_task.var(ddof=1).mean())
    between = float(by_task.mean().var(ddof=1))
    sigma2_draw = max(0.0, between - sigma2_seed / seeds)
    return sigma2_draw, sigma2_seed, int(by_task.ngroups), seeds


def half_width(sigma2_draw: float, sigma2_seed: float, tasks: int, draws: int, seeds: int) -> float:
    return 1.96 * math.sqrt(sigma2_draw / (tasks * draws) + sigma2_seed / (tasks * draws * seeds))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", default="results/paper")
    parser.add_argument("--out", default="results/replication/power.md")
    parser.add_argument("--target", type=float, default=8.0, help="95%% half-width wanted, in points")
    parser.add_argument("--cell_cpu_s", type=float, default=None, help="measured CPU seconds per cell")
    args = parser.parse_args(argv)
    results = Path(args.results)
    runs = successes(results / "cells")
    comparisons = {
        "phase_gated - uniform": differences(runs, "phase_gated", "uniform"),
        "phase_gated - swept global": differences(runs, "phase_gated", swept_global(results)),
    }
    command = "python tools/power_estimate.py " + " ".join(sys.argv[1:] if argv is None else argv)
    lines = [
        "# Replication power: dataset draws needed for a 95% half-width of "
        f"{args.target:g} points (estimated from the committed cells)",
        "",
        f"Command: `{command}` on {platform.machine()} Linux, {os.cpu_count()} CPU cores. Inputs: the cells of "
        f"`{results}` (one dataset draw per task, 5 training seeds, 30 rollouts each). Model: "
        "Var(pooled mean) = s2_draw/(T D) + s2_seed/(T D S); s2_seed from the seed spread within each task, "
        "s2_draw stood in for by the spread of the task means (see the module docstring: an assumption, to be "
        "replaced by the replication's own estimate).",
        "",
        "| comparison | pooled mean now | s_seed | s_draw (proxy) | half-width, D=1 | D=3 | D=5 | draws for "
        f"<= {args.target:g} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, diff in comparisons.items():
        s2d, s2s, tasks, seeds = components(diff)
        need = next((d for d in range(1, 200) if half_width(s2d, s2s, tasks, d, seeds) <= args.target), None)
        hw = [half_width(s2d, s2s, tasks, d, seeds) for d in (1, 3, 5)]
        lines.append(
            f"| {name} | {diff['diff'].mean():+.1f} | {math.sqrt(s2s):.1f} | {math.sqrt(s2d):.1f} | "
            f"{hw[0]:.1f} | {hw[1]:.1f} | {hw[2]:.1f} | {need if need else '>200'} |"
        )
    if args.cell_cpu_s:
        per_draw = 3 * (24 + 7 * 5 + 6 * 5)  # per task: sweep, seven conditions, six global candidates
        lines += [
            "",
            f"Cost: one draw of the three tasks is about {per_draw} trained cells (the sweep's 24, seven "
            "conditions and the six global candidates at 5 seeds; fewer where cells reuse one another) plus its "
            f"datasets; at the measured {args.cell_cpu_s:.0f} CPU s per cell that is about "
            f"{per_draw * args.cell_cpu_s / 3600:.1f} worker-hours per draw.",
        ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
