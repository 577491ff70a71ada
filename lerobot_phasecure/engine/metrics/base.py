"""What every metric shares: the batch of segments it scores, and the metric interface."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lerobot_phasecure.engine.episodes import EpisodeBatch
from lerobot_phasecure.engine.phases import Phase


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
        motion_channels: state channels that move within episodes, gripper excluded.
        fps: sampling rate in Hz.
        context: dataset-wide reference values (gripper threshold, action range, median
            segment length), the same for every chunk of the dataset.
        cache: values derived from these segments that several metrics share.
    """

    states: np.ndarray
    actions: np.ndarray
    length: np.ndarray
    source_length: np.ndarray
    gripper_channel: int | None
    motion_channels: np.ndarray
    fps: float
    context: "DatasetContext"
    gripper: np.ndarray | None = None
    cache: dict = field(default_factory=dict, repr=False)

    @property
    def num(self) -> int:
        return int(self.length.shape[0])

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
        the last valid frame's speed and padding are zero. Computed once per segments."""
        if "speed" in self.cache:
            return self.cache["speed"]
        pos = self.states[:, :, self.motion_channels]
        step = np.zeros(pos.shape[:2])
        if pos.shape[1] > 1:
            delta = np.diff(pos, axis=1).astype(np.float64)
            step[:, :-1] = np.sqrt(np.einsum("eld,eld->el", delta, delta))
        inside = np.arange(pos.shape[1])[None, :] < (self.length[:, None] - 1)
        self.cache["speed"] = np.where(inside, step * self.fps, 0.0)
        return self.cache["speed"]


@dataclass(frozen=True)
class DatasetContext:
    """Dataset-wide references that let a metric score any chunk of episodes alone.

    Attributes:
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

    gripper_open: float
    gripper_span: float
    gripper_hold: float
    action_low: np.ndarray
    action_high: np.ndarray
    median_source_length: float


def action_and_gripper_ranges(batch: EpisodeBatch) -> dict:
    """The parts of `DatasetContext` that do not depend on the segment."""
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
    return {
        "gripper_open": open_level,
        "gripper_span": span,
        "gripper_hold": hold,
        "action_low": batch.actions.min(axis=(0, 1)).astype(np.float64),
        "action_high": batch.actions.max(axis=(0, 1)).astype(np.float64),
    }


def dataset_context(batch: EpisodeBatch, phase: Phase | None, ranges: dict | None = None) -> DatasetContext:
    """The `DatasetContext` of `phase` (None: whole trajectory) over every episode of
    `batch`; pass `ranges` from `action_and_gripper_ranges` to reuse them across phases."""
    if phase is None:
        source = batch.lengths
    else:
        source = batch.bounds[:, phase, 1] - batch.bounds[:, phase, 0]
    ranges = action_and_gripper_ranges(batch) if ranges is None else ranges
    return DatasetContext(**ranges, median_source_length=float(np.median(source)))


def motion_channels(batch: EpisodeBatch) -> np.ndarray:
    """State channels that move within at least one episode, gripper and phase channels
    excluded: positions of the arm, not constants such as an initial object position."""
    spread = batch.states.max(axis=1) - batch.states.min(axis=1)
    moving = (spread > 1e-9).any(axis=0)
    keep = [
        i
        for i, name in enumerate(batch.state_names)
        if moving[i] and i != batch.gripper_channel and "phase" not in name.lower()
    ]
    if not keep:
        keep = [i for i in range(len(batch.state_names)) if i != batch.gripper_channel] or [0]
    return np.asarray(keep, dtype=np.int64)


def make_segments(
    batch: EpisodeBatch,
    phase: Phase | None,
    rows: slice | np.ndarray = slice(None),
    motion: np.ndarray | None = None,
    context: DatasetContext | None = None,
) -> Segments:
    """The segments of `phase` (None: the whole truncated trajectory) for episodes `rows`.

    `motion` and `context` default to those of the whole batch; pass them when building
    the segments chunk by chunk so that they are computed once.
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
        motion_channels=motion_channels(batch) if motion is None else motion,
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
