"""Task phases of a pick-and-place episode and how to find them.

An episode passes through four sequential phases: PREGRASP (approach and position above
the object), DESCEND (down to the grasp pose), LIFT (close the gripper and lift) and
TRANSPORT (carry to the target and release). Phases come from per-frame labels when a
dataset records them, otherwise from gripper-state transitions.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np


class Phase(IntEnum):
    PREGRASP = 0
    DESCEND = 1
    LIFT = 2
    TRANSPORT = 3


PHASE_NAMES: tuple[str, ...] = tuple(p.name for p in Phase)
# The per-frame phase-index feature (int64, shape (1,)) that datasets, policies and copies use.
PHASE_KEY = "observation.phase"
NUM_PHASES = len(Phase)


class PhaseSegmentationError(ValueError):
    """The phases of an episode could not be found."""


def parse_phase(name: str | int | Phase) -> Phase:
    """Return the `Phase` named by `name` (case-insensitive) or by its index."""
    if isinstance(name, Phase):
        return name
    if isinstance(name, (int, np.integer)):
        if not 0 <= int(name) < NUM_PHASES:
            raise ValueError(f"Phase index {name} is outside 0..{NUM_PHASES - 1} ({', '.join(PHASE_NAMES)}).")
        return Phase(int(name))
    key = str(name).strip().upper()
    if key not in Phase.__members__:
        raise ValueError(f"Unknown phase {name!r}. Phases are: {', '.join(PHASE_NAMES)}.")
    return Phase[key]


def bounds_from_labels(labels: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Phase boundaries from per-frame phase labels.

    Args:
        labels: int array (E, T) of phase indices; frames at or beyond an episode's length
            are ignored.
        lengths: int array (E,) of valid frames per episode.

    Returns:
        int array (E, NUM_PHASES, 2) of [start, stop) frame indices per phase. A phase that
        has no frame in the episode gets start == stop (an empty segment).
    """
    labels = np.asarray(labels)
    lengths = np.asarray(lengths)
    num_eps, horizon = labels.shape
    valid = np.arange(horizon)[None, :] < lengths[:, None]
    bad = valid & ((labels < 0) | (labels >= NUM_PHASES))
    if bad.any():
        ep = int(np.nonzero(bad.any(axis=1))[0][0])
        value = labels[ep][bad[ep]][0]
        raise PhaseSegmentationError(
            f"Phase label {value} in episode row {ep} is outside 0..{NUM_PHASES - 1} "
            f"({', '.join(PHASE_NAMES)}). Fix the labels or pass phase_key=None to segment "
            "from gripper transitions."
        )
    # Labels are sequential, so a phase spans from its first to one past its last frame.
    if np.any(valid[:, 1:] & (labels[:, 1:] < labels[:, :-1])):
        ep = int(np.nonzero((valid[:, 1:] & (labels[:, 1:] < labels[:, :-1])).any(axis=1))[0][0])
        raise PhaseSegmentationError(
            f"Phase labels of episode row {ep} go backwards; phases must be sequential "
            f"({' -> '.join(PHASE_NAMES)}). Pass phase_key=None to segment from gripper transitions."
        )
    bounds = np.zeros((num_eps, NUM_PHASES, 2), dtype=np.int64)
    frame = np.arange(horizon)
    for phase in Phase:
        inside = valid & (labels == phase)
        present = inside.any(axis=1)
        first = np.where(inside, frame, horizon).min(axis=1)
        last = np.where(inside, frame, -1).max(axis=1) + 1
        bounds[:, phase, 0] = np.where(present, first, 0)
        bounds[:, phase, 1] = np.where(present, last, 0)
    # Give an absent phase an empty segment at the position where it would have been.
    for phase in range(1, NUM_PHASES):
        empty = bounds[:, phase, 1] <= bounds[:, phase, 0]
        prev_stop = bounds[:, phase - 1, 1]
        bounds[empty, phase, 0] = prev_stop[empty]
        bounds[empty, phase, 1] = prev_stop[empty]
    return bounds


CLOSED_TOLERANCE = 0.1  # of the gripper's range: how far a reading must move to count
OPEN_BAND = 0.25  # of an episode's range: readings this close to its widest count as open
NOISE_MULTIPLE = 20  # a gripper's range must exceed this many median frame-to-frame steps


def gripper_closed(
    gripper: np.ndarray, open_level: float | np.ndarray, span: float, hold_level: float | None = None
) -> np.ndarray:
    """Which gripper readings are closed.

    Without `hold_level` (a gripper that starts open): readings further than
    CLOSED_TOLERANCE of the dataset's range from the open reading. Closed is "away from
    open", not "past the midpoint": a gripper holding a wide object (a soup can) stops far
    above the midpoint of its range, yet it is holding.

    With `hold_level` (the typical reading while holding the object, known when episodes
    start closed at rest and the rest reading says nothing about the grasp): readings on
    the hold side of the midpoint between open and hold. A release that opens less wide
    than the approach (an SO-101 opens to 30-39 to approach, 25-30 to release, and holds at
    10-11) is then open, as it is.
    """
    gripper = np.asarray(gripper)
    if hold_level is None or not np.isfinite(hold_level):
        return np.abs(gripper - open_level) > CLOSED_TOLERANCE * span
    middle = 0.5 * (open_level + hold_level)
    return (gripper - middle) * np.sign(hold_level - open_level) > 0


def _debounce(closed: np.ndarray, min_run: int) -> np.ndarray:
    """Remove gripper chatter: runs shorter than `min_run` frames take their predecessor's value."""
    out = closed.copy()
    if min_run <= 1 or out.size == 0:
        return out
    changes = np.flatnonzero(np.diff(out.astype(np.int8))) + 1
    starts = np.concatenate([[0], changes])
    stops = np.concatenate([changes, [out.size]])
    for i, (a, b) in enumerate(zip(starts, stops)):
        if b - a < min_run and i > 0:
            out[a:b] = out[a - 1]
    return out


def _first_sustained(mask: np.ndarray, min_run: int) -> int | None:
    """The first frame of the first run of at least `min_run` True frames (a run cut short
    by the episode's end counts), or None."""
    if not mask.any():
        return None
    changes = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    starts = np.concatenate([[0], changes])
    stops = np.concatenate([changes, [mask.size]])
    for a, b in zip(starts, stops):
        if mask[a] and (b - a >= min_run or b == mask.size):
            return int(a)
    return None


@dataclass
class GripperSegmentation:
    """Phases found from the gripper signal, one row per episode.

    Attributes:
        bounds: (E, NUM_PHASES, 2) [start, stop) frames; all zero for an unsegmented episode.
        grasp: (E,) frame of the grasp (the closing that follows an opening), -1 when none.
        release: (E,) frame of the release (the next opening), -1 when none.
        reason: (E,) why an episode has no phases ("" when it has them).
        start_closed: (E,) whether the episode starts on the closed side of its range.
        open_level / hold_level: (E,) the reading just before the grasp (the widest since
            the approach opening) and the median reading while holding (NaN when none).
        open_high: whether larger readings mean more open (the convention used).
    """

    bounds: np.ndarray
    grasp: np.ndarray
    release: np.ndarray
    reason: np.ndarray
    start_closed: np.ndarray
    open_level: np.ndarray
    hold_level: np.ndarray
    open_high: bool

    @property
    def segmented(self) -> np.ndarray:
        return self.reason == ""


def _segment_one(g: np.ndarray, floor: float, min_run: int, descend_frames: int | None):
    """(bounds, grasp, release, reason, start_closed, open_level, hold_level) of one
    episode whose gripper reads larger when more open."""
    n = g.size
    nothing = np.zeros((NUM_PHASES, 2), dtype=np.int64)
    if n < 4:
        return nothing, -1, -1, "the episode is too short to find phases", False, np.nan, np.nan
    hi, lo = float(g.max()), float(g.min())
    span = hi - lo
    start_closed = bool(np.median(g[: max(1, min_run)]) < lo + 0.5 * span)
    # A gripper moves when its range stands out of the frame-to-frame noise (a resting
    # gripper's jitter spans a few noise steps, a grasp tens of them).
    noise = float(np.median(np.abs(np.diff(g))))
    if span <= max(floor, NOISE_MULTIPLE * noise, 1e-9):
        return nothing, -1, -1, "the gripper never moves", start_closed, np.nan, np.nan
    move = CLOSED_TOLERANCE * span
    # 1. The first sustained opening: readings near the episode's widest.
    opened = _first_sustained(_debounce(g >= hi - OPEN_BAND * span, min_run), min_run)
    if opened is None:
        return nothing, -1, -1, "the gripper never opens", start_closed, np.nan, np.nan
    # 2. The grasp: the first sustained closing after it, by more than a tenth of the
    #    range below the widest reading since the opening (a hold may stop far from shut).
    widest = np.maximum.accumulate(g[opened:])
    rel = _first_sustained(_debounce(g[opened:] < widest - move, min_run), min_run)
    if rel is None:
        return nothing, -1, -1, "the gripper never closes after opening", start_closed, np.nan, np.nan
    grasp = opened + rel
    open_level = float(widest[rel])
    # 3. The release: the next sustained opening, by more than a tenth of the range above
    #    the narrowest reading since the grasp.
    narrowest = np.minimum.accumulate(g[grasp:])
    rel = _first_sustained(_debounce(g[grasp:] > narrowest + move, min_run), min_run)
    if rel is None:
        return nothing, grasp, -1, "the gripper never re-opens after closing", start_closed, open_level, np.nan
    release = grasp + rel
    hold = g[grasp:release]
    hold_level = float(np.median(hold[len(hold) // 3 :]))  # after the fingers settle
    if grasp < 2 or release - grasp < 2:
        return (
            nothing,
            grasp,
            release,
            "the grasp is too close to the episode's start",
            start_closed,
            open_level,
            hold_level,
        )
    d = descend_frames if descend_frames is not None else max(1, grasp // 10)
    d = int(min(max(d, 1), grasp - 1))
    lift_len = descend_frames if descend_frames is not None else max(1, (release - grasp) // 2)
    lift_stop = min(grasp + max(1, lift_len), release, n - 1)
    bounds = np.array([(0, grasp - d), (grasp - d, grasp), (grasp, lift_stop), (lift_stop, n)], dtype=np.int64)
    return bounds, grasp, release, "", start_closed, open_level, hold_level


def segment_gripper(
    gripper: list[np.ndarray] | np.ndarray,
    lengths: np.ndarray | None = None,
    *,
    descend_frames: int | None = None,
    min_run: int = 3,
    open_high: bool | None = None,
) -> GripperSegmentation:
    """Phases from the gripper signal, for datasets without phase labels.

    Each episode is read from its whole signal, not its first frames: a gripper may start
    open (a scripted pick) or closed at rest (a leader-follower arm such as the SO-101,
    which rests closed, opens to approach, closes on the object and holds, opens to
    release, and returns to rest). The grasp is the first sustained closing that follows
    the first sustained opening (readings within a quarter of the episode's range of its
    widest), by more than a tenth of the range; it may stop well short of fully closed.
    The release is the next sustained opening, by more than a tenth of the range above the
    held reading. What happens after the release (a return to rest) is ignored.

    LIFT starts at the grasp and ends after `descend_frames` frames or at the midpoint
    between grasp and release, whichever is earlier; DESCEND is the stretch of
    `descend_frames` frames before the grasp (default: a tenth of the pre-grasp part, at
    least one frame); PREGRASP is everything before; TRANSPORT everything after. Runs
    shorter than `min_run` frames are chatter.

    An episode whose phases cannot be found (the gripper never moves, never closes after
    opening, never re-opens) is not an error: its bounds are all zero and `reason` says
    why, so that the curator can rank it last.

    Args:
        gripper: one float array per episode, or an (E, T) array with `lengths`.
        lengths: valid frames per episode when `gripper` is an (E, T) array.
        open_high: whether larger readings mean more open. Default: larger is open (a
            finger opening, SO-101's `gripper.pos`), unless fewer than half the episodes
            segment that way and more segment the other way.

    Returns:
        A `GripperSegmentation`.
    """
    if isinstance(gripper, np.ndarray) and gripper.ndim == 2:
        n = np.full(gripper.shape[0], gripper.shape[1]) if lengths is None else np.asarray(lengths)
        signals = [np.asarray(gripper[e, : int(n[e])], dtype=np.float64) for e in range(gripper.shape[0])]
    else:
        signals = [np.asarray(g, dtype=np.float64) for g in gripper]
    spans = [float(np.ptp(g)) if g.size else 0.0 for g in signals]
    # An episode whose gripper moves less than a tenth of the typical episode's does not move.
    floor = CLOSED_TOLERANCE * float(np.median(spans)) if spans else 0.0

    def run(high: bool) -> GripperSegmentation:
        rows = [_segment_one(g if high else -g, floor, min_run, descend_frames) for g in signals]
        sign = 1.0 if high else -1.0
        return GripperSegmentation(
            bounds=np.stack([r[0] for r in rows]) if rows else np.zeros((0, NUM_PHASES, 2), np.int64),
            grasp=np.array([r[1] for r in rows], dtype=np.int64),
            release=np.array([r[2] for r in rows], dtype=np.int64),
            reason=np.array([r[3] for r in rows], dtype=object),
            start_closed=np.array([r[4] for r in rows], dtype=bool),
            open_level=sign * np.array([r[5] for r in rows], dtype=np.float64),
            hold_level=sign * np.array([r[6] for r in rows], dtype=np.float64),
            open_high=high,
        )

    if open_high is not None:
        return run(open_high)
    high = run(True)
    if 2 * high.segmented.sum() >= len(signals):
        return high
    low = run(False)
    return low if low.segmented.sum() > high.segmented.sum() else high


def phase_masks(bounds: np.ndarray, horizon: int) -> np.ndarray:
    """Boolean masks (E, NUM_PHASES, T) of the frames inside each phase."""
    frame = np.arange(horizon)[None, None, :]
    return (frame >= bounds[..., 0:1]) & (frame < bounds[..., 1:2])


def labels_from_bounds(bounds: np.ndarray, horizon: int) -> np.ndarray:
    """Per-frame phase indices (E, T) from boundaries; frames outside every phase get -1."""
    masks = phase_masks(bounds, horizon)
    labels = np.full(masks.shape[::2], -1, dtype=np.int64)
    for phase in Phase:
        labels[masks[:, phase]] = phase
    return labels


class GripperPhaseTracker:
    """The phase of a running episode from the gripper reading alone, frame by frame: what a
    phase-conditioned policy needs at deployment on a robot that records no phase.

    It applies `segment_gripper`'s rules causally, with the dataset's levels in place of
    the episode's own (unknown until it ends): PREGRASP until the gripper has opened
    (within a quarter of the range of the dataset's open reading) and then closed by more
    than a tenth of the range for `min_run` frames; LIFT from then for `lift_frames`
    frames, or until the gripper re-opens; TRANSPORT after. DESCEND is defined offline as
    the stretch just before the grasp, which is known only once the grasp has happened, so
    the tracker never reports it (those frames read PREGRASP), and it reports the grasp
    `min_run - 1` frames after `segment_gripper` puts it.

    Args:
        open_level: the dataset's open reading; hold_level is not needed.
        span: the typical range of an episode's readings.
        lift_frames: LIFT's typical length in the training data.
        open_high: whether larger readings mean more open.
    """

    def __init__(self, open_level: float, span: float, lift_frames: int, *, min_run: int = 3, open_high: bool = True):
        self.sign = 1.0 if open_high else -1.0
        self.open_level = self.sign * float(open_level)
        self.span = float(span)
        self.lift_frames = max(1, int(lift_frames))
        self.min_run = int(min_run)
        self.reset()

    @classmethod
    def from_batch(cls, batch) -> "GripperPhaseTracker":
        """The tracker for episodes like those of an `EpisodeBatch` read without labels."""
        levels = (batch.meta or {}).get("gripper_levels") or {}
        if batch.gripper_full is None or not levels or not batch.segmented.any():
            raise PhaseSegmentationError(
                "The tracker needs a dataset whose phases were found from its gripper (no labels, a gripper "
                "channel, at least one segmented episode)."
            )
        ok = np.flatnonzero(batch.segmented)
        spans = [float(np.ptp(batch.gripper_full[i])) for i in ok]
        lift = batch.full_bounds[ok, Phase.LIFT, 1] - batch.full_bounds[ok, Phase.LIFT, 0]
        return cls(levels["open"], float(np.median(spans)), int(np.median(lift)), open_high=levels["open_high"])

    def reset(self) -> None:
        """Start a new episode."""
        self.phase = Phase.PREGRASP
        self._opened = False
        self._run = 0
        self._extreme = -np.inf
        self._in_phase = 0

    def update(self, reading: float) -> Phase:
        """Advance by one frame; returns the frame's phase."""
        g = self.sign * float(reading)
        move = CLOSED_TOLERANCE * self.span
        if self.phase == Phase.PREGRASP:
            if not self._opened:
                self._run = self._run + 1 if g >= self.open_level - OPEN_BAND * self.span else 0
                if self._run >= self.min_run:
                    self._opened, self._run, self._extreme = True, 0, g
            else:
                self._extreme = max(self._extreme, g)
                self._run = self._run + 1 if g < self._extreme - move else 0
                if self._run >= self.min_run:
                    self.phase, self._run, self._in_phase, self._extreme = Phase.LIFT, 0, 0, g
        elif self.phase == Phase.LIFT:
            self._in_phase += 1
            self._extreme = min(self._extreme, g)
            self._run = self._run + 1 if g > self._extreme + move else 0
            if self._in_phase >= self.lift_frames or self._run >= self.min_run:
                self.phase = Phase.TRANSPORT
        return self.phase
