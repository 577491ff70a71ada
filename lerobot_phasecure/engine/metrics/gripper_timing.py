"""Gripper timing: how long the grasp is held once the gripper closes."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_closing

from lerobot_phasecure.engine.metrics.base import Metric, Segments, empty_to_nan
from lerobot_phasecure.engine.phases import gripper_closed

CHATTER_FRAMES = 3


class GripperTiming(Metric):
    """The longest stretch the gripper stays closed, as a fraction of the segment.

    A pick holds the grasp from the close to the release at the target; a premature
    release (or a grasp that never happens) shortens the held stretch. The score needs no
    labels and no consensus trajectory, so it works when most episodes are defective.

    A reading is closed when it is further than a tenth of the gripper's range from the
    open reading (the one episodes start with), so holding a wide object counts as
    closed; when episodes start closed at rest (an SO-101), when it is nearer the held
    reading than the open one (see `phases.gripper_closed`). Gaps in the closed signal shorter than
    `chatter_frames` frames are ignored.
    """

    name = "gripper_timing"
    needs_gripper = True

    def __init__(self, chatter_frames: int = CHATTER_FRAMES):
        self.chatter_frames = chatter_frames

    def score(self, segments: Segments) -> np.ndarray:
        g = _gripper(segments)
        valid = segments.valid
        ctx = segments.context
        closed = (
            gripper_closed(g, ctx.gripper_open, ctx.gripper_span, ctx.gripper_hold)
            if ctx.gripper_span > 1e-9
            else np.zeros_like(g, bool)
        )
        closed &= valid
        if self.chatter_frames > 1:
            structure = np.ones((1, self.chatter_frames), dtype=bool)
            closed = binary_closing(closed, structure=structure) & valid
        frame = np.arange(closed.shape[1])[None, :]
        last_open = np.maximum.accumulate(np.where(closed, -1, frame), axis=1)
        run = np.where(closed, frame - last_open, 0)
        longest = run.max(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return empty_to_nan(longest / segments.length, segments)


def _gripper(segments: Segments) -> np.ndarray:
    if segments.gripper is None:
        raise ValueError(
            "gripper_timing needs the gripper channel, and no state or action channel is named "
            "like 'gripper'. Pass --dataset.gripper_channel= (index or name) or choose another metric."
        )
    return segments.gripper
