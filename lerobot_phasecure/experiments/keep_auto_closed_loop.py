"""The auto keep rule in closed loop: policies trained on what `keep_fraction="auto"` keeps,
against the same rankings cut at the fixed keep and against the oracle (the clean set).

For each experiment configuration (the paper's early release, the distributed defect), task,
ranking (uniform gripper timing, the sweep-free choice, phase-gated with the sweep's
committed selection) and training seed, the auto cut is computed from the scores alone; a
cut whose kept set, seed and settings are those of a committed cell (the oracle's when auto
keeps exactly the clean set, the contaminated one when it keeps everything, the fixed cut's
when they agree) takes that cell's result, any other is trained and rolled out here like a
paper cell (`run_cell`). The fixed cut and the oracle are the committed cells.

`--levels` adds early-release datasets with other contamination (0%, 20%, 50% defective,
same generator and seed): uniform gripper timing at the fixed keep against auto, both run
here, to show what auto costs when there is little to remove.

Every cell is written under `--output` as it finishes; a killed run resumes.

    python -m lerobot_phasecure.experiments.keep_auto_closed_loop --configs=paper,distributed \\
        --output=results/keep_auto/closed_loop --workers=2 [--levels=0,20,50]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_phasecure.engine.episodes import load_episodes
from lerobot_phasecure.engine.io import atomic_write_frame, atomic_write_text
from lerobot_phasecure.experiments.cells import Cell, cell_key, cell_payload, curated_set, dataset_dir, run_cell
from lerobot_phasecure.experiments.config import ExperimentConfig, load_experiment
from lerobot_phasecure.experiments.runner import ensure_datasets, finished_by_training
from lerobot_phasecure.experiments.tables import bootstrap_ci, command_on_machine

RANKINGS = ("uniform", "sweep_free", "phase_gated")


def work_key(payload: dict, kept: list[int]) -> str:
    """What a cell trains and evaluates (dataset, kept episodes, training and evaluation
    settings), whatever chose the episodes and on whichever stack: `benchmarks/bench_cells.py`
    checks that committed cells re-run identically on the current stack."""
    fields = {k: payload[k] for k in ("version", "task_config", "dataset", "training", "evaluation")}
    return cell_key({**fields, "kept": sorted(int(e) for e in kept)})


def committed_index(cells_dir: Path) -> dict[str, dict]:
    """The committed cells under `cells_dir`, by `work_key` (the runner's walker, keyed by
    what is trained whatever the stack)."""
    return finished_by_training(cells_dir.parent, key=work_key)


def level_config(cfg: ExperimentConfig, percent: int) -> ExperimentConfig:
    """`cfg` with `percent`% of its episodes defective (its own dataset folder)."""
    clean = cfg.num_episodes - round(cfg.num_episodes * percent / 100)
    return dataclasses.replace(cfg, name=f"{cfg.name}_c{percent}", num_clean=clean)


def _run(job: tuple[dict, str, str]) -> dict:
    import torch  # in the worker only: the driver plans and tabulates without torch

    payload, work_dir, out_path = job
    torch.set_num_threads(1)
    result = run_cell(payload, work_dir)
    atomic_write_text(Path(out_path), json.dumps(result, indent=1) + "\n")
    return result


def plan(
    cfg: ExperimentConfig, results: Path, out: Path, work: Path, rankings, keeps, use_committed: bool
) -> tuple[list, list]:
    """Rows (one per task, ranking, keep and seed) and the cells still to run."""
    index = committed_index(results / cfg.name / "cells") if use_committed else {}
    rows, jobs = [], []
    for task in cfg.tasks:
        root = dataset_dir(cfg) / task
        batch = load_episodes(root)
        path = results / cfg.name / "selection" / f"{task}.json"
        selection = json.loads(path.read_text()) if path.is_file() else None
        for ranking in rankings:
            for keep in keeps:
                for seed in cfg.seeds:
                    payload = cell_payload(Cell(task, ranking, seed), cfg, selection)
                    payload["keep"] = keep
                    curated = curated_set(payload, batch)
                    kept = curated["kept_episodes"]
                    twin = index.get(work_key(payload, kept))
                    target = out / "cells" / cfg.name / task / f"{ranking}__keep-{keep}__s{seed}.json"
                    row = {
                        "config": cfg.name, "task": task, "ranking": ranking, "keep": str(keep), "seed": seed,
                        "num_kept": len(kept), "defective_kept": curated["defective_kept"],
                        "clean": cfg.num_clean, "path": str(target),
                        "same_work_as": None if twin is None else twin["condition"],
                    }  # fmt: skip
                    if twin is not None:
                        row["successes"], row["rollouts"] = twin["successes"], twin["rollouts"]
                    elif target.is_file():
                        done = json.loads(target.read_text())
                        row["successes"], row["rollouts"] = done["successes"], done["rollouts"]
                    else:
                        jobs.append((payload, str(work), str(target)))
                    rows.append(row)
    return rows, jobs


def oracle_rates(cfg: ExperimentConfig, results: Path) -> dict[tuple[str, int], float]:
    out = {}
    for task in cfg.tasks:
        for seed in cfg.seeds:
            path = results / cfg.name / "cells" / task / f"oracle__s{seed}.json"
            if path.is_file():
                out[task, seed] = json.loads(path.read_text())["success_rate"]
    return out


def _paired(frame: pd.DataFrame) -> tuple[float, float, float, int, int, int]:
    """Mean of auto minus fixed (points) over matched task-seed pairs, its bootstrap
    interval, and wins / ties / losses of auto."""
    diff = 100 * (frame["auto"] - frame["fixed"]).to_numpy()
    lo, hi = bootstrap_ci(diff)
    return float(diff.mean()), lo, hi, int((diff > 0).sum()), int((diff == 0).sum()), int((diff < 0).sum())


def summarise(rows: pd.DataFrame, oracle: dict, fixed_keep: int) -> pd.DataFrame:
    rows = rows.assign(rate=rows["successes"] / rows["rollouts"])
    wide = rows.pivot_table(index=["config", "task", "ranking", "seed"], columns="keep", values="rate").reset_index()
    wide = wide.rename(columns={str(fixed_keep): "fixed"})
    out = []
    for (config, ranking), group in wide.groupby(["config", "ranking"], sort=False):
        for task, sub in [*group.groupby("task", sort=False), ("pooled", group)]:
            mean, lo, hi, win, tie, loss = _paired(sub)
            orc = [oracle.get((t, s)) for t, s in zip(sub["task"], sub["seed"], strict=True)]
            orc_mean = float(np.mean(orc)) if orc and None not in orc else float("nan")
            auto_rows = rows[(rows["keep"] == "auto") & (rows["ranking"] == ranking) & (rows["config"] == config)]
            if task != "pooled":
                auto_rows = auto_rows[auto_rows["task"] == task]
            auto_kept = sorted(set(auto_rows["num_kept"]))
            clean_kept = sorted(set(auto_rows["num_kept"] - auto_rows["defective_kept"]))
            out.append(
                {
                    "config": config, "task": task, "ranking": ranking,
                    "fixed": 100 * sub["fixed"].mean(), "auto": 100 * sub["auto"].mean(), "oracle": 100 * orc_mean,
                    "auto_minus_fixed": mean, "ci_low": lo, "ci_high": hi, "wins": win, "ties": tie, "losses": loss,
                    "fixed_of_oracle": sub["fixed"].mean() / orc_mean if orc_mean else float("nan"),
                    "auto_of_oracle": sub["auto"].mean() / orc_mean if orc_mean else float("nan"),
                    "auto_kept": "/".join(map(str, auto_kept)),
                    "auto_clean_kept": "/".join(map(str, clean_kept)),
                    "seeds": len(sub),
                }
            )  # fmt: skip
    return pd.DataFrame(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", default="paper,distributed")
    parser.add_argument("--results", default="results", help="the committed experiments")
    parser.add_argument("--output", default="results/keep_auto/closed_loop")
    parser.add_argument("--work_dir", default="outputs/keep_auto_closed_loop", help="checkpoints")
    parser.add_argument("--levels", default="", help="contamination levels in percent, e.g. 0,20,50")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--plan_only", action="store_true", help="print what would run, run nothing")
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    results, out, work = Path(args.results), Path(args.output), Path(args.work_dir)
    configs = [load_experiment(n) for n in args.configs.split(",") if n]
    rows, jobs, oracle = [], [], {}
    for cfg in configs:
        r, j = plan(cfg, results, out, work, RANKINGS, [cfg.keep, "auto"], use_committed=True)
        rows += r
        jobs += j
        oracle.update({(cfg.name, t, s): v for (t, s), v in oracle_rates(cfg, results).items()})
    levels = [int(x) for x in args.levels.split(",") if x]
    if levels:
        base = load_experiment("paper")
        for percent in levels:
            cfg = level_config(base, percent)
            ensure_datasets(cfg, args.workers)
            r, j = plan(cfg, results, out, work, ("uniform",), [cfg.keep, "auto"], use_committed=False)
            rows += r
            jobs += j
    print(f"{len(rows)} cells, {len(jobs)} to train and roll out", flush=True)
    if args.plan_only:
        return 0
    if jobs:
        with mp.get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
            for result in pool.imap_unordered(_run, jobs):
                print(f"{result['task']} {result['condition']} s{result['seed']}: {result['successes']}/30", flush=True)
        return main(argv)  # re-plan: every row now has its result
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame.drop(columns=["path"]), out / "cells.csv")
    fixed_keep = configs[0].keep if configs else 60
    by_config = {}
    for config, group in frame.groupby("config", sort=False):
        orc = {(t, s): v for (c, t, s), v in oracle.items() if c == config}
        by_config[config] = summarise(group, orc, fixed_keep)
    summary = pd.concat(by_config.values(), ignore_index=True)
    atomic_write_frame(summary, out / "summary.csv")
    command = command_on_machine("lerobot_phasecure.experiments.keep_auto_closed_loop", argv)
    lines = [
        "# The auto keep rule in closed loop, against the fixed keep and the oracle",
        "",
        f"Command: {command}. Success in % "
        "over 30 rollouts per seed, mean over the seeds; `auto - fixed`: mean paired difference in points with a "
        "95% bootstrap interval over the task-seed pairs (10,000 draws) and wins/ties/losses of auto; `of oracle`: "
        f"success as a fraction of the oracle's (the clean set, same seeds). Fixed keep: {fixed_keep} of "
        f"{configs[0].num_episodes if configs else 80}. The `_cN` configurations are early-release datasets with N% "
        "defective episodes (no oracle run for them).",
        "",
        "| defect | task | ranking | fixed | auto | oracle | auto - fixed [95% CI] | W/T/L | fixed / oracle | "
        "auto / oracle | auto kept (clean) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary.itertuples():
        kept = f"{r.auto_kept} ({r.auto_clean_kept})" if r.auto_kept else ""
        lines.append(
            f"| {r.config} | {r.task} | {r.ranking} | {r.fixed:.1f} | {r.auto:.1f} | {r.oracle:.1f} | "
            f"{r.auto_minus_fixed:+.1f} [{r.ci_low:+.1f}, {r.ci_high:+.1f}] | {r.wins}/{r.ties}/{r.losses} | "
            f"{r.fixed_of_oracle:.2f} | {r.auto_of_oracle:.2f} | {kept} |"
        )
    reused = frame["same_work_as"].notna().sum()
    lines += [
        "",
        f"{len(frame)} cells; {reused} of them reuse a committed cell that trained exactly the same episodes with "
        "the same seeds (column `same_work_as` of `cells.csv`), the rest ran here (`cells/`).",
    ]
    atomic_write_text(out / "README.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
