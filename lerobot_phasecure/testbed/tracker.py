"""Online phase tracker: the current task phase from what the policy observes.

The tracker reads only `observation.state` (end-effector position relative to the object's
initial position); it never looks at the simulator or at the expert. The scripted expert is
driven by the same tracker, so the phase labels recorded in a demonstration are exactly the
phases the tracker reports when it replays that demonstration's observations.

Rules, evaluated once per frame:
- Frame 0 is PREGRASP. PREGRASP ends at the first later frame where the end-effector is
  within `approach_tolerance` of the pre-grasp pose (grasp pose + hover height), or within
  three times that and no longer moving (a policy that stalls just short of the pose).
- DESCEND lasts exactly `descend_steps` frames, LIFT exactly `lift_steps` frames.
- TRANSPORT runs to the end of the episode.
"""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.phases import Phase
from lerobot_phasecure.testbed.config import TaskConfig
from lerobot_phasecure.testbed.env import STATE_INDEX

_REL_OBJ = slice(STATE_INDEX["eef_minus_object_init_x"], STATE_INDEX["eef_minus_object_init_z"] + 1)
# A policy that moves less than this per frame (m) counts as stalled.
_STALL_SPEED = 5e-4


class PhaseTracker:
    """Tracks the phase of one episode frame by frame.

    Args:
        task: the task whose geometry (grasp offset, hover height) and fixed phase lengths
            define the phase boundaries.

    Attributes (after `update`):
        phase: the current Phase.
        step_in_phase: frames already spent in the current phase before this one.
    """

    def __init__(self, task: TaskConfig):
        self.task = task
        self._hover = np.asarray(task.grasp_offset) + np.array([0.0, 0.0, task.hover_height])
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self.phase = Phase.PREGRASP
        self.step_in_phase = -1
        self._frame = -1
        self._prev_rel: np.ndarray | None = None

    def _length(self, phase: Phase) -> int | None:
        return {Phase.DESCEND: self.task.descend_steps, Phase.LIFT: self.task.lift_steps}.get(phase)

    def update(self, state: np.ndarray) -> tuple[Phase, float]:
        """Advance by one frame.

        Args:
            state: the frame's `observation.state` vector (its phase_progress entry is ignored).

        Returns:
            (phase, progress): the frame's phase and, for the fixed-length phases, the
            elapsed fraction step_in_phase / length in [0, 1); 0 in the other phases.
        """
        rel = np.asarray(state[_REL_OBJ], dtype=np.float64)
        self._frame += 1
        self.step_in_phase += 1
        if self.phase == Phase.PREGRASP and self._frame > 0:
            dist = float(np.linalg.norm(rel - self._hover))
            tol = self.task.approach_tolerance
            stalled = self._prev_rel is not None and np.linalg.norm(rel - self._prev_rel) < _STALL_SPEED
            if dist < tol or (dist < 3 * tol and stalled):
                self.phase, self.step_in_phase = Phase.DESCEND, 0
        else:
            length = self._length(self.phase)
            if length is not None and self.step_in_phase >= length:
                self.phase, self.step_in_phase = Phase(self.phase + 1), 0
        self._prev_rel = rel
        length = self._length(self.phase)
        progress = self.step_in_phase / length if length else 0.0
        return self.phase, progress
