"""Task configurations: one JSON file per task under `lerobot_phasecure/configs/tasks/`.

A task is a LIBERO pick-and-place problem plus the geometry and timing the scripted expert
needs. Adding a task means writing one more JSON file; nothing in the code names a task.
Every config is validated (fields, suite, task id, object names) before any simulation.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_phasecure.testbed.libero_setup import bddl_object_names, bddl_path

# lerobot_phasecure/configs/tasks/, shipped in the package (this file is lerobot_phasecure/testbed/config.py).
TASKS_DIR = Path(__file__).resolve().parents[1] / "configs" / "tasks"


class TaskConfigError(ValueError):
    """A task config is malformed or names something the LIBERO task does not have."""


@dataclass(frozen=True)
class TaskConfig:
    """One LIBERO pick-and-place task and how the scripted expert solves it.

    Positions and offsets are in metres in the world frame; the expert's targets are all
    expressed relative to the object's initial position or the target's position, so that
    the policy, which observes those relative positions, can imitate every decision.

    Attributes:
        name: short identifier, also the config's file stem (e.g. "libero_object_0").
        suite: LIBERO suite ("libero_object", "libero_spatial", "libero_goal", ...).
        task_id: index of the task inside the suite.
        object: name of the object to pick, as in the task's BDDL file (e.g. "alphabet_soup_1").
        target: name of the object or fixture to place it in or on (e.g. "basket_1").
        horizon: maximum number of control steps of an episode or rollout.
        descend_steps: fixed length of the DESCEND phase, in control steps.
        lift_steps: fixed length of the LIFT phase, in control steps.
        close_fraction: fraction of LIFT spent closing the gripper in place before rising.
        grasp_offset: end-effector grasp pose minus the object's initial position (x, y, z).
        hover_height: height of the pre-grasp pose above the grasp pose; PREGRASP ends there.
        lift_height: how far the end-effector rises during LIFT.
        carry_height: end-effector height above the target's position while transporting.
        release_offset: end-effector release pose minus the target's position (x, y, z).
        position_gain: proportional gain from position error (m) to normalised action.
        max_action: largest magnitude of a normalised xyz action component (<= 1).
        approach_tolerance: distance (m) at which a pose counts as reached.
        settle_steps: steps the expert holds the open gripper at the release pose before
            its episode ends.
        reset_settle_steps: zero-action steps the environment runs inside reset so that
            objects dropped by LIBERO's placement sampler come to rest.
    """

    name: str
    suite: str
    task_id: int
    object: str
    target: str
    horizon: int
    descend_steps: int
    lift_steps: int
    close_fraction: float
    grasp_offset: tuple[float, float, float]
    hover_height: float
    lift_height: float
    carry_height: float
    release_offset: tuple[float, float, float]
    position_gain: float = 10.0
    max_action: float = 1.0
    approach_tolerance: float = 0.01
    settle_steps: int = 15
    reset_settle_steps: int = 10
    # Filled in by validation, not read from the file.
    bddl_file: str = field(default="", compare=False)
    language: str = field(default="", compare=False)

    @property
    def close_steps(self) -> int:
        """Frames at the start of LIFT spent closing the gripper (at least one)."""
        return max(1, min(self.lift_steps - 1, round(self.close_fraction * self.lift_steps)))


_FILE_FIELDS = [f for f in dataclasses.fields(TaskConfig) if f.name not in ("bddl_file", "language")]
_REQUIRED = [f.name for f in _FILE_FIELDS if f.default is dataclasses.MISSING]
_VECTORS = ("grasp_offset", "release_offset")


def _check_values(raw: dict, where: str) -> dict:
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise TaskConfigError(f"{where}: missing field(s) {', '.join(missing)}. Required: {', '.join(_REQUIRED)}.")
    known = {f.name for f in _FILE_FIELDS}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise TaskConfigError(f"{where}: unknown field(s) {', '.join(unknown)}. Known: {', '.join(sorted(known))}.")
    values = dict(raw)
    for key in _VECTORS:
        vec = values[key]
        if not (isinstance(vec, (list, tuple)) and len(vec) == 3 and all(isinstance(v, (int, float)) for v in vec)):
            raise TaskConfigError(f"{where}: {key} must be a list of 3 numbers, got {vec!r}.")
        values[key] = tuple(float(v) for v in vec)
    for key in ("task_id", "horizon", "descend_steps", "lift_steps", "settle_steps", "reset_settle_steps"):
        if not isinstance(values[key], int) or isinstance(values[key], bool):
            raise TaskConfigError(f"{where}: {key} must be an integer, got {values[key]!r}.")
    for key in ("descend_steps", "lift_steps", "horizon"):
        if values[key] < 2:
            raise TaskConfigError(f"{where}: {key} must be at least 2 (no phase may be empty), got {values[key]}.")
    if not 0.0 < float(values["close_fraction"]) < 1.0:
        raise TaskConfigError(f"{where}: close_fraction must lie strictly between 0 and 1.")
    if not 0.0 < float(values["max_action"]) <= 1.0:
        raise TaskConfigError(f"{where}: max_action must lie in (0, 1].")
    for key in ("name", "suite", "object", "target"):
        if not isinstance(values[key], str) or not values[key]:
            raise TaskConfigError(f"{where}: {key} must be a non-empty string.")
    return values


def validate_task(raw: dict, where: str = "task config") -> TaskConfig:
    """Check a raw config dict against the schema and against LIBERO; return the TaskConfig.

    Runs no simulation: the suite and task id are looked up in LIBERO's task map and the
    object names in the task's BDDL file.

    Raises:
        TaskConfigError: with a message naming the offending field.
    """
    values = _check_values(raw, where)
    try:
        bddl_file, language = bddl_path(values["suite"], values["task_id"])
    except ValueError as err:
        raise TaskConfigError(f"{where}: {err}") from None
    names = bddl_object_names(bddl_file)
    for key in ("object", "target"):
        if values[key] not in names:
            raise TaskConfigError(
                f"{where}: {key}={values[key]!r} is not in {values['suite']} task {values['task_id']} "
                f"({language!r}). Its objects are: {', '.join(names)}."
            )
    return TaskConfig(**values, bddl_file=bddl_file, language=language)


def available_tasks() -> list[str]:
    """Names of the task configs in `lerobot_phasecure/configs/tasks/`."""
    return sorted(p.stem for p in TASKS_DIR.glob("*.json"))


def load_task(name_or_path: str | Path) -> TaskConfig:
    """Load and validate a task config by name (a file stem in `lerobot_phasecure/configs/tasks/`) or path."""
    path = Path(name_or_path)
    if path.suffix != ".json":
        path = TASKS_DIR / f"{name_or_path}.json"
    if not path.is_file():
        raise TaskConfigError(
            f"No task config {str(name_or_path)!r} (looked for {path}). Available: {', '.join(available_tasks())}."
        )
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise TaskConfigError(f"{path}: not valid JSON ({err}).") from None
    if not isinstance(raw, dict):
        raise TaskConfigError(f"{path}: the config must be a JSON object.")
    return validate_task(raw, where=str(path))


def task_to_dict(task: TaskConfig) -> dict:
    """The file fields of a TaskConfig, as they would be written to JSON."""
    return {f.name: (list(v) if isinstance(v := getattr(task, f.name), tuple) else v) for f in _FILE_FIELDS}
