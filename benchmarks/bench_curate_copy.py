"""The curated copy: the fast writer against LeRobot's `delete_episodes`, and `phasecure curate`.

Builds (once, cached under outputs/bench/) real state-only LeRobotDatasets of synthetic
pick-and-place episodes (the 1,000-episode one is `benchmarks/bench_filter.py`'s), then
runs, each in a fresh subprocess so that its peak memory (ru_maxrss) is its own:
  - `write_episode_subset` keeping 750 of 1,000 episodes (with and without the
    `observation.phase` feature);
  - LeRobot's `delete_episodes` dropping the other 250 (skip with --skip_delete);
  - `write_episode_subset` keeping 7,500 of 10,000 episodes (skip with --skip_10k);
  - `phasecure curate` end to end on the 1,000-episode dataset (uniform gripper timing,
    keep 0.75);
  - processes that only import the writer, or LeRobot's dataset_tools: the floors of
    the peaks above.

    .venv/bin/python benchmarks/bench_curate_copy.py [--episodes 1000] [--large 10000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

KEEP = 0.75


def build(root: Path, episodes: int) -> None:
    if (root / "meta" / "info.json").is_file():
        return
    from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

    t0 = time.perf_counter()
    write_dataset(make_episodes(episodes, num_defective=int(0.8 * episodes), seed=0), root)
    print(f"wrote {episodes} episodes to {root} in {time.perf_counter() - t0:.0f} s (once)", flush=True)


def kept_of(total: int) -> list[int]:
    """A fixed 75% of the episodes, spread over the dataset (every fourth dropped)."""
    return [i for i in range(total) if i % 4 != 3][: int(KEEP * total)]


def peak_rss_mb() -> float:
    """This process's peak resident memory since its exec (VmHWM). Not ru_maxrss: Linux
    carries a parent's peak into a forked child's ru_maxrss, across the exec."""
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


# `phasecure curate` run as its console script does, reporting its peak memory at exit.
CURATE_WRAPPER = """
import atexit, json, sys
sys.path.insert(0, {bench_dir!r})
from bench_curate_copy import peak_rss_mb
atexit.register(lambda: print("PEAK_MB " + json.dumps(peak_rss_mb()), file=sys.stderr))
sys.argv = ["phasecure", *{args!r}]
from lerobot_phasecure.cli import main
sys.exit(main())
"""


def worker(kind: str, root: Path, out: Path) -> dict:
    """Runs in the subprocess: one write, timed from after the imports."""
    import logging

    import numpy as np

    from lerobot_phasecure.cli import quiet_lerobot

    quiet_lerobot()
    logging.disable(logging.INFO)
    info = json.loads((root / "meta" / "info.json").read_text())
    total = info["total_episodes"]
    kept = kept_of(total)
    if kind == "import_writer":
        from lerobot_phasecure.engine.dataset_writer import lerobot_stats_functions, write_episode_subset

        lerobot_stats_functions()
        return {"seconds": 0.0}
    if kind == "import_lerobot":
        from lerobot.datasets.dataset_tools import delete_episodes

        return {"seconds": 0.0}
    if kind in ("fast", "fast_phase"):
        from lerobot_phasecure.engine.dataset_writer import write_episode_subset

        extra = None
        if kind == "fast_phase":
            import pyarrow.parquet as pq

            lengths = pq.read_table(root / "meta" / "episodes", columns=["length"]).column("length").to_numpy()
            extra = {
                "observation.phase": (
                    {e: np.arange(lengths[e]) * 4 // lengths[e] for e in kept},
                    {"dtype": "int64", "shape": [1], "names": ["phase"]},
                )
            }
        t0 = time.perf_counter()
        write_episode_subset(root, kept, out, "local/bench_curated", extra_features=extra)
        return {"seconds": time.perf_counter() - t0}
    if kind == "delete":
        from lerobot.datasets.dataset_tools import delete_episodes
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        t0 = time.perf_counter()
        dataset = LeRobotDataset("local/bench", root=root)
        dropped = sorted(set(range(total)) - set(kept))
        delete_episodes(dataset, dropped, output_dir=out, repo_id="local/bench_curated")
        return {"seconds": time.perf_counter() - t0}
    raise ValueError(kind)


def run_child(argv: list[str]) -> tuple[float, str]:
    """(wall seconds, stdout) of a child process."""
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{argv} failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t0, proc.stdout


def measure(kind: str, root: Path) -> dict:
    with tempfile.TemporaryDirectory(dir=root.parent) as tmp:
        out = Path(tmp) / "out"
        wall, stdout = run_child([sys.executable, __file__, "--worker", kind, "--root", str(root), "--out", str(out)])
        result = json.loads(stdout.strip().splitlines()[-1])
        result["wall"] = wall
        return result


def measure_curate(root: Path) -> dict:
    """`phasecure curate` as a user runs it: wall time of the whole process, peak memory."""
    with tempfile.TemporaryDirectory(dir=root.parent) as tmp:
        args = [
            "curate",
            f"--dataset.root={root}",
            f"--output_root={Path(tmp) / 'curated'}",
            "--curation.strategy=uniform",
            "--curation.metric=gripper_timing",
            "--curation.keep_fraction=0.75",
        ]
        code = CURATE_WRAPPER.format(bench_dir=str(Path(__file__).resolve().parent), args=args)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"phasecure curate failed:\n{proc.stderr[-3000:]}")
        peak = float(proc.stderr.rsplit("PEAK_MB ", 1)[1].split()[0])
        kept = json.loads((Path(tmp) / "curated" / "meta" / "info.json").read_text())["total_episodes"]
        return {"wall": wall, "peak_mb": peak, "kept": kept}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--large", type=int, default=10000)
    parser.add_argument("--skip_delete", action="store_true")
    parser.add_argument("--skip_10k", action="store_true")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--root", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.worker:
        result = worker(args.worker, Path(args.root), Path(args.out))
        result["peak_mb"] = peak_rss_mb()
        print(json.dumps(result))
        return

    root = Path(f"outputs/bench/filter_{args.episodes}")
    build(root, args.episodes)
    print(f"cores: {len(os.sched_getaffinity(0))}, load average: {os.getloadavg()[0]:.1f}", flush=True)
    kept = len(kept_of(args.episodes))
    floors = {kind: measure(kind, root)["peak_mb"] for kind in ("import_writer", "import_lerobot")}
    print(
        f"imports alone: fast writer peak {floors['import_writer']:.0f} MB, "
        f"LeRobot's dataset_tools peak {floors['import_lerobot']:.0f} MB",
        flush=True,
    )
    fast = measure("fast", root)
    print(
        f"fast writer, {kept} of {args.episodes} episodes: {fast['seconds']:.2f} s "
        f"(process {fast['wall']:.1f} s), peak {fast['peak_mb']:.0f} MB",
        flush=True,
    )
    phase = measure("fast_phase", root)
    print(
        f"fast writer + observation.phase, {kept} of {args.episodes}: {phase['seconds']:.2f} s "
        f"(process {phase['wall']:.1f} s), peak {phase['peak_mb']:.0f} MB",
        flush=True,
    )
    if not args.skip_delete:
        ref = measure("delete", root)
        print(
            f"delete_episodes, {kept} of {args.episodes}: {ref['seconds']:.1f} s "
            f"(process {ref['wall']:.1f} s), peak {ref['peak_mb']:.0f} MB",
            flush=True,
        )
        print(
            f"ratio delete_episodes / fast writer: {ref['seconds'] / fast['seconds']:.0f}x in time, "
            f"{ref['peak_mb'] / fast['peak_mb']:.1f}x in peak memory",
            flush=True,
        )
    curate = measure_curate(root)
    print(
        f"phasecure curate end to end, {args.episodes} episodes (kept {curate['kept']}): "
        f"{curate['wall']:.1f} s, peak {curate['peak_mb']:.0f} MB",
        flush=True,
    )
    if not args.skip_10k:
        large = Path(f"outputs/bench/filter_{args.large}")
        build(large, args.large)
        big = measure("fast", large)
        print(
            f"fast writer, {len(kept_of(args.large))} of {args.large} episodes: {big['seconds']:.2f} s "
            f"(process {big['wall']:.1f} s), peak {big['peak_mb']:.0f} MB",
            flush=True,
        )


if __name__ == "__main__":
    main()
