"""Compare cells re-run on the current stack with the committed cells of the same settings.

    .venv/bin/python results/stack_0.7/compare.py \
        --rerun outputs/stack07/paper_stack07_rerun --committed results/paper \
        --out results/stack_0.7 --command "..." --machine "..."

For every re-run cell, the committed cell of the same task and label is read; their payloads
must be equal but for the stack (the same configuration, dataset draw, seeds, rollouts), else
the script stops. Writes comparison.json and comparison.md to --out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

FIELDS = ("success_rate", "successes", "rollouts", "num_kept", "defective_kept", "auroc", "kept_episodes")


def without_stack(payload: dict, ignore_root: bool = False) -> dict:
    out = {k: v for k, v in payload.items() if k != "stack"}
    if ignore_root:  # `phasecure demo` writes its dataset under outputs/demo/, reproduce under outputs/
        out["dataset"] = {**out["dataset"], "root": None}
    return out


def compare(rerun: Path, committed: Path, ignore_root: bool = False) -> list[dict]:
    rows = []
    for path in sorted((rerun / "cells").glob("*/*.json")):
        new = json.loads(path.read_text())
        old_path = committed / "cells" / path.parent.name / path.name
        old = json.loads(old_path.read_text())
        if without_stack(new["payload"], ignore_root) != without_stack(old["payload"], ignore_root):
            raise SystemExit(f"{path} and {old_path} differ in more than the stack: not comparable.")
        row = {"task": new["task"], "condition": new["condition"], "seed": new["seed"], "label": path.stem}
        for field in FIELDS:
            row[f"{field}_committed"], row[f"{field}_rerun"] = old.get(field), new.get(field)
        # Simulator steps over all rollouts: equal counts mean every closed-loop rollout ended
        # at the same step (success or horizon).
        row["env_steps_committed"] = old.get("timing", {}).get("env_steps")
        row["env_steps_rerun"] = new.get("timing", {}).get("env_steps")
        row["identical"] = (
            all(old.get(f) == new.get(f) for f in FIELDS) and row["env_steps_committed"] == row["env_steps_rerun"]
        )
        row["same_kept_set"] = old["kept_episodes"] == new["kept_episodes"]
        row["success_diff_pp"] = round(100 * (new["success_rate"] - old["success_rate"]), 1)
        row["stack_committed"] = old["payload"].get("stack")
        row["stack_rerun"] = new["payload"].get("stack")
        row["total_s_committed"] = old.get("timing", {}).get("total_s")
        row["total_s_rerun"] = new.get("timing", {}).get("total_s")
        row["same_work_as_rerun"] = new.get("same_work_as")
        rows.append(row)
    return rows


def markdown(rows: list[dict], command: str, machine: str, versions_committed: dict, committed: Path) -> str:
    order = {"oracle": 0, "global": 1, "uniform": 2, "contaminated": 3}
    rows = sorted(rows, key=lambda r: (r["task"], order.get(r["condition"], 9), r["seed"]))
    identical = sum(r["identical"] for r in rows)
    same_success = sum(r["success_rate_committed"] == r["success_rate_rerun"] for r in rows)
    same_kept = sum(r["same_kept_set"] for r in rows)
    new_stack = rows[0]["stack_rerun"]
    lines = [
        "# The committed 0.6.1-stack cells re-run on the LeRobot 0.7.1 stack",
        "",
        f"Re-run stack: {', '.join(f'{k} {v}' for k, v in new_stack.items())}.",
        f"Committed stack ({committed}/summary.json; the cells record none): "
        + ", ".join(f"{k} {v}" for k, v in versions_committed.items() if k != "platform")
        + ".",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {machine}",
        "",
        f"**{identical} of {len(rows)} cells identical** in every recorded field "
        f"({', '.join(FIELDS)}, and the simulator steps summed over the rollouts); "
        f"success rate equal in {same_success} of {len(rows)}; "
        f"kept episodes equal in {same_kept} of {len(rows)}.",
        "",
        "| task | condition | seed | success committed | success re-run | diff (pp) | kept set equal "
        "| defective kept c / r | AUROC c / r | sim steps c / r | minutes c / r |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        auroc = "-" if r["auroc_committed"] is None else f"{r['auroc_committed']:.3f} / {r['auroc_rerun']:.3f}"
        minutes = (
            f"{r['total_s_committed'] / 60:.1f} / {r['total_s_rerun'] / 60:.1f}"
            if r["total_s_committed"] and r["total_s_rerun"]
            else "-"
        )
        lines.append(
            f"| `{r['task']}` | {r['condition']} | {r['seed']} | {r['successes_committed']}/{r['rollouts_committed']} "
            f"| {r['successes_rerun']}/{r['rollouts_rerun']} | {r['success_diff_pp']:+.1f} | "
            f"{'yes' if r['same_kept_set'] else 'no'} | {r['defective_kept_committed']} / {r['defective_kept_rerun']} "
            f"| {auroc} | {r['env_steps_committed']} / {r['env_steps_rerun']} | {minutes} |"
        )
    lines += [
        "",
        f"c: committed ({committed}/cells); r: re-run on the stack above. Minutes are each "
        "cell's own wall time on a shared machine, not a speed comparison.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rerun", type=Path, required=True)
    parser.add_argument("--committed", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--command", required=True, help="the command that ran the re-run cells")
    parser.add_argument("--machine", required=True)
    parser.add_argument("--name", default="comparison", help="output file stem")
    parser.add_argument(
        "--ignore_dataset_root",
        action="store_true",
        help="compare payloads whose dataset folder differs only in where it was written",
    )
    args = parser.parse_args()
    rows = compare(args.rerun, args.committed, args.ignore_dataset_root)
    versions = json.loads((args.committed / "summary.json").read_text())["versions"]
    args.out.mkdir(parents=True, exist_ok=True)
    record = {
        "command": args.command,
        "compare_command": "python results/stack_0.7/compare.py "
        f"--rerun {args.rerun} --committed {args.committed} --out {args.out} --name {args.name}"
        + (" --ignore_dataset_root" if args.ignore_dataset_root else ""),
        "machine": args.machine,
        "committed_versions": versions,
        "cells": rows,
        "identical": sum(r["identical"] for r in rows),
        "of": len(rows),
    }
    (args.out / f"{args.name}.json").write_text(json.dumps(record, indent=1) + "\n")
    (args.out / f"{args.name}.md").write_text(markdown(rows, args.command, args.machine, versions, args.committed))
    print((args.out / f"{args.name}.md").read_text())


if __name__ == "__main__":
    main()
