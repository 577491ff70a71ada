"""The replication: one experiment per dataset draw (`replication_draw<N>`: the paper's
protocol on dataset seed N, each draw with its own sweep), pooled with a hierarchical
bootstrap.

A paired comparison A - B is, per task, the mean over dataset draws of the mean over
training seeds of A's success minus B's on the same draw and seed. Its interval resamples
draws, then seeds within each resampled draw (`hierarchical_bootstrap`); pooled over tasks,
each task is a stratum (the tasks are not resampled, they are the tasks asked about) and the
pooled difference is the mean of the task differences. The variance components (between
draws, between seeds within a draw) give the half-width the run reached and how many
draws would bring it to a target (`draws_needed`).

    python -m lerobot_phasecure.experiments.replication \\
        --draws=replication_draw0,replication_draw1,replication_draw2 --output=results/replication
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_phasecure.engine.io import atomic_write_frame, atomic_write_text
from lerobot_phasecure.experiments.cells import describe_stack
from lerobot_phasecure.experiments.config import ExperimentConfig, load_experiment
from lerobot_phasecure.experiments.runner import finished_cells
from lerobot_phasecure.experiments.tables import (
    SWEEP_CHOSEN,
    candidates_frame,
    command_on_machine,
    md_table,
    results_frame,
    swept_global,
)

# The comparisons of the replication, A - B. The first two are the paper's headline (phase-
# gated against the same metric applied uniformly, and against a global metric chosen the
# way phase-gated's metrics are, on the sweep seed).
PAIRS = (
    ("phase_gated", "uniform"),
    ("phase_gated", "global_swept"),
    ("phase_gated", "global"),
    ("uniform", "global_swept"),
    ("phase_gated_threshold", "uniform"),
    ("phase_gated_threshold", "phase_gated"),
    ("sweep_free", "uniform"),
    ("sweep_free", "phase_gated"),
    ("labels", "phase_gated"),
    ("labels", "sweep_free"),
    ("labels", "uniform"),
    ("phase_gated", "contaminated"),
    ("uniform", "contaminated"),
    ("oracle", "contaminated"),
)
HEADLINE = (("phase_gated", "uniform"), ("phase_gated", "global_swept"))
TARGET_HALF_WIDTH = 8.0  # points, the target for the pooled headline comparisons
Z95 = 1.959964


def draw_runs(cfg: ExperimentConfig, results_dir: str | Path = "results") -> tuple[pd.DataFrame, list[str]]:
    """One draw's finished runs (success in points per task, condition, seed), with each
    task's swept global (`global_swept`) where every candidate ran on the sweep seed; and
    the stacks its cells ran on."""
    done, _, stacks = finished_cells(cfg, results_dir)
    if not done:
        return pd.DataFrame(columns=["task", "condition", "seed", "success"]), []
    runs = results_frame(done)
    runs = pd.concat([runs, swept_global(runs, candidates_frame(runs, cfg))], ignore_index=True)
    return runs, [describe_stack(json.loads(s)) for s in stacks]


def paired_diffs(runs: pd.DataFrame, a: str, b: str) -> dict[str, dict[str, np.ndarray]]:
    """{task: {draw: A - B per seed both ran}} from runs with a `draw` column."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for (task, draw), sub in runs.groupby(["task", "draw"], sort=False):
        left = sub[sub.condition == a].set_index("seed")["success"]
        right = sub[sub.condition == b].set_index("seed")["success"]
        seeds = sorted(set(left.index) & set(right.index))
        if seeds:
            out.setdefault(task, {})[draw] = left.loc[seeds].to_numpy(float) - right.loc[seeds].to_numpy(float)
    return out


def point_estimate(by_draw: dict[str, np.ndarray]) -> float:
    """The mean over draws of the mean over seeds (every draw weighs the same)."""
    return float(np.mean([d.mean() for d in by_draw.values()]))


def bootstrap_task(by_draw: dict[str, np.ndarray], rng: np.random.Generator, n: int) -> np.ndarray:
    """`n` hierarchical bootstrap replicates of `point_estimate`: resample the draws with
    replacement, then the seeds within each resampled draw."""
    draws = list(by_draw.values())
    which = rng.integers(0, len(draws), size=(n, len(draws)))
    total = np.zeros(n)
    for k in range(len(draws)):
        # Slot k of every replicate: a fresh seed resample of each draw, of which the slot
        # takes the draw it picked (a draw picked twice gets two independent resamples).
        fresh = np.stack([d[rng.integers(0, d.size, size=(n, d.size))].mean(axis=1) for d in draws], axis=1)
        total += fresh[np.arange(n), which[:, k]]
    return total / len(draws)


def hierarchical_bootstrap(
    diffs: dict[str, dict[str, np.ndarray]], *, n: int = 10_000, seed: int = 0, level: float = 0.95
) -> dict[str, tuple[float, float, float]]:
    """{task or "pooled": (estimate, low, high)}: per task the draws-then-seeds bootstrap;
    pooled, the mean of the tasks' estimates, its replicates the mean of the tasks'
    replicates (tasks are strata, each resampled on its own)."""
    rng = np.random.default_rng(seed)
    q = [(1 - level) / 2, 1 - (1 - level) / 2]
    out, reps = {}, []
    for task, by_draw in diffs.items():
        r = bootstrap_task(by_draw, rng, n)
        reps.append(r)
        lo, hi = np.quantile(r, q)
        out[task] = (point_estimate(by_draw), float(lo), float(hi))
    if len(diffs) > 1:
        pooled = np.mean(reps, axis=0)
        lo, hi = np.quantile(pooled, q)
        out["pooled"] = (float(np.mean([out[t][0] for t in diffs])), float(lo), float(hi))
    return out


def variance_components(by_draw: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """(between-draw variance, within-draw seed variance, seeds per draw) of one task's
    differences, by the one-way random-effects moments: the seed variance pooled within
    draws, the draw variance the variance of the draw means less the seeds' share of it
    (at least 0; nan with a single draw or with no draw of two seeds)."""
    draws = list(by_draw.values())
    # The mean of draw means carries seed variance s2_seed * mean(1 / n_i): the harmonic
    # mean of the seed counts is the "seeds per draw" that makes s2_seed / seeds that share.
    seeds = len(draws) / sum(1.0 / d.size for d in draws)
    within = [d.var(ddof=1) * (d.size - 1) for d in draws if d.size > 1]
    dof = sum(d.size - 1 for d in draws if d.size > 1)
    s2_seed = float(sum(within) / dof) if dof else float("nan")
    if len(draws) < 2 or math.isnan(s2_seed):
        return float("nan"), s2_seed, seeds
    s2_means = float(np.var([d.mean() for d in draws], ddof=1))
    return max(0.0, s2_means - s2_seed / seeds), s2_seed, seeds


def projected_half_width(components: list[tuple[float, float, float]], draws: int) -> float:
    """The 95% half-width of the pooled (mean over tasks) difference with `draws` draws per
    task: 1.96 sqrt(sum_t (s2_draw_t + s2_seed_t / S_t) / draws) / T."""
    total = sum(s2d + s2s / s for s2d, s2s, s in components)
    return Z95 * math.sqrt(total / draws) / len(components)


def draws_needed(components: list[tuple[float, float, float]], target: float = TARGET_HALF_WIDTH) -> int:
    """The fewest draws per task whose projected pooled half-width is at most `target`."""
    total = sum(s2d + s2s / s for s2d, s2s, s in components)
    return max(1, math.ceil((Z95 / (len(components) * target)) ** 2 * total))


def paired_table(runs: pd.DataFrame, pairs=PAIRS, *, n: int = 10_000) -> pd.DataFrame:
    """Per pair, task and pooled: the estimate, its hierarchical interval, the difference on
    each draw, wins / ties / losses over the (draw, seed) differences, the variance
    components and the power they project. A pooled row's `draws` is the fewest any task
    has; its `differences` counts every (task, draw, seed) difference."""
    rows = []
    for a, b in pairs:
        diffs = paired_diffs(runs, a, b)
        if not diffs:
            continue
        est = hierarchical_bootstrap(diffs, n=n)
        comps = {t: variance_components(d) for t, d in diffs.items()}
        for task, (mean, lo, hi) in est.items():
            by_task = diffs if task == "pooled" else {task: diffs[task]}
            flat = np.concatenate([d for t in by_task.values() for d in t.values()])
            chosen = list(comps.values()) if task == "pooled" else [comps[task]]
            known = all(not math.isnan(c[0]) for c in chosen)
            draws = min(len(t) for t in by_task.values())
            names = list(dict.fromkeys(d for t in by_task.values() for d in t))
            per_draw = {d: np.mean([t[d].mean() for t in by_task.values() if d in t]) for d in names}
            half, projected = (hi - lo) / 2, projected_half_width(chosen, draws) if known else float("nan")
            rows.append(
                {
                    "a": a,
                    "b": b,
                    "task": task,
                    "draws": draws,
                    "differences": int(flat.size),
                    "mean_a_minus_b": round(mean, 1),
                    "ci_low": round(lo, 1),
                    "ci_high": round(hi, 1),
                    "half_width": round(half, 1),
                    "per_draw": "; ".join(f"{d}: {v:+.1f}" for d, v in per_draw.items()),
                    "wins": int((flat > 0).sum()),
                    "ties": int((flat == 0).sum()),
                    "losses": int((flat < 0).sum()),
                    "s_draw": round(math.sqrt(chosen[0][0]), 1) if len(chosen) == 1 and known else float("nan"),
                    "s_seed": round(math.sqrt(chosen[0][1]), 1) if len(chosen) == 1 else float("nan"),
                    "projected_half_width": round(projected, 1),
                    # The draws per task for the target, from the wider of the two half-widths
                    # (a half-width shrinks as one over the square root of the draws).
                    "draws_for_8": (
                        max(draws_needed(chosen), math.ceil(draws * (max(half, projected) / TARGET_HALF_WIDTH) ** 2))
                        if known
                        else None
                    ),
                }
            )
    return pd.DataFrame(rows)


def held_out_table(runs: pd.DataFrame, sweep_seeds: dict[str, int], *, n: int = 10_000) -> pd.DataFrame:
    """`paired_table` without each draw's sweep seed, for the pairs with a condition chosen
    on it (the per-phase sweep's, or the swept global's choice): that seed both chose and
    evaluated the choice, so the comparison on it is optimistic for the chosen condition."""
    pairs = [p for p in PAIRS if SWEEP_CHOSEN & set(p)]
    keep = runs["seed"] != runs["draw"].map(sweep_seeds)
    return paired_table(runs[keep], pairs, n=n)


def success_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean success over seeds per (condition, task, draw)."""
    grouped = runs.groupby(["condition", "task", "draw"], sort=False)["success"]
    out = grouped.agg(["mean", "count"]).reset_index()
    out["mean"] = out["mean"].round(1)
    return out.rename(columns={"count": "seeds"})


def verdict(paired: pd.DataFrame, held_out: pd.DataFrame | None = None) -> list[str]:
    """One sentence per headline comparison, read off the pooled row (and the same without
    the sweep seed). The power is judged by the wider of the bootstrap half-width and the
    one the variance components project (with few draws the bootstrap over draws is too
    narrow); with one draw per task the between-draw variance is unknown and the interval
    holds seed noise only."""
    lines = []
    for a, b in HEADLINE:
        for frame, where in ((paired, "all seeds"), (held_out, "without the sweep seed")):
            if frame is None or not len(frame):
                continue
            row = frame[(frame.a == a) & (frame.b == b) & (frame.task == "pooled")]
            if not len(row):
                continue
            r = row.iloc[0]
            if r.ci_high < 0:
                word = f"{a} is worse than {b}"
            elif r.ci_low > 0:
                word = f"{a} is better than {b}"
            else:
                word = f"{a} and {b} are not told apart"
            head = (
                f"- {a} - {b} ({where}), pooled over {r.draws} draw(s) per task: {r.mean_a_minus_b:+.1f} points "
                f"(95% hierarchical interval {r.ci_low:+.1f} to {r.ci_high:+.1f}): {word}"
            )
            projected = r.projected_half_width
            if r.draws < 2 or projected != projected:  # NaN: no between-draw variance estimate
                lines.append(
                    f"{head}, at the seeds' noise only: with one draw per task the variance between dataset "
                    "draws is unknown, so this interval is too narrow for a claim about the method."
                )
                continue
            width = max(r.half_width, projected)
            power = "reaches" if width <= TARGET_HALF_WIDTH else "does not reach"
            lines.append(
                f"{head}. Half-width {r.half_width:.1f} by the bootstrap, {projected:.1f} projected from the "
                f"variance components: the wider {power} the target of {TARGET_HALF_WIDTH:g} points"
                + ("." if width <= TARGET_HALF_WIDTH else f"; about {int(r.draws_for_8)} draws per task would.")
            )
    return lines


def same_draw_table(results_dir: str | Path, a: str, b: str) -> pd.DataFrame:
    """The cells two experiments share by name (task, condition, seed), compared: for the
    same dataset draw run twice (e.g. the committed cells and their re-run on another
    stack), per task the cells compared, those with the same successes and the same kept
    episodes, and the ones that differ (`a -> b` successes)."""
    root_a, root_b = Path(results_dir) / a / "cells", Path(results_dir) / b / "cells"
    rows = []
    for task_dir in sorted(p for p in root_a.glob("*") if p.is_dir()):
        compared = same_success = same_kept = 0
        differ = []
        for path in sorted(task_dir.glob("*.json")):
            other = root_b / task_dir.name / path.name
            if not other.is_file():
                continue
            x, y = json.loads(path.read_text()), json.loads(other.read_text())
            compared += 1
            same_success += x["successes"] == y["successes"]
            same_kept += sorted(x["kept_episodes"]) == sorted(y["kept_episodes"])
            if x["successes"] != y["successes"]:
                differ.append(f"{path.stem}: {x['successes']} -> {y['successes']}")
        if compared:
            rows.append(
                {
                    "task": task_dir.name,
                    "cells_compared": compared,
                    "same_successes": same_success,
                    "same_kept_episodes": same_kept,
                    "differing": "; ".join(differ),
                }
            )
    return pd.DataFrame(rows, columns=["task", "cells_compared", "same_successes", "same_kept_episodes", "differing"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draws", required=True, help="comma-separated experiment configs, one per dataset draw")
    parser.add_argument("--results_dir", default="results")
    parser.add_argument("--output", default="results/replication")
    parser.add_argument("--bootstrap", type=int, default=10_000)
    parser.add_argument(
        "--same_draw",
        help="A:B, two experiments of one dataset draw (e.g. paper:replication_draw0): compare the cells they share",
    )
    args = parser.parse_args(argv)
    frames, about, sweep_seeds = [], [], {}
    for name in args.draws.split(","):
        cfg = load_experiment(name)
        sweep_seeds[cfg.name] = cfg.sweep_seed
        runs, stacks = draw_runs(cfg, args.results_dir)
        cells = runs[~runs.condition.isin(["sweep", "global_swept"])] if len(runs) else runs
        per_task = cells.groupby("task").size().to_dict() if len(runs) else {}
        about.append(
            {
                "draw": cfg.name,
                "dataset_seed": cfg.dataset_seed,
                "cells": int(len(runs[runs.condition != "global_swept"])) if len(runs) else 0,
                "condition_cells_per_task": json.dumps(per_task),
                "stack": "; ".join(stacks),
            }
        )
        if len(runs):
            frames.append(runs.assign(draw=cfg.name))
    if not frames:
        print("No finished cells in any draw.", file=sys.stderr)
        return 1
    runs = pd.concat(frames, ignore_index=True)
    runs = runs[runs.condition != "sweep"]
    paired = paired_table(runs, n=args.bootstrap)
    held_out = held_out_table(runs, sweep_seeds, n=args.bootstrap)
    tasks = runs["task"].nunique()
    success = success_table(runs)
    out = Path(args.output)
    atomic_write_frame(paired, out / "paired.csv")
    atomic_write_frame(held_out, out / "paired_held_out.csv")
    atomic_write_frame(success, out / "success.csv")
    atomic_write_frame(pd.DataFrame(about), out / "draws.csv")
    same_draw = []
    if args.same_draw:
        a, b = args.same_draw.split(":")
        compared = same_draw_table(args.results_dir, a, b)
        atomic_write_frame(compared, out / "same_draw.csv")
        same_draw = [
            f"## One draw, two runs: `{a}` against `{b}`",
            "",
            "The cells both hold (same task, condition and seed), compared: the number of successes and the kept "
            "episodes.",
            "",
            md_table(compared).rstrip("\n"),
            "",
        ]
    command = command_on_machine("lerobot_phasecure.experiments.replication", argv)
    text = [
        "# Replication: independent dataset draws, pooled with a hierarchical bootstrap",
        "",
        f"Command: {command}, after "
        "`phasecure reproduce --config=<draw>` for each draw (the cells are under `results/<draw>/`).",
        "",
        "Each draw is the paper's protocol (80 episodes, 64 with early release, keep 60, five training seeds, "
        "30 rollouts) on its own dataset seed, with its own sweep. A - B per task is the mean over draws of the "
        "mean over seeds of the paired difference; its 95% interval resamples draws, then seeds within each "
        f"draw ({args.bootstrap} replicates). Pooled: the mean of the {tasks} task differences, each task "
        "resampled on its own (tasks are strata, not a sample); a pooled row's `draws` is the fewest any task "
        "has, its `differences` counts every (task, draw, seed) difference. `per_draw`: the difference on each "
        "draw (pooled: the mean over the tasks that have it). `s_draw`, `s_seed`: the between-draw and "
        "within-draw standard deviations of the difference (random-effects moments; s_draw needs two draws or "
        "more); `projected_half_width`: the normal half-width they imply with this many draws; `draws_for_8`: "
        "the draws per task that would bring the wider of the two half-widths to "
        f"{TARGET_HALF_WIDTH:g} points. With few draws the percentile bootstrap over draws is too narrow (two "
        "draws give it one degree of freedom); the projected half-width is the better guide to the power "
        "reached. `global_swept`: per draw and task, the candidate global metric with the best success on the "
        "sweep seed; `labels`: phase-gated with the metrics `phasecure select` chose from 4 clean and 4 "
        "defective labelled episodes.",
        "",
        "## Draws",
        "",
        md_table(pd.DataFrame(about)).rstrip("\n"),
        "",
        *same_draw,
        "## Verdict on the paper's headline",
        "",
        *verdict(paired, held_out),
        "",
        "## Paired differences (points), A - B",
        "",
        md_table(paired).rstrip("\n"),
        "",
        "## Without the sweep seed",
        "",
        "The pairs with a condition chosen on the sweep seed (phase-gated's metrics, the swept global's metric), "
        "over the other seeds of each draw.",
        "",
        md_table(held_out).rstrip("\n"),
        "",
        "## Success (%) per draw, mean over seeds",
        "",
        md_table(
            success.pivot_table(index=["condition", "task"], columns="draw", values="mean", sort=False)
            .round(1)
            .reset_index()
        ).rstrip("\n"),  # fmt: skip
        "",
    ]
    atomic_write_text(out / "README.md", "\n".join(text))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
