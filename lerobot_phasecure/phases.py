"""Task phases of a pick-and-place episode and how to find them.

An episode passes through four sequential phases: PREGRASP (approach and position above
the object), DESCEND (down to the grasp pose), LIFT (close the gripper and lift) and
TRANSPORT (carry to the target and release). Phases come from per-frame labels when a
dataset records them, otherwise from gripper-state transitions.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Phase(IntEnum):
    PREGRASP = 0
    DESCEND = 1
    LIFT = 2
    TRANSPORT = 3


PHASE_NAMES: tuple[str, ...] = tuple(p.name for p in Phase)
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


CLOSED_TOLERANCE = 0.1  # of the gripper's range: how far from open counts as closed


def gripper_closed(gripper: np.ndarray, open_level: float | np.ndarray, span: float) -> np.ndarray:
    """Which gripper readings are closed: those further than CLOSED_TOLERANCE of the
    dataset's range from the open reading.

    Closed is "away from open", not "past the midpoint": a gripper holding a wide object
    (a soup can) stops far above the midpoint of its range, yet it is holding.
    """
    return np.abs(np.asarray(gripper) - open_level) > CLOSED_TOLERANCE * span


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


def bounds_from_gripper(
    gripper: np.ndarray,
    lengths: np.ndarray,
    *,
    descend_frames: int | None = None,
    min_run: int = 3,
    closed_is_high: bool | None = None,
) -> np.ndarray:
    """Phase boundaries from the gripper channel, for datasets without phase labels.

    The first sustained close marks the grasp (start of LIFT); the first sustained re-open
    after it marks the release, which lies in TRANSPORT. LIFT ends when the gripper has been closed for `descend_frames` frames or
    at the midpoint between grasp and release, whichever is earlier. DESCEND is the stretch
    of `descend_frames` frames before the grasp (default: a tenth of the pre-grasp part, at
    least one frame). Runs shorter than `min_run` frames are treated as chatter.

    Args:
        gripper: float array (E, T), the gripper channel (any units).
        lengths: int array (E,) of valid frames.
        closed_is_high: whether larger values mean closed. Default: decided per episode,
            taking the reading at the episode's first frames as open (a pick starts open)
            and any reading further than a tenth of the range from it as closed.

    Returns:
        int array (E, NUM_PHASES, 2) as in `bounds_from_labels`.

    Raises:
        PhaseSegmentationError: when an episode has no grasp (the gripper never closes).
    """
    gripper = np.asarray(gripper, dtype=np.float64)
    lengths = np.asarray(lengths)
    num_eps = gripper.shape[0]
    bounds = np.zeros((num_eps, NUM_PHASES, 2), dtype=np.int64)
    finite = np.isfinite(gripper)
    lo = np.nanmin(np.where(finite, gripper, np.nan))
    hi = np.nanmax(np.where(finite, gripper, np.nan))
    if not np.isfinite(lo) or hi - lo < 1e-9:
        raise PhaseSegmentationError(
            "The gripper channel never moves, so the grasp cannot be found. Pass phase_key= "
            "with per-frame phase labels, or gripper_channel= naming the right state channel."
        )
    span = hi - lo
    for e in range(num_eps):
        n = int(lengths[e])
        g = gripper[e, :n]
        if closed_is_high is None:
            # A pick starts open: the first frames' reading is this episode's open level.
            closed = gripper_closed(g, np.median(g[: max(1, min_run)]), span)
        else:
            closed = g > hi - CLOSED_TOLERANCE * span if closed_is_high else g < lo + CLOSED_TOLERANCE * span
        closed = _debounce(closed, min_run)
        close_at = np.flatnonzero(closed)
        if close_at.size == 0:
            raise PhaseSegmentationError(
                f"Episode row {e}: the gripper never closes, so the grasp cannot be found. "
                "Pass phase_key= with per-frame phase labels, or gripper_channel= naming the "
                "gripper state channel."
            )
        grasp = int(close_at[0])
        reopen = np.flatnonzero(~closed[grasp:])
        release = grasp + int(reopen[0]) if reopen.size else n
        pre = max(grasp, 1)
        d = descend_frames if descend_frames is not None else max(1, pre // 10)
        d = int(min(max(d, 1), pre - 1)) if pre > 1 else 0
        descend_start = grasp - d
        lift_len = descend_frames if descend_frames is not None else max(1, (release - grasp) // 2)
        lift_stop = min(grasp + max(1, lift_len), max(grasp + 1, release))
        lift_stop = min(lift_stop, n)
        bounds[e, 0] = (0, descend_start)
        bounds[e, 1] = (descend_start, grasp)
        bounds[e, 2] = (grasp, lift_stop)
        bounds[e, 3] = (lift_stop, n)
    return bounds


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
