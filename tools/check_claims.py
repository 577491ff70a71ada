"""Recompute, from the committed cell JSON alone, the numbers the README and REPORT rest on.

    python tools/check_claims.py [--results=results/paper]

Reads `results/<experiment>/cells/<task>/*.json` (the success counts each cell recorded) and
`results/<experiment>/config.json`; imports nothing of the package, so it checks the tables
(`paired.md`, `main.md`, `selection.md`) rather than repeating their code. Prints: the main
table; per seed, the three strategies' successes and which is best, ours and (from its Table
"perseed") the paper's; the paired differences the conclusions cite (mean, 95% percentile
bootstrap interval over the seeds with the tables' procedure: seeds in ascending order,
10,000 draws, numpy seed 0; wins / ties / losses); the sweep's selection per phase and task;
and which phases share a selected metric between two tasks, ours and the paper's (the
paper's read from its Table "transfer").
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

PHASES = ("PREGRASP", "DESCEND", "LIFT", "TRANSPORT")
# The paper's Table "transfer" (tab:transfer in ../shared/seed/phase-localized-curation.tex),
# its Tasks 1, 2, 3. These are the paper's, not ours.
PAPER_SELECTION = {
    "PREGRASP": ("isolation_forest", "isolation_forest", "smoothness"),
    "DESCEND": ("knn_distance", "knn_distance", "gripper_timing"),
    "LIFT": ("gripper_timing", "action_entropy", "gripper_timing"),
    "TRANSPORT": ("gripper_timing", "gripper_timing", "smoothness"),
}
# The paper's Table "perseed": global, uniform, phase-gated on seeds 42, 0, 7, 1, 2. The paper's.
PAPER_PER_SEED = {
    "Task 1": ((90, 93, 90, 93, 93), (90, 90, 93, 93, 90), (80, 90, 93, 77, 90)),
    "Task 2": ((90, 3, 0, 97, 100), (90, 90, 30, 100, 100), (90, 0, 100, 100, 100)),
    "Task 3": ((47, 17, 30, 33, 27), (43, 17, 30, 93, 57), (47, 10, 23, 33, 0)),
}
PAIRS = (
    ("phase_gated", "uniform"),
    ("phase_gated", "global_swept"),
    ("uniform", "global_swept"),
    ("uniform", "global"),
    ("weighted", "uniform"),
    ("weighted", "phase_gated"),
    ("sweep_free", "phase_gated"),
)


def load_cells(results: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((results / "cells").glob("*/*.json"))]


def condition_name(cell: dict) -> str:
    if cell["condition"] == "global_candidates" or (cell["condition"] == "global" and cell.get("metric")):
        return f"global:{cell['metric']}"
    return cell["condition"]


def bootstrap_ci(values: np.ndarray, draws: int = 10_000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(draws, values.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [0.025, 0.975])
    return float(lo), float(hi)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", default="results/paper")
    args = parser.parse_args()
    results = Path(args.results)
    cfg = json.loads((results / "config.json").read_text())
    tasks, seeds, candidates = cfg["tasks"], cfg["seeds"], cfg["candidates"]
    cells = load_cells(results)

    success: dict[tuple[str, str, int], float] = {}
    sweep: dict[tuple[str, str, str], float] = {}
    for c in cells:
        rate = 100.0 * c["successes"] / c["rollouts"]
        if c["condition"] == "sweep":
            sweep[(c["task"], c["phase"], c["metric"])] = rate
        else:
            success[(c["task"], condition_name(c), c["seed"])] = rate

    print("## Main table (success %, mean ± std over seeds, ddof=1)")
    for cond in ("oracle", "global", "uniform", "phase_gated", "phase_gated_threshold", "contaminated"):
        row = []
        for task in tasks:
            v = np.array([success[(task, cond, s)] for s in seeds])
            row.append(f"{v.mean():.1f} ± {v.std(ddof=1):.1f}")
        print(f"{cond:24s} " + " | ".join(row))

    print("\n## Per seed: global / uniform / phase_gated, and which is best (ties: all the tied)")
    for task in tasks:
        for seed in seeds:
            v = {c: success[(task, c, seed)] for c in ("global", "uniform", "phase_gated")}
            top = max(v.values())
            best = [c for c, x in v.items() if abs(x - top) < 1e-9]
            print(
                f"{task:16s} s{seed:<3d} " + " / ".join(f"{x:5.1f}" for x in v.values()) + f"  best: {', '.join(best)}"
            )

    print("\n## The paper's per-seed table: global / uniform / phase_gated, and which is best")
    strategies = ("global", "uniform", "phase_gated")
    for task, rows in PAPER_PER_SEED.items():
        for i, seed in enumerate((42, 0, 7, 1, 2)):
            v = dict(zip(strategies, (r[i] for r in rows)))
            best = [c for c, x in v.items() if x == max(v.values())]
            print(
                f"paper {task:10s} s{seed:<3d} "
                + " / ".join(f"{x:5d}" for x in v.values())
                + f"  best: {', '.join(best)}"
            )

    print("\n## Sweep selection (seed %d; ties to the earlier candidate)" % cfg["sweep_seed"])
    selection = {}
    for task in tasks:
        for phase in PHASES:
            best = max(candidates, key=lambda m: (sweep[(task, phase, m)], -candidates.index(m)))
            selection[(task, phase)] = best
    for phase in PHASES:
        picks = [f"{selection[(t, phase)]} ({sweep[(t, phase, selection[(t, phase)])]:.0f}%)" for t in tasks]
        print(f"{phase:10s} " + " | ".join(picks))

    print("\n## Phases whose selected metric is shared by two tasks")
    for phase in PHASES:
        ours = [
            f"{a} & {b}: {selection[(a, phase)]}"
            for a, b in itertools.combinations(tasks, 2)
            if selection[(a, phase)] == selection[(b, phase)]
        ]
        paper = [
            f"Task {i + 1} & Task {j + 1}: {PAPER_SELECTION[phase][i]}"
            for i, j in itertools.combinations(range(3), 2)
            if PAPER_SELECTION[phase][i] == PAPER_SELECTION[phase][j]
        ]
        print(f"{phase:10s} ours: {'; '.join(ours) or 'none'}  |  paper's table: {'; '.join(paper) or 'none'}")

    # The swept global: per task, the candidate global metric best on the sweep seed
    # (ties to the earlier candidate), as `paired.md` defines it.
    swept = {
        t: max(candidates, key=lambda m: (success[(t, f"global:{m}", cfg["sweep_seed"])], -candidates.index(m)))
        for t in tasks
    }
    print("\n## Swept global per task:", ", ".join(f"{t}: {m}" for t, m in swept.items()))
    for t, m in swept.items():
        for s in seeds:
            success[(t, "global_swept", s)] = success[(t, f"global:{m}", s)]

    print("\n## Paired differences a - b (points): mean [95% bootstrap interval] wins/ties/losses")
    for a, b in PAIRS:
        pooled = []
        for task in [*tasks, "all tasks"]:
            if task == "all tasks":
                d = np.array(pooled)
            else:
                d = np.array([success[(task, a, s)] - success[(task, b, s)] for s in sorted(seeds)])
                pooled.extend(d.tolist())
            lo, hi = bootstrap_ci(d)
            w, t_, l_ = int((d > 1e-9).sum()), int((np.abs(d) <= 1e-9).sum()), int((d < -1e-9).sum())
            print(f"{a} - {b:14s} {task:16s} {d.mean():+6.1f} [{lo:6.1f}, {hi:6.1f}] {w}/{t_}/{l_}")


if __name__ == "__main__":
    main()
