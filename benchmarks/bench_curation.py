"""Curation-engine throughput: every metric under global, uniform and phase-gated on
synthetic episodes (default 10,000 episodes x 324 steps, 9-d state, 7-d action).

Prints the wall time of the whole suite, episodes per second, the speed-up over a
straightforward per-episode implementation run on a slice of the same data in the same
process, and the peak working memory of the chunk-by-chunk metrics at two dataset sizes.

    .venv/bin/python benchmarks/bench_curation.py [--episodes 10000]
"""

from __future__ import annotations

import argparse
import os
import time
import tracemalloc

import numpy as np

from lerobot_phasecure.engine.curation import curate, score_segments
from lerobot_phasecure.engine.episodes import EpisodeBatch
from lerobot_phasecure.engine.metrics import METRIC_NAMES, get_metric, make_segments, sparc
from lerobot_phasecure.engine.phases import NUM_PHASES, Phase

STEPS, STATE_DIM, ACTION_DIM = 324, 9, 7
STREAMING = [m for m in METRIC_NAMES if not get_metric(m).fitted]


def synthetic_batch(num: int, seed: int = 0) -> EpisodeBatch:
    """Random smooth trajectories with a gripper channel and four sequential phases."""
    rng = np.random.default_rng(seed)
    states = np.cumsum(rng.normal(0, 0.01, (num, STEPS, STATE_DIM)).astype(np.float32), axis=1)
    actions = rng.normal(0, 0.1, (num, STEPS, ACTION_DIM)).astype(np.float32)
    cuts = np.sort(rng.integers(20, STEPS - 20, (num, NUM_PHASES - 1)), axis=1)
    edges = np.concatenate([np.zeros((num, 1), int), cuts, np.full((num, 1), STEPS)], axis=1)
    bounds = np.stack([edges[:, :-1], edges[:, 1:]], axis=2)
    frame = np.arange(STEPS)[None, :]
    closed = (frame >= bounds[:, Phase.LIFT, 0:1]) & (frame < bounds[:, Phase.TRANSPORT, 1:2] - 10)
    states[:, :, -1] = np.where(closed, 0.0, 0.04)
    return EpisodeBatch(
        episode_index=np.arange(num),
        states=states,
        actions=actions,
        lengths=STEPS + rng.integers(0, 40, num),
        bounds=bounds,
        state_names=[f"joint_{i}" for i in range(STATE_DIM - 1)] + ["gripper"],
        action_names=[f"a{i}" for i in range(ACTION_DIM)],
        gripper_channel=STATE_DIM - 1,
        fps=20.0,
        phase_source="labels",
    )


def timed(fn, *args) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of fn(*args). CPU time is the fairer
    figure when other jobs share the machine."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn(*args)
    return time.perf_counter() - wall, time.process_time() - cpu


def run_suite(batch: EpisodeBatch) -> None:
    """Every metric as global and as uniform, and one phase-gated selection."""
    for metric in METRIC_NAMES:
        curate(batch, "global", metric=metric)
        curate(batch, "uniform", metric=metric)
    curate(
        batch,
        "phase_gated",
        phase_metrics={
            "PREGRASP": "isolation_forest",
            "DESCEND": "knn_distance",
            "LIFT": "gripper_timing",
            "TRANSPORT": "smoothness",
        },
    )


def score_all(batch: EpisodeBatch) -> None:
    """Every metric on every segment (`curate(score_all=True)`, as `phasecure score`
    does), on a fresh copy of the batch so that nothing is cached."""
    curate(batch.subset(np.arange(batch.num_episodes)), "global", metric="gripper_timing", score_all=True)


def per_episode_baseline(batch: EpisodeBatch) -> None:
    """A straightforward implementation: every metric scores one episode at a time (the
    fitted ones fitted on all, then queried per episode)."""
    for phase in (None, *Phase):
        segs = make_segments(batch, phase)
        for name in METRIC_NAMES:
            metric = get_metric(name)
            if metric.fitted:
                metric.fit(metric.describe(segs))
            for i in range(batch.num_episodes):
                one = make_segments(
                    batch.subset(np.array([i])), phase, motion=segs.motion_channels, context=segs.context
                )
                if name == "smoothness":
                    n = max(int(one.length[0]) - 1, 1)
                    sparc(one.speed()[0, :n], batch.fps)
                else:
                    metric.score(one)


def streaming_peak(batch: EpisodeBatch) -> float:
    """Peak memory (MB) allocated while the chunk-by-chunk metrics score every segment
    (on a fresh copy of the batch, made before measuring, so nothing is cached)."""
    fresh = batch.subset(np.arange(batch.num_episodes))
    tracemalloc.start()
    score_segments(fresh, [(p, m) for p in (None, *Phase) for m in STREAMING])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--baseline-episodes", type=int, default=500)
    args = parser.parse_args()
    print(f"cores available: {len(os.sched_getaffinity(0))}, load average at start: {os.getloadavg()[0]:.1f}")
    batch = synthetic_batch(args.episodes)
    wall, cpu = timed(run_suite, batch)
    print(
        f"suite (7 metrics x global+uniform, + phase_gated), {args.episodes} episodes: {wall:.2f} s wall, "
        f"{cpu:.2f} s CPU ({args.episodes / wall:,.0f} episodes/s)"
    )
    wall, cpu = timed(score_all, batch)
    print(f"every metric on every segment (score_all), {args.episodes} episodes: {wall:.2f} s wall, {cpu:.2f} s CPU")

    small = batch.subset(np.arange(args.baseline_episodes))
    naive_wall, naive_cpu = timed(per_episode_baseline, small)
    ours_wall, ours_cpu = timed(score_all, small)
    print(
        f"per-episode baseline, every metric on every segment, {args.baseline_episodes} episodes: "
        f"{naive_wall:.2f} s wall ({naive_cpu:.2f} s CPU); batched: {ours_wall:.2f} s wall ({ours_cpu:.2f} s CPU); "
        f"speed-up x{naive_cpu / ours_cpu:.1f} in CPU time"
    )

    small_peak = streaming_peak(batch.subset(np.arange(args.episodes // 10)))
    big_peak = streaming_peak(batch)
    print(
        f"peak working memory of {', '.join(STREAMING)} (chunks of 1024): "
        f"{small_peak:.0f} MB at {args.episodes // 10} episodes, {big_peak:.0f} MB at {args.episodes} "
        f"(ratio {big_peak / small_peak:.2f}; the data itself is "
        f"{(batch.states.nbytes + batch.actions.nbytes) / 1e6:.0f} MB)"
    )


if __name__ == "__main__":
    main()
