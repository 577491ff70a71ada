"""The scripted pick-and-place expert.

The expert is a policy like any other: `act(obs)` maps the frame a policy sees (the
`observation.state` channels and `observation.phase`) to a 4-D action. Every decision is a
function of that observation, so a behaviour-cloning policy can in principle imitate it:

- PREGRASP: go to the pre-grasp pose, `hover_height` above the grasp pose (both relative to
  the object's initial position), gripper open.
- DESCEND: follow a straight line from the pre-grasp pose to the grasp pose, timed by the
  observed phase progress; gripper open.
- LIFT: close the gripper in place for the first `close_fraction` of the phase, then rise
  by `lift_height`, timed by the observed phase progress.
- TRANSPORT: carry at `carry_height` above the target until above the release pose, go down
  to it, and open the gripper once there (the release is a function of the end-effector's
  position relative to the target).

The phase itself comes from the `PhaseTracker`, which reads the same observation.
"""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.phases import PHASE_KEY, Phase
from lerobot_phasecure.testbed.config import TaskConfig
from lerobot_phasecure.testbed.env import GRIPPER_CLOSE, GRIPPER_OPEN, STATE_INDEX

_I = STATE_INDEX
_REL_OBJ = slice(_I["eef_minus_object_init_x"], _I["eef_minus_object_init_z"] + 1)
_REL_TGT = slice(_I["eef_minus_target_x"], _I["eef_minus_target_z"] + 1)


class ScriptedExpert:
    """The four-phase scripted expert for one task.

    Args:
        task: the task config (geometry, phase lengths, gains).

    Attributes:
        done: True once the expert has held the open gripper at the release pose for
            `settle_steps` frames; its demonstration ends there.
    """

    def __init__(self, task: TaskConfig):
        self.task = task
        self._grasp = np.asarray(task.grasp_offset, dtype=np.float64)
        self._hover = self._grasp + np.array([0.0, 0.0, task.hover_height])
        self._release = np.asarray(task.release_offset, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        self.done = False
        self._released_frames = 0

    def _step_in_phase(self, phase: Phase, progress: float) -> int:
        length = self.task.descend_steps if phase == Phase.DESCEND else self.task.lift_steps
        return int(round(float(progress) * length))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The expert's 4-D action (xyz delta, gripper) for one observation frame."""
        task = self.task
        state = np.asarray(obs["observation.state"], dtype=np.float64)
        phase = Phase(int(np.asarray(obs[PHASE_KEY]).reshape(-1)[0]))
        progress = state[_I["phase_progress"]]
        rel_obj, rel_tgt = state[_REL_OBJ], state[_REL_TGT]
        gripper = GRIPPER_OPEN
        releasing = False
        if phase == Phase.PREGRASP:
            error = self._hover - rel_obj
        elif phase == Phase.DESCEND:
            k = self._step_in_phase(phase, progress)
            alpha = min(1.0, (k + 1) / task.descend_steps)
            error = self._hover + alpha * (self._grasp - self._hover) - rel_obj
        elif phase == Phase.LIFT:
            k = self._step_in_phase(phase, progress)
            close = task.close_steps
            rise = 0.0 if k < close else task.lift_height * min(1.0, (k - close + 1) / (task.lift_steps - close))
            error = self._grasp + np.array([0.0, 0.0, rise]) - rel_obj
            gripper = GRIPPER_CLOSE
        else:
            xy_far = np.linalg.norm(rel_tgt[:2] - self._release[:2]) > 2 * task.approach_tolerance
            goal = self._release.copy()
            if xy_far:
                goal[2] = task.carry_height
            error = goal - rel_tgt
            releasing = (not xy_far) and np.linalg.norm(error) < 2 * task.approach_tolerance
            gripper = GRIPPER_OPEN if releasing else GRIPPER_CLOSE
        self._released_frames = self._released_frames + 1 if releasing else 0
        self.done = self._released_frames >= task.settle_steps
        delta = np.clip(task.position_gain * error, -task.max_action, task.max_action)
        return np.array([*delta, gripper], dtype=np.float32)
