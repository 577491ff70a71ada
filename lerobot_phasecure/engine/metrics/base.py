"""What every metric shares: the batch of segments it scores, and the metric interface."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_phasecure.engine.episodes import EpisodeBatch
from lerobot_phasecure.engine.phases import Phase

BLOCK_VALUES = 1 << 16  # values per block of episodes in per-frame computations (0.5 MB of float64)


@dataclass
class Segments:
    """One phase (or the whole truncated trajectory) of a batch of episodes.

    Segments are left-aligned and zero-padded to the longest one, so a metric works on
    whole arrays and never loops over episodes.

    Attributes:
        states: (E, L, Ds) float32; frames at or beyond `length` are zero.
        actions: (E, L, Da) float32, padded the same way.
        length: (E,) valid frames of each segment; 0 for a phase absent from an episode.
        source_length: (E,) the segment's length before truncation (the whole episode's
            original length for the whole trajectory).
        gripper_channel: index of the gripper channel in `states`, or None.
        gripper: (E, L) gripper reading (from the state or the action), padded like
            `states`, or None when the dataset has no gripper.
        fps: sampling rate in Hz.
        context: dataset-wide reference values (moving channels, gripper threshold, action
            range, median segment length), the same for every chunk of the dataset.
        cache: values derived from these segments that several metrics share.
    """

    states: np.ndarray
    actions: np.ndarray
    length: np.ndarray
    source_length: np.ndarray
    gripper_channel: int | None
    fps: float
    context: "DatasetContext"
    gripper: np.ndarray | None = None
    cache: dict = field(default_factory=dict, repr=False)

    @property
    def num(self) -> int:
        return int(self.length.shape[0])

    @property
    def motion_channels(self) -> np.ndarray:
        """State channels that move within episodes, gripper excluded (`motion_channels`)."""
        return self.context.motion_channels

    @property
    def valid(self) -> np.ndarray:
        """(E, L) mask of the frames inside each segment."""
        return np.arange(self.states.shape[1])[None, :] < self.length[:, None]

    def resampled(self, values: np.ndarray, points: int) -> np.ndarray:
        """`values` (E, L, D) sampled at `points` evenly spaced fractions of each segment.

        Time-normalising makes segments of different lengths comparable. Empty segments
        give zeros (their score is NaN anyway).
        """
        last = np.maximum(self.length - 1, 0).astype(np.float64)
        idx = np.rint(np.linspace(0.0, 1.0, points)[None, :] * last[:, None]).astype(np.int64)
        return np.take_along_axis(values, idx[:, :, None], axis=1)

    def speed(self) -> np.ndarray:
        """(E, L) speed of the motion channels (norm of the per-frame change times fps);
        the last valid frame's speed and padding are zero. Computed once per segments,
        a block of episodes at a time so that the intermediate arrays stay in cache."""
        if "speed" in self.cache:
            return self.cache["speed"]
        num, width = self.states.shape[:2]
        speed = np.zeros((num, width))
        if width > 1:
            motion = self.motion_channels
            inside = np.arange(width - 1)[None, :] < (self.length[:, None] - 1)
            block = max(1, BLOCK_VALUES // (width * motion.size))
            for start in range(0, num, block):
                rows = slice(start, start + block)
                delta = np.diff(self.states[rows][:, :, motion], axis=1).astype(np.float64)
                step = np.sqrt(np.einsum("eld,eld->el", delta, delta))
                speed[rows, :-1] = np.where(inside[rows], step * self.fps, 0.0)
        self.cache["speed"] = speed
        return speed


class DatasetContext:
    """Dataset-wide references that let a metric score any chunk of episodes alone.

    Each reference is computed from the whole batch the first time a metric reads it and
    kept in `shared` (one dict for every segment of a batch, see `dataset_context`), so a
    metric pays only for what it reads, and once per batch.

    Attributes:
        motion_channels: the state channels that move (`motion_channels`).
        gripper_open: the open gripper reading: the median first reading when episodes
            start open; when they start closed at rest, the median reading just before
            the grasp.
        gripper_span: the range of the gripper readings; a reading further than a tenth
            of it from open is closed (`phases.gripper_closed`).
        gripper_hold: when episodes start closed at rest, the median reading while
            holding the object (readings nearer it than open are closed); NaN otherwise.
        action_low / action_high: (Da,) range of each action channel.
        median_source_length: median length of this segment before truncation.
    """

    def __init__(self, batch: EpisodeBatch, phase: Phase | None, shared: dict | None = None):
        self._batch = batch
        self._phase = phase
        self._shared = {} if shared is None else shared

    def _get(self, key, compute):
        if key not in self._shared:
            self._shared[key] = compute(self._batch)
        return self._shared[key]

    @property
    def motion_channels(self) -> np.ndarray:
        return self._get("motion_channels", motion_channels)

    @property
    def gripper_open(self) -> float:
        return self._get("gripper_levels", _gripper_levels)["gripper_open"]

    @property
    def gripper_span(self) -> float:
        return self._get("gripper_levels", _gripper_levels)["gripper_span"]

    @property
    def gripper_hold(self) -> float:
        return self._get("gripper_levels", _gripper_levels)["gripper_hold"]

    @property
    def action_low(self) -> np.ndarray:
        return self._get("action_range", _action_range)[0]

    @property
    def action_high(self) -> np.ndarray:
        return self._get("action_range", _action_range)[1]

    @property
    def median_source_length(self) -> float:
        phase = self._phase
        return self._get(("median_source_length", phase), lambda b: float(np.median(_source_lengths(b, phase))))


def _gripper_levels(batch: EpisodeBatch) -> dict:
    hold = float("nan")
    if batch.gripper is not None:
        g = batch.gripper
        # A pick that starts open: the typical first reading is the open level.
        open_level, span = float(np.median(g[:, 0])), float(g.max() - g.min())
        levels = batch.meta.get("gripper_levels") or {}
        if levels.get("start_closed") and np.isfinite(levels.get("open", np.nan)):
            # Episodes start closed at rest: the first reading says nothing of the grasp.
            open_level, hold = float(levels["open"]), float(levels["hold"])
    else:
        open_level, span = float("nan"), 0.0
    return {"gripper_open": open_level, "gripper_span": span, "gripper_hold": hold}


def _action_range(batch: EpisodeBatch) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of each action channel over every frame of every episode."""
    # Reducing over episodes first runs along whole rows of T x Da values, which NumPy
    # does many times faster than along a last axis only Da wide; min and max are exact,
    # so the order changes nothing.
    num, frames, dims = batch.actions.shape
    rows = batch.actions.reshape(num, frames * dims)
    low = rows.min(axis=0).reshape(frames, dims).min(axis=0)
    high = rows.max(axis=0).reshape(frames, dims).max(axis=0)
    return low.astype(np.float64), high.astype(np.float64)


def _source_lengths(batch: EpisodeBatch, phase: Phase | None) -> np.ndarray:
    if phase is None:
        return batch.lengths
    return batch.bounds[:, phase, 1] - batch.bounds[:, phase, 0]


def action_and_gripper_ranges(batch: EpisodeBatch) -> dict:
    """The parts of `DatasetContext` that do not depend on the segment, as plain values."""
    low, high = _action_range(batch)
    return {**_gripper_levels(batch), "action_low": low, "action_high": high}


def dataset_context(batch: EpisodeBatch, phase: Phase | None, shared: dict | None = None) -> DatasetContext:
    """The `DatasetContext` of `phase` (None: whole trajectory) over every episode of
    `batch`. Contexts given the same `shared` dict compute each reference once between
    them (pass one dict for every segment of a batch)."""
    return DatasetContext(batch, phase, shared)


def _fold(values: np.ndarray, op: np.ufunc) -> np.ndarray:
    """`op` (np.maximum or np.minimum) reduced over axis 1 of (E, T, D) `values`.

    NumPy reduces a middle axis along rows only D wide; halving the frames instead, each
    step one `op` on two contiguous blocks, is several times faster and, for an exact
    operation like min or max, gives the same result.
    """
    while values.shape[1] > 1:
        half = values.shape[1] // 2
        folded = op(values[:, :half], values[:, half : 2 * half])
        if values.shape[1] % 2:
            op(folded[:, 0], values[:, -1], out=folded[:, 0])
        values = folded
    return values[:, 0]


def motion_channels(batch: EpisodeBatch, chunk: int = 256) -> np.ndarray:
    """State channels that move within at least one episode, gripper and phase channels
    excluded: positions of the arm, not constants such as an initial object position.

    Moving means a range above 1e-9 within an episode. Episodes are read a chunk at a
    time, and only for the channels not yet seen moving, so an arm that moves in the first
    episodes costs one chunk."""
    candidates = [
        i for i, name in enumerate(batch.state_names) if i != batch.gripper_channel and "phase" not in name.lower()
    ]
    undecided = np.asarray(candidates, dtype=np.int64)
    moving: list[int] = []
    for start in range(0, batch.num_episodes, chunk):
        if not undecided.size:
            break
        part = batch.states[start : start + chunk][:, :, undecided]
        moves = (_fold(part, np.maximum) - _fold(part, np.minimum) > 1e-9).any(axis=0)
        moving += undecided[moves].tolist()
        undecided = undecided[~moves]
    keep = sorted(moving)
    if not keep:
        keep = [i for i in range(len(batch.state_names)) if i != batch.gripper_channel] or [0]
    return np.asarray(keep, dtype=np.int64)


def make_segments(
    batch: EpisodeBatch,
    phase: Phase | None,
    rows: slice | np.ndarray = slice(None),
    context: DatasetContext | None = None,
) -> Segments:
    """The segments of `phase` (None: the whole truncated trajectory) for episodes `rows`.

    `context` defaults to that of the whole batch; pass one when building the segments
    chunk by chunk so that its references are computed once.
    """
    bounds = batch.bounds[rows]
    num = bounds.shape[0]
    if phase is None:
        start = np.zeros(num, dtype=np.int64)
        stop = np.full(num, batch.horizon, dtype=np.int64)
        source = batch.lengths[rows]
    else:
        start, stop = bounds[:, phase, 0], bounds[:, phase, 1]
        source = stop - start
    length = np.maximum(stop - start, 0)
    width = max(int(length.max()) if num else 1, 1)
    if (start == 0).all() and (length == batch.horizon).all():
        # The whole trajectory: a view, no copy.
        states, actions = batch.states[rows], batch.actions[rows]
        gripper = None if batch.gripper is None else batch.gripper[rows]
    else:
        frame = np.arange(width)[None, :]
        valid = frame < length[:, None]
        idx = np.minimum(start[:, None] + frame, batch.horizon - 1)
        ep = np.arange(num)[:, None]
        states, actions = batch.states[rows][ep, idx], batch.actions[rows][ep, idx]
        states[~valid] = 0.0
        actions[~valid] = 0.0
        gripper = None
        if batch.gripper is not None:
            gripper = batch.gripper[rows][ep, idx]
            gripper[~valid] = 0.0
    return Segments(
        states=states,
        actions=actions,
        length=length.astype(np.int64),
        source_length=np.asarray(source, dtype=np.int64),
        gripper_channel=batch.gripper_channel,
        fps=batch.fps,
        context=dataset_context(batch, phase) if context is None else context,
        gripper=gripper,
    )


class Metric:
    """Scores a batch of segments; higher is a better episode. A segment with no frames
    scores NaN.

    An unfitted metric implements `score(segments)` and needs nothing but the segments
    (and their dataset-wide `context`), so it can score any chunk of episodes alone.

    A fitted metric (`fitted = True`) learns from the dataset being curated, unsupervised.
    It implements `describe(segments)`, a fixed-size description of each segment (a row of
    NaN for an empty one) that can be computed chunk by chunk; `fit(descriptions)`, which
    learns from every episode's description and returns self (what it learns ends in an
    underscore); and `score_described(descriptions)`, which scores them all in one call.
    """

    name: str = ""
    fitted: bool = False
    needs_gripper: bool = False

    def score(self, segments: Segments) -> np.ndarray:
        if not self.fitted:
            raise NotImplementedError
        return self.score_described(self.describe(segments))

    def describe(self, segments: Segments) -> np.ndarray:
        raise NotImplementedError

    def fit(self, descriptions: np.ndarray) -> "Metric":
        return self

    def score_described(self, descriptions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def fit_score(self, segments: Segments) -> np.ndarray:
        """Fit on `segments` (when fitted) and score them."""
        if not self.fitted:
            return self.score(segments)
        descriptions = self.describe(segments)
        return self.fit(descriptions).score_described(descriptions)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def empty_to_nan(scores: np.ndarray, segments: Segments) -> np.ndarray:
    return np.where(segments.length > 0, scores, np.nan)


def nan_rows(descriptions: np.ndarray, segments: Segments) -> np.ndarray:
    """`descriptions` with the rows of empty segments set to NaN."""
    return np.where((segments.length > 0)[:, None], descriptions, np.nan)


def described_rows(descriptions: np.ndarray) -> np.ndarray:
    """Mask of the rows that describe a non-empty segment."""
    return np.isfinite(descriptions).all(axis=1)
