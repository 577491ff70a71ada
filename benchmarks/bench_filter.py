"""What `--dataset.filter` adds to the start of `lerobot-train` on a 1,000-episode dataset.

Builds (once, cached under outputs/bench/) a real 1,000-episode LeRobotDataset of
synthetic pick-and-place episodes, then times, in this process:
  - the baseline: building the `LeRobotDataset` as lerobot-train does;
  - resolving each filter into its episode list (`FilteredDatasetConfig.__post_init__`,
    which reads the parquet files and runs `curate`);
  - aggregating the kept episodes' normalisation statistics.

    .venv/bin/python benchmarks/bench_filter.py [--episodes 1000]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

SELECTION = (
    '{"PREGRASP": "isolation_forest", "DESCEND": "knn_distance", "LIFT": "gripper_timing", "TRANSPORT": "smoothness"}'
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--root", default=None)
    args = parser.parse_args()
    root = Path(args.root or f"outputs/bench/filter_{args.episodes}")
    from lerobot_phasecure.engine.synthetic import make_episodes, write_dataset

    if not (root / "meta" / "info.json").is_file():
        t0 = time.perf_counter()
        write_dataset(make_episodes(args.episodes, num_defective=int(0.8 * args.episodes), seed=0), root)
        print(f"wrote {args.episodes} episodes to {root} in {time.perf_counter() - t0:.0f} s (once)")

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_phasecure.cli import quiet_lerobot
    from lerobot_phasecure.integration import filter as dataset_filter

    quiet_lerobot()

    dataset_filter.install()
    print(f"cores: {len(os.sched_getaffinity(0))}, load average: {os.getloadavg()[0]:.1f}")
    t0 = time.perf_counter()
    LeRobotDataset("local/bench", root=root)
    base = time.perf_counter() - t0
    print(f"baseline, LeRobotDataset construction: {base:.2f} s")
    for name, options in {
        "uniform gripper_timing": {"filter": "uniform", "filter_metric": "gripper_timing"},
        "global smoothness": {"filter": "global", "filter_metric": "smoothness"},
        "phase_gated (4 metrics)": {"filter": "phase_gated", "filter_phase_metrics": SELECTION},
    }.items():
        t0 = time.perf_counter()
        cfg = dataset_filter.FilteredDatasetConfig(repo_id="local/bench", root=str(root), **options)
        resolve = time.perf_counter() - t0
        t0 = time.perf_counter()
        dataset_filter.kept_episode_stats(root, cfg.episodes)
        stats = time.perf_counter() - t0
        print(
            f"filter {name}: resolve {resolve:.2f} s + kept-episode stats {stats:.2f} s "
            f"= {resolve + stats:.2f} s ({(resolve + stats) / base:.1f}x the dataset construction); "
            f"kept {len(cfg.episodes)} of {args.episodes}"
        )


if __name__ == "__main__":
    main()
