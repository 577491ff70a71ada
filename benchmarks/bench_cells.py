"""Paper cells re-run with the testbed's fast step and early-stopped failures, against the
committed results.

For each committed cell in a fixed list (30 by default, spread over the three tasks, the
conditions and the seeds), in worker processes with one thread each:

1. the cell as the runner runs it now (`run_cell`: curate, train, evaluate 30 rollouts with
   the fast step, failures stopped once decided): its wall time, and whether its kept
   episodes and success count equal the committed cell's (which ran robosuite's own step
   and every failure to the horizon);
2. the same checkpoint evaluated again with every rollout run to the horizon: whether any
   rollout that `FailureWatch` called decided succeeded afterwards (an outcome early
   stopping would have changed), rollout by rollout.

Each cell's figures are written to `--out` as it finishes, so a killed run resumes.

    .venv/bin/python benchmarks/bench_cells.py --workers 2 [--out outputs/bench_cells] [--limit 12]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

# (task, cell label): every condition family, every task, several seeds.
CELLS = [
    ("libero_object_0", "oracle__s0"), ("libero_object_0", "contaminated__s1"),
    ("libero_object_0", "uniform__s2"), ("libero_object_0", "global__s7"),
    ("libero_object_0", "phase_gated__s42"), ("libero_object_0", "phase_gated_threshold__s0"),
    ("libero_spatial_0", "oracle__s1"), ("libero_spatial_0", "contaminated__s2"),
    ("libero_spatial_0", "uniform__s7"), ("libero_spatial_0", "global__s42"),
    ("libero_spatial_0", "phase_gated__s0"), ("libero_spatial_0", "sweep_free__s1"),
    ("libero_goal_8", "oracle__s2"), ("libero_goal_8", "contaminated__s7"),
    ("libero_goal_8", "uniform__s42"), ("libero_goal_8", "global__s0"),
    ("libero_goal_8", "phase_gated__s1"), ("libero_goal_8", "weighted__s2"),
    ("libero_object_0", "worst_phase__s1"), ("libero_object_0", "sweep_free_global__s2"),
    ("libero_object_0", "global-knn_distance__s0"), ("libero_object_0", "sweep__LIFT__gripper_timing__s42"),
    ("libero_spatial_0", "weighted__s7"), ("libero_spatial_0", "phase_gated_threshold__s42"),
    ("libero_spatial_0", "global-isolation_forest__s0"), ("libero_spatial_0", "sweep__TRANSPORT__smoothness__s42"),
    ("libero_goal_8", "worst_phase__s0"), ("libero_goal_8", "sweep_free__s7"),
    ("libero_goal_8", "global-action_entropy__s1"), ("libero_goal_8", "sweep__DESCEND__knn_distance__s42"),
]  # fmt: skip


def _one(job: tuple[str, str, str, str]) -> dict:
    committed_path, out_path, work_dir, label = job
    import torch

    from lerobot_phasecure.experiments.cells import current_stack, run_cell
    from lerobot_phasecure.testbed.evaluate import checkpoint_factory, evaluate

    torch.set_num_threads(1)
    committed = json.loads(Path(committed_path).read_text())
    payload = {**committed["payload"], "stack": current_stack()}
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_cell(payload, work_dir)
    # CPU seconds beside wall seconds: the fair figure when other jobs share the cores.
    cell_wall, cell_cpu = time.perf_counter() - t0, time.process_time() - c0
    full = evaluate(
        payload["cell"]["task"], checkpoint_factory(result["checkpoint"]), payload["evaluation"]["rollouts"],
        seed=payload["evaluation"]["seed"], num_workers=1, stop_when_decided=False,
    )  # fmt: skip
    stopped = [o["success"] for o in result["outcomes"]]
    changed = [
        i for i, (ok, decided) in enumerate(zip(full.success, full.decided, strict=True)) if ok and decided is not None
    ]
    record = {
        "cell": label,
        "task": payload["cell"]["task"],
        "committed_successes": committed["successes"],
        "successes": result["successes"],
        "full_horizon_successes": full.successes,
        "same_kept": result["kept_episodes"] == committed["kept_episodes"],
        "same_as_committed": result["successes"] == committed["successes"]
        and result["kept_episodes"] == committed["kept_episodes"],
        "rollouts_identical": stopped == full.success,
        # Every rollout run to the horizon ends where the committed cell's did.
        "same_steps_as_committed": full.steps == committed["timing"]["env_steps"],
        "decided_then_succeeded": changed,
        "decided_rollouts": sum(d is not None for d in full.decided),
        "steps_stopped": sum(o["steps"] for o in result["outcomes"]),
        "steps_full": full.steps,
        "committed_steps": committed["timing"]["env_steps"],
        "cell_wall_s": cell_wall,
        "cell_cpu_s": cell_cpu,
        "timing": result["timing"],
        "committed_total_s": committed["timing"]["total_s"],
        "outcomes": result["outcomes"],
        "full_horizon_outcomes": [
            {"seed": s, "success": ok, "steps": n, "decided_step": d}
            for s, ok, n, d in zip(full.seeds, full.success, full.lengths, full.decided, strict=True)
        ],
    }
    tmp = Path(out_path).with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1))
    os.replace(tmp, out_path)
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--results", default="results/paper/cells", help="committed cells")
    parser.add_argument("--out", default="outputs/bench_cells")
    parser.add_argument("--work_dir", default="outputs/bench_cells_work")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=len(CELLS), help="the first N cells of the list")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    for task, label in CELLS[: args.limit]:
        path = out / f"{task}__{label}.json"
        if not path.exists():
            jobs.append((str(Path(args.results) / task / f"{label}.json"), str(path), args.work_dir, label))
    print(f"{len(jobs)} of {args.limit} cells to run, {args.workers} workers", flush=True)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
        for rec in pool.imap_unordered(_one, jobs):
            print(
                f"{rec['task']:17s} {rec['cell']:38s} {rec['successes']:2d}/30 "
                f"(committed {rec['committed_successes']:2d}, to the horizon {rec['full_horizon_successes']:2d}) "
                f"cell {rec['cell_wall_s']:6.1f} s wall, {rec['cell_cpu_s']:6.1f} s CPU",
                flush=True,
            )
    wall = time.perf_counter() - t0
    records = [json.loads((out / f"{t}__{c}.json").read_text()) for t, c in CELLS[: args.limit]]
    n = len(records)
    mean_cell = sum(r["cell_wall_s"] for r in records) / n
    mean_committed = sum(r["committed_total_s"] for r in records) / n
    summary = {
        "cells": n,
        "same_as_committed": sum(r["same_as_committed"] for r in records),
        "rollouts_identical_with_and_without_early_stop": sum(r["rollouts_identical"] for r in records),
        "same_steps_as_committed": sum(r["same_steps_as_committed"] for r in records),
        "rollouts": sum(len(r["outcomes"]) for r in records),
        "decided_then_succeeded": sum(len(r["decided_then_succeeded"]) for r in records),
        "decided_rollouts": sum(r["decided_rollouts"] for r in records),
        "mean_cell_wall_s": mean_cell,
        "mean_cell_cpu_s": sum(r["cell_cpu_s"] for r in records) / n,
        "mean_committed_cell_s": mean_committed,
        "mean_train_s": sum(r["timing"]["train_s"] for r in records) / n,
        "mean_eval_s": sum(r["timing"]["eval_s"] for r in records) / n,
        "env_steps_stopped": sum(r["steps_stopped"] for r in records),
        "env_steps_full_horizon": sum(r["steps_full"] for r in records),
        "env_steps_committed": sum(r["committed_steps"] for r in records),
        "this_run_wall_s": wall,
        "workers": args.workers,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end",
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
