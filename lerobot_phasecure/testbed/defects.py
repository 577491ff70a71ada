"""Defects: small objects that edit the expert's commands to make a defective demonstration.

A defect sees every frame's observation and the expert's action and returns the action to
execute and record. It draws its random parameters in `reset(rng)` and reports them in
`ground_truth()`, which goes into the dataset's sidecar ground-truth file (never read by
curation). A new defect is one subclass registered with `@register_defect("name")`.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from lerobot_phasecure.engine.phases import PHASE_KEY, Phase
from lerobot_phasecure.testbed.config import TaskConfig
from lerobot_phasecure.testbed.env import GRIPPER_CLOSE, GRIPPER_OPEN, STATE_INDEX

DEFECTS: dict[str, type[Defect]] = {}


def register_defect(name: str):
    """Class decorator: make a Defect subclass available under `name`."""

    def wrap(cls: type[Defect]) -> type[Defect]:
        cls.name = name
        DEFECTS[name] = cls
        return cls

    return wrap


def make_defect(name: str, task: TaskConfig, **params) -> Defect:
    """A new instance of the defect registered as `name`, for `task`; `params` override
    the class's parameters (e.g. `drift_high=0.0`)."""
    if name not in DEFECTS:
        raise ValueError(f"Unknown defect {name!r}. Known defects: {', '.join(sorted(DEFECTS))}.")
    cls = DEFECTS[name]
    defect = cls(task)
    for key, value in params.items():
        if (
            key.startswith("_")
            or not isinstance(getattr(cls, key, None), (int, float))
            or isinstance(getattr(cls, key), bool)
        ):
            known = sorted(k for k, v in vars(cls).items() if not k.startswith("_") and isinstance(v, float))
            raise ValueError(f"Defect {name!r} has no parameter {key!r}; its parameters are {known}.")
        setattr(defect, key, value)
    return defect


def _phase_and_step(obs: dict[str, np.ndarray], task: TaskConfig) -> tuple[Phase, int]:
    phase = Phase(int(np.asarray(obs[PHASE_KEY]).reshape(-1)[0]))
    progress = float(obs["observation.state"][STATE_INDEX["phase_progress"]])
    length = {Phase.DESCEND: task.descend_steps, Phase.LIFT: task.lift_steps}.get(phase, 0)
    return phase, int(round(progress * length))


class Defect:
    """Base class. Subclasses override `reset`, `edit` and `ground_truth`."""

    name: ClassVar[str] = ""
    # True for a defect that always makes the demonstration fail: generation re-draws a
    # defective episode that still succeeds. False for a quality defect (a shaky but
    # possibly successful demonstration): its episodes are kept whatever the outcome, and
    # the outcome is recorded in the ground truth (`success`).
    must_fail: ClassVar[bool] = True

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


@register_defect("missed_grasp")
class MissedGrasp(Defect):
    """The gripper closes during DESCEND, at a uniformly random point between `low` and
    `high` of the phase, before the fingers reach the object: it closes on air, the arm goes
    on with the expert's motion (down to the grasp pose with closed fingers, up, across,
    open) and carries nothing. The signal is in DESCEND's gripper channel.

    Ground truth: `close_fraction`, the drawn point as a fraction of DESCEND, and
    `close_step`, the DESCEND frame at which the gripper closes.
    """

    low: ClassVar[float] = 0.2
    high: ClassVar[float] = 0.6

    def reset(self, rng: np.random.Generator) -> None:
        self.close_fraction = float(rng.uniform(self.low, self.high))
        self.close_step = int(np.floor(self.close_fraction * self.task.descend_steps))

    def edit(self, obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        phase, step = _phase_and_step(obs, self.task)
        if (phase == Phase.DESCEND and step >= self.close_step) or phase in (Phase.LIFT, Phase.TRANSPORT):
            action = action.copy()
            action[3] = GRIPPER_CLOSE
        return action

    def ground_truth(self) -> dict:
        return {"close_fraction": self.close_fraction, "close_step": self.close_step}


@register_defect("tremor")
class Tremor(Defect):
    """A tremor in TRANSPORT: temporally correlated noise on the commanded xyz motion,
    an AR(1) process with correlation `rho` per frame and a stationary standard deviation
    `amplitude` (action units; one unit is robosuite's 5 cm per step), drawn per episode
    between `low` and `high`. A quality defect: the expert's feedback usually still
    delivers the object, so the episode is kept whatever its outcome.

    Ground truth: `amplitude` and `rho`.
    """

    must_fail: ClassVar[bool] = False
    low: ClassVar[float] = 0.3
    high: ClassVar[float] = 0.6
    rho: ClassVar[float] = 0.8

    def reset(self, rng: np.random.Generator) -> None:
        self.amplitude = float(rng.uniform(self.low, self.high))
        self._rng = np.random.default_rng(rng.integers(2**63))
        self._state = np.zeros(3)

    def edit(self, obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        phase, _ = _phase_and_step(obs, self.task)
        if phase != Phase.TRANSPORT:
            return action
        innovation = self._rng.normal(0.0, self.amplitude * np.sqrt(1 - self.rho**2), 3)
        self._state = self.rho * self._state + innovation
        action = action.copy()
        action[:3] = np.clip(action[:3] + self._state, -1.0, 1.0)
        return action

    def ground_truth(self) -> dict:
        return {"amplitude": self.amplitude, "rho": self.rho}


@register_defect("drift_hesitant")
class DriftHesitantGrasp(Defect):
    """A distributed defect: no single phase carries the signal.

    - A slow drift: a constant bias of `drift` action units (drawn between `drift_low`
      and `drift_high`, random horizontal direction) on the commanded motion in PREGRASP,
      DESCEND and TRANSPORT; the expert's feedback turns it into a steady offset of 1.5 to
      2.5 cm, so the approach, the grasp pose and the release pose are all slightly off.
    - A late, hesitant grasp in LIFT: for the first `hesitation` frames of the closing window
      (a fraction between `hesitate_low` and `hesitate_high` of it) the gripper command
      flickers between half-closed and open, so the fingers close while the arm already rises.

    Neither part alone reliably fails; together they do (results/REPORT.md gives the probe;
    tests/test_testbed_defects.py checks the parts and the whole).

    Ground truth: `drift`, `drift_direction` (radians) and `hesitation` (frames).
    """

    drift_low: ClassVar[float] = 0.15
    drift_high: ClassVar[float] = 0.25
    hesitate_low: ClassVar[float] = 1.0
    hesitate_high: ClassVar[float] = 1.5

    def reset(self, rng: np.random.Generator) -> None:
        self.drift = float(rng.uniform(self.drift_low, self.drift_high))
        self.drift_direction = float(rng.uniform(0.0, 2 * np.pi))
        self._bias = self.drift * np.array([np.cos(self.drift_direction), np.sin(self.drift_direction), 0.0])
        window = self.task.close_steps
        self.hesitation = int(np.ceil(rng.uniform(self.hesitate_low, self.hesitate_high) * window))

    def edit(self, obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        phase, step = _phase_and_step(obs, self.task)
        action = action.copy()
        if phase == Phase.LIFT:
            if step < self.hesitation:
                action[3] = 0.0 if step % 3 else GRIPPER_OPEN
        else:
            action[:3] = np.clip(action[:3] + self._bias, -1.0, 1.0)
        return action

    def ground_truth(self) -> dict:
        return {"drift": self.drift, "drift_direction": self.drift_direction, "hesitation": self.hesitation}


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
