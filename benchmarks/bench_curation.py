"""Curation-engine throughput: every metric under global, uniform and phase-gated on
synthetic episodes (default 10,000 episodes x 324 steps, 9-d state, 7-d action).

Prints, first, every metric's whole-trajectory scoring against a plain per-episode NumPy
loop written here (default 5,000 episodes, run in this process on the same arrays): the
seconds of the loop, of the engine's bare scoring and of a whole `curate` call, and the
ratios; then `curate`'s overhead per call beyond the metric (scores cached) at the full
size. Then the wall time of the whole suite, episodes per second, the speed-up over the
engine's own metrics called one episode at a time on a slice, and the peak working memory
of the chunk-by-chunk metrics at two dataset sizes.

    .venv/bin/python benchmarks/bench_curation.py [--episodes 10000] [--compare-episodes 5000]
"""

from __future__ import annotations

import argparse
import os
import time
import tracemalloc

import numpy as np
from scipy.ndimage import binary_closing
from sklearn.decomposition import PCA
from sklearn.ensemble import IsolationForest
from sklearn.neighbors import NearestNeighbors

from lerobot_phasecure.engine import curation
from lerobot_phasecure.engine.curation import curate, score_segments
from lerobot_phasecure.engine.episodes import EpisodeBatch
from lerobot_phasecure.engine.metrics import METRIC_NAMES, get_metric, make_segments, sparc
from lerobot_phasecure.engine.phases import NUM_PHASES, Phase

STEPS, STATE_DIM, ACTION_DIM = 324, 9, 7
STREAMING = [m for m in METRIC_NAMES if not get_metric(m).fitted]
PHASE_METRICS = {
    "PREGRASP": "isolation_forest",
    "DESCEND": "knn_distance",
    "LIFT": "gripper_timing",
    "TRANSPORT": "smoothness",
}
CLOSED_TOLERANCE = 0.1  # of the gripper's range, as in `phases.gripper_closed`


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


# The plain loop: each metric written as a careful user would in NumPy, one episode at a
# time (for kNN and isolation forest: the features one episode at a time, then one fit and
# one batched query), computing the engine's whole-trajectory scores.


def _moving_channels(batch: EpisodeBatch) -> np.ndarray:
    """State channels that move within some episode, gripper excluded."""
    moving = np.zeros(batch.states.shape[2], dtype=bool)
    for episode in batch.states:
        moving |= episode.max(axis=0) - episode.min(axis=0) > 1e-9
    moving[batch.gripper_channel] = False
    return np.flatnonzero(moving)


def _speed(positions: np.ndarray, fps: float) -> np.ndarray:
    """Speed of one episode's (T, D) positions: norm of the frame-to-frame change times fps."""
    return np.linalg.norm(np.diff(positions, axis=0).astype(np.float64), axis=1) * fps


def _resample(values: np.ndarray, points: int) -> np.ndarray:
    """(T, D) values at `points` evenly spaced fractions of the episode."""
    return values[np.rint(np.linspace(0.0, 1.0, points) * (len(values) - 1)).astype(np.int64)]


def loop_gripper_timing(batch: EpisodeBatch) -> np.ndarray:
    """Longest closed stretch (gaps under 3 frames closed) over the episode's length."""
    g = batch.gripper
    open_level, span = np.median(g[:, 0]), g.max() - g.min()
    out = np.empty(batch.num_episodes)
    for i in range(batch.num_episodes):
        closed = binary_closing(np.abs(g[i] - open_level) > CLOSED_TOLERANCE * span, np.ones(3, dtype=bool))
        edges = np.flatnonzero(np.diff(np.concatenate([[0], closed.view(np.int8), [0]])))
        out[i] = (edges[1::2] - edges[::2]).max(initial=0) / len(closed)
    return out


def loop_smoothness(batch: EpisodeBatch) -> np.ndarray:
    """SPARC: the paper's 10 Hz cut-off and 0.05 threshold, frequency steps normalised by
    the band's width (so each is 1 / (bins - 1))."""
    motion = _moving_channels(batch)
    out = np.empty(batch.num_episodes)
    for i in range(batch.num_episodes):
        speed = _speed(batch.states[i][:, motion], batch.fps)
        nfft = 2 ** (int(np.ceil(np.log2(len(speed)))) + 4)
        spectrum = np.abs(np.fft.rfft(speed, nfft))
        spectrum = spectrum[np.arange(len(spectrum)) * batch.fps / nfft <= 10.0] / spectrum.max()
        band = np.flatnonzero(spectrum >= 0.05)
        mag = spectrum[band[0] : band[-1] + 1]
        out[i] = -np.sqrt((1.0 / (len(mag) - 1)) ** 2 + np.diff(mag) ** 2).sum()
    return out


def loop_action_entropy(batch: EpisodeBatch, bins: int = 16) -> np.ndarray:
    """Minus the mean over channels of the entropy of 16 bins spanning the dataset's range."""
    low = np.min([a.min(axis=0) for a in batch.actions], axis=0).astype(np.float64)
    high = np.max([a.max(axis=0) for a in batch.actions], axis=0).astype(np.float64)
    scale = (bins / np.where(high > low, high - low, 1.0)).astype(np.float32)
    offset = bins * np.arange(batch.actions.shape[2])
    out = np.empty(batch.num_episodes)
    for i, actions in enumerate(batch.actions):
        which = np.clip(((actions - low.astype(np.float32)) * scale).astype(np.int64), 0, bins - 1)
        p = np.bincount((which + offset).ravel(), minlength=offset.size * bins) / len(actions)
        out[i] = (p[p > 0] * np.log(p[p > 0])).sum() / actions.shape[1]
    return out


def loop_trajectory_alignment(batch: EpisodeBatch, points: int = 32) -> np.ndarray:
    """Minus the RMS distance of the z-scored path from the per-point median path."""
    motion = _moving_channels(batch)
    paths = np.stack([_resample(s[:, motion], points) for s in batch.states])
    mean, std = paths.reshape(-1, motion.size).mean(axis=0), paths.reshape(-1, motion.size).std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)
    median = np.median((paths - mean) / std, axis=0)
    return np.array([-np.sqrt(((((p - mean) / std) - median) ** 2).mean()) for p in paths])


def _loop_features(batch: EpisodeBatch, points: int = 8) -> np.ndarray:
    """Standardised trajectory features of every episode, as in `metrics.features`."""
    channels = np.append(_moving_channels(batch), batch.gripper_channel)
    rows = []
    for states, actions in zip(batch.states, batch.actions):
        speed = _speed(states[:, channels[:-1]], batch.fps)
        sampled = [_resample(states[:, channels], points).ravel(), _resample(actions, points).ravel()]
        rows.append(np.concatenate([*sampled, [speed.mean(), speed.std()]]))
    x = np.array(rows)
    std = x.std(axis=0)
    return (x - x.mean(axis=0)) / np.where(std > 1e-12, std, 1.0)


def loop_knn_distance(batch: EpisodeBatch, k: int = 5) -> np.ndarray:
    z = _loop_features(batch)
    z = PCA(n_components=min(16, z.shape[1]), svd_solver="covariance_eigh").fit_transform(z)
    dist, _ = NearestNeighbors(n_neighbors=k + 1).fit(z).kneighbors(z)
    return -dist[:, 1:].mean(axis=1)


def loop_isolation_forest(batch: EpisodeBatch) -> np.ndarray:
    z = _loop_features(batch)
    return IsolationForest(n_estimators=100, random_state=0).fit(z).score_samples(z)


def loop_episode_length(batch: EpisodeBatch) -> np.ndarray:
    median = np.median(batch.lengths)
    return np.array([-abs(float(n) - median) for n in batch.lengths])


PLAIN_LOOPS = {
    "gripper_timing": loop_gripper_timing,
    "isolation_forest": loop_isolation_forest,
    "knn_distance": loop_knn_distance,
    "smoothness": loop_smoothness,
    "action_entropy": loop_action_entropy,
    "trajectory_alignment": loop_trajectory_alignment,
    "episode_length": loop_episode_length,
}


def timed(fn, *args) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of fn(*args). CPU time is the fairer
    figure when other jobs share the machine."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn(*args)
    return time.perf_counter() - wall, time.process_time() - cpu


def best_of(repeats: int, fn, *args):
    """(least wall seconds over `repeats` calls, the last result): the least is the
    figure least disturbed by other jobs on the machine."""
    best, out = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - start)
    return best, out


def engine_scores(batch: EpisodeBatch, metric: str) -> np.ndarray:
    """The engine's whole-trajectory scores of `metric`, scored afresh (nothing cached)."""
    curation._SCORE_CACHE.pop(batch, None)
    return score_segments(batch, [(None, metric)])[(None, metric)]


def fresh_curate(batch: EpisodeBatch, metric: str) -> None:
    curation._SCORE_CACHE.pop(batch, None)
    curate(batch, "global", metric=metric)


def compare_with_plain_loop(batch: EpisodeBatch, repeats: int) -> bool:
    """Every metric's plain loop against the engine on the same episodes, in this process:
    the bare scoring (`score_segments`) and a whole `curate(batch, "global", metric=...)`,
    both from nothing cached. Checks that the scores agree; returns whether the engine's
    scoring is at least as fast as the loop on every metric."""
    print(
        f"plain loop vs engine, whole-trajectory scores, {batch.num_episodes} episodes x {batch.horizon} steps "
        f"(least wall time of {repeats}):"
    )
    print(
        f"  {'metric':22s} {'loop ms':>8s} {'score ms':>9s} {'curate ms':>10s} {'loop/score':>11s} {'loop/curate':>12s}"
    )
    every = True
    for name in METRIC_NAMES:
        loop_s, expected = best_of(repeats, PLAIN_LOOPS[name], batch)
        score_s, scores = best_of(repeats, engine_scores, batch, name)
        curate_s, _ = best_of(repeats, fresh_curate, batch, name)
        np.testing.assert_allclose(scores, expected, rtol=1e-9, err_msg=f"{name}: the loop computes another score")
        every &= score_s <= loop_s
        print(
            f"  {name:22s} {loop_s * 1e3:8.1f} {score_s * 1e3:9.1f} {curate_s * 1e3:10.1f} {loop_s / score_s:10.1f}x "
            f"{loop_s / curate_s:11.1f}x"
        )
    return every


def curate_overhead(batch: EpisodeBatch, repeats: int = 10) -> dict[str, float]:
    """Seconds per `curate` call beyond the metric: the call once every score it needs is
    cached (checking the settings, ranking, the table and the settings record)."""
    plans = {f"global {m}": {"strategy": "global", "metric": m} for m in METRIC_NAMES}
    plans["uniform smoothness"] = {"strategy": "uniform", "metric": "smoothness"}
    plans["phase_gated"] = {"strategy": "phase_gated", "phase_metrics": PHASE_METRICS}
    out = {}
    for label, kwargs in plans.items():
        curate(batch, **kwargs)  # scores them
        out[label], _ = best_of(repeats, lambda: curate(batch, **kwargs))
    return out


def run_suite(batch: EpisodeBatch) -> None:
    """Every metric as global and as uniform, and one phase-gated selection."""
    for metric in METRIC_NAMES:
        curate(batch, "global", metric=metric)
        curate(batch, "uniform", metric=metric)
    curate(batch, "phase_gated", phase_metrics=PHASE_METRICS)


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
                one = make_segments(batch.subset(np.array([i])), phase, context=segs.context)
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
    parser.add_argument("--compare-episodes", type=int, default=5_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"cores available: {len(os.sched_getaffinity(0))}, load average at start: {os.getloadavg()[0]:.1f}")
    batch = synthetic_batch(args.episodes)

    every = compare_with_plain_loop(synthetic_batch(args.compare_episodes), args.repeats)
    print(f"  engine scoring at least as fast as the plain loop on every metric: {'yes' if every else 'NO'}")
    overhead = curate_overhead(batch)
    worst = max(overhead, key=overhead.get)
    print(f"curate overhead per call beyond the metric (its scores cached), {args.episodes} episodes:")
    for label, seconds in overhead.items():
        print(f"  {label:30s} {seconds * 1e3:6.2f} ms")
    print(f"  most: {overhead[worst] * 1e3:.2f} ms ({worst}; target < 10 ms)")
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
