"""Defects: small objects that edit the expert's commands to make a defective demonstration.

A defect sees every frame's observation and the expert's action and returns the action to
execute and record. It draws its random parameters in `reset(rng)` and reports them in
`ground_truth()`, which goes into the dataset's sidecar ground-truth file (never read by
curation). A new defect is one subclass registered with `@register_defect("name")`.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from lerobot_phasecure.phases import Phase
from lerobot_phasecure.testbed.config import TaskConfig
from lerobot_phasecure.testbed.env import GRIPPER_OPEN, STATE_INDEX

DEFECTS: dict[str, type[Defect]] = {}


def register_defect(name: str):
    """Class decorator: make a Defect subclass available under `name`."""

    def wrap(cls: type[Defect]) -> type[Defect]:
        cls.name = name
        DEFECTS[name] = cls
        return cls

    return wrap


def make_defect(name: str, task: TaskConfig) -> Defect:
    """A new instance of the defect registered as `name`, for `task`."""
    if name not in DEFECTS:
        raise ValueError(f"Unknown defect {name!r}. Known defects: {', '.join(sorted(DEFECTS))}.")
    return DEFECTS[name](task)


def _phase_and_step(obs: dict[str, np.ndarray], task: TaskConfig) -> tuple[Phase, int]:
    phase = Phase(int(np.asarray(obs["observation.phase"]).reshape(-1)[0]))
    progress = float(obs["observation.state"][STATE_INDEX["phase_progress"]])
    length = {Phase.DESCEND: task.descend_steps, Phase.LIFT: task.lift_steps}.get(phase, 0)
    return phase, int(round(progress * length))


class Defect:
    """Base class. Subclasses override `reset`, `edit` and `ground_truth`."""

    name: ClassVar[str] = ""

    def __init__(self, task: TaskConfig):
        self.task = task

    def reset(self, rng: np.random.Generator) -> None:
        """Draw this episode's random parameters."""

    def edit(self, obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        """Return the action to execute for this frame (the expert proposed `action`)."""
        return action

    def ground_truth(self) -> dict:
        """This episode's defect parameters, as JSON-serialisable values."""
        return {}


@register_defect("early_release")
class EarlyRelease(Defect):
    """The gripper opens during LIFT at a uniformly random point between `low` and `high`
    of the phase and stays open; the arm completes the remaining motion empty-handed.

    Ground truth: `release_fraction`, the drawn point as a fraction of LIFT, and
    `release_step`, the LIFT frame at which the gripper opens.
    """

    low: ClassVar[float] = 0.3
    high: ClassVar[float] = 0.7

    def reset(self, rng: np.random.Generator) -> None:
        self.release_fraction = float(rng.uniform(self.low, self.high))
        self.release_step = int(np.floor(self.release_fraction * self.task.lift_steps))

    def edit(self, obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        phase, step = _phase_and_step(obs, self.task)
        if (phase == Phase.LIFT and step >= self.release_step) or phase == Phase.TRANSPORT:
            action = action.copy()
            action[3] = GRIPPER_OPEN
        return action

    def ground_truth(self) -> dict:
        return {"release_fraction": self.release_fraction, "release_step": self.release_step}


class DefectivePolicy:
    """A policy (the expert) whose commands pass through a defect."""

    def __init__(self, policy, defect: Defect, rng: np.random.Generator):
        self.policy, self.defect, self._rng = policy, defect, rng

    @property
    def done(self) -> bool:
        return bool(getattr(self.policy, "done", False))

    def reset(self) -> None:
        self.policy.reset()
        self.defect.reset(self._rng)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.defect.edit(obs, self.policy.act(obs))
