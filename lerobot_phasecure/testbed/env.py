"""A state-only LIBERO pick-and-place environment with a 4-D action.

The action is an end-effector xyz delta plus a gripper command, each in [-1, 1]
(robosuite's OSC controller scales xyz by 0.05 m per step; gripper +1 closes, -1 opens).
The wrapper holds the end-effector orientation it had at reset, so the policy never
commands rotation.

Observations are named channels (`RawObservation`); `policy_observation` turns one into
the frame a policy sees, with the same keys and channel order as the generated dataset.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lerobot_phasecure.engine.phases import PHASE_KEY
from lerobot_phasecure.testbed.config import TaskConfig
from lerobot_phasecure.testbed.libero_setup import import_libero

# The channels of `observation.state`, in order. The policy sees only these (and the phase).
STATE_NAMES: list[str] = [
    "eef_x", "eef_y", "eef_z",
    "gripper_opening",
    "object_init_x", "object_init_y", "object_init_z",
    "eef_minus_object_init_x", "eef_minus_object_init_y", "eef_minus_object_init_z",
    "eef_minus_target_x", "eef_minus_target_y", "eef_minus_target_z",
    "phase_progress",
]  # fmt: skip
ACTION_NAMES: list[str] = ["delta_x", "delta_y", "delta_z", "gripper"]
STATE_INDEX = {name: i for i, name in enumerate(STATE_NAMES)}

# robosuite's OSC_POSE default output_max for rotation: a unit action rotates 0.5 rad.
_ROT_SCALE = 0.5
GRIPPER_OPEN = -1.0
GRIPPER_CLOSE = 1.0
# A placement is valid when, after settling, the object moves less than _REST_MOTION (m)
# per step and has tilted less than _MAX_TILT_DEG from the orientation it was placed in.
_REST_MOTION = 1e-3
_MAX_TILT_DEG = 10.0
_MAX_REDRAWS = 20


@dataclass
class RawObservation:
    """What the environment reports after a reset or a step (world frame, metres).

    `object_pos` is the object's current position, used only for diagnostics (for example,
    whether a defect dropped the object); it is not part of the policy's observation.
    """

    eef_pos: np.ndarray
    gripper_opening: float
    object_init_pos: np.ndarray
    target_pos: np.ndarray
    object_pos: np.ndarray


def policy_observation(raw: RawObservation, phase: int, phase_progress: float) -> dict[str, np.ndarray]:
    """The frame a policy sees: `observation.state` (float32, STATE_NAMES) and
    `observation.phase` (int64, shape (1,))."""
    state = np.empty(len(STATE_NAMES), dtype=np.float32)
    state[0:3] = raw.eef_pos
    state[3] = raw.gripper_opening
    state[4:7] = raw.object_init_pos
    state[7:10] = raw.eef_pos - raw.object_init_pos
    state[10:13] = raw.eef_pos - raw.target_pos
    state[13] = phase_progress
    return {"observation.state": state, PHASE_KEY: np.array([phase], dtype=np.int64)}


def _quat2mat(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rotation_to_axis_angle(r: np.ndarray) -> np.ndarray:
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-6:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2.0 * np.sin(angle))
    return axis * angle


class LiberoPickPlaceEnv:
    """One LIBERO task, state-only, with seeded resets and a 4-D action.

    Args:
        task: a validated TaskConfig (see `load_task`).
        fast_step: step with `FastStepper` (robosuite's physics and controller arithmetic,
            bit for bit, without its redundant forwards and unread observables); False
            runs robosuite's own `step`.

    Attributes:
        fps: control frequency of the environment (steps per second).
        language: the task's language instruction.
    """

    def __init__(self, task: TaskConfig, *, fast_step: bool = True):
        # LIBERO (optional; configured by import_libero) is imported when an env is built:
        # the task configs and the LeRobot env type import this module without simulating.
        import_libero()
        from libero.libero.envs.env_wrapper import ControlEnv

        self.task = task
        self.language = task.language
        self._env = ControlEnv(
            bddl_file_name=task.bddl_file,
            has_renderer=False,
            has_offscreen_renderer=False,
            use_camera_obs=False,
            hard_reset=False,
            camera_names=[],
            # The wrapper enforces the horizon; robosuite must not end episodes itself.
            horizon=10**6,
            ignore_done=True,
        )
        self.fps = int(self._env.env.control_freq)
        self.fast_step = fast_step
        self._stepper = None
        self._steps = 0
        self.reset_redraws = 0
        self._init_rot: np.ndarray | None = None
        self._object_init: np.ndarray | None = None
        # Seconds spent inside, and calls of, the simulator's step (resets included): for benchmarks.
        self.sim_time = 0.0
        self.sim_steps = 0

    # -- observations ------------------------------------------------------------------
    def _raw(self, obs: dict) -> RawObservation:
        q = obs["robot0_gripper_qpos"]
        return RawObservation(
            eef_pos=np.asarray(obs["robot0_eef_pos"], dtype=np.float64).copy(),
            gripper_opening=float(q[0] - q[1]),
            object_init_pos=self._object_init.copy(),
            target_pos=np.asarray(self._target_pos(obs), dtype=np.float64).copy(),
            object_pos=np.asarray(obs[f"{self.task.object}_pos"], dtype=np.float64).copy(),
        )

    def _target_pos(self, obs: dict) -> np.ndarray:
        key = f"{self.task.target}_pos"
        if key in obs:
            return np.asarray(obs[key])
        # Fixtures have no observable; read their body position from the simulator.
        sim = self._env.sim
        return np.asarray(sim.data.body_xpos[sim.model.body_name2id(self.task.target + "_main")])

    # -- control ------------------------------------------------------------------------
    def reset(self, seed: int) -> RawObservation:
        """Sample a fresh placement from the task's regions with `seed` and return the first
        observation (after `reset_settle_steps` zero-action steps that let objects settle).

        LIBERO's sampler sometimes drops the object onto a neighbour (it comes to rest
        tilted) or into an overlap that flings it away. Such a placement is re-drawn with
        a sub-seed derived from `seed`, so the outcome stays a function of `seed` alone;
        `self.reset_redraws` counts the re-draws.

        Raises:
            RuntimeError: when no valid placement is found in `_MAX_REDRAWS` draws.
        """
        for redraw in range(_MAX_REDRAWS):
            draw_seed = (
                int(seed) if redraw == 0 else int(np.random.SeedSequence([int(seed), redraw]).generate_state(1)[0])
            )
            obs = self._reset_once(draw_seed)
            if self._placement_ok(obs):
                self.reset_redraws = redraw
                return self._raw(obs)
        raise RuntimeError(f"{self.task.name}: no valid placement for seed {seed} in {_MAX_REDRAWS} draws.")

    def _reset_once(self, seed: int) -> dict:
        # LIBERO's placement samplers draw from numpy's global generator.
        np.random.seed(seed % (2**32))
        obs = self._env.reset()
        # robosuite integrates the gripper command and keeps it across a soft reset; a fresh
        # episode must not inherit the last one's gripper (reproducibility).
        for robot in self._env.env.robots:
            robot.gripper.current_action = np.zeros(robot.gripper.dof)
        if self.fast_step:
            # fast_step imports mujoco and numba (its compiled step): only the fast step needs them.
            from lerobot_phasecure.testbed.fast_step import FastStepper

            inner = self._env.env
            read = [self.task.object] + ([self.task.target] if f"{self.task.target}_pos" in inner._observables else [])
            self._stepper = FastStepper(inner, read)
        self._init_rot = _quat2mat(np.asarray(obs["robot0_eef_quat"]))
        self._object_init = np.asarray(obs[f"{self.task.object}_pos"], dtype=np.float64).copy()
        self._placed_rot = _quat2mat(np.asarray(obs[f"{self.task.object}_quat"]))
        self._steps = 0
        self._last = obs
        previous = obs
        for _ in range(self.task.reset_settle_steps):
            previous = obs
            obs = self._last = self._step_sim(np.zeros(3), GRIPPER_OPEN)
        self._settle_motion = float(
            np.linalg.norm(np.asarray(obs[f"{self.task.object}_pos"]) - np.asarray(previous[f"{self.task.object}_pos"]))
        )
        self._object_init = np.asarray(obs[f"{self.task.object}_pos"], dtype=np.float64).copy()
        return obs

    def _placement_ok(self, obs: dict) -> bool:
        """The object is at rest and has not tipped over while settling (the sampler places
        it in its rest orientation, turned only about the vertical)."""
        change = _quat2mat(np.asarray(obs[f"{self.task.object}_quat"])) @ self._placed_rot.T
        tilt = np.degrees(np.arccos(np.clip(change[2, 2], -1.0, 1.0)))
        return self._settle_motion < _REST_MOTION and tilt < _MAX_TILT_DEG

    def _step_sim(self, delta: np.ndarray, gripper: float) -> dict:
        cur = _quat2mat(np.asarray(self._last["robot0_eef_quat"]))
        rot = np.clip(_rotation_to_axis_angle(self._init_rot @ cur.T) / _ROT_SCALE, -1.0, 1.0)
        action = np.concatenate([np.clip(delta, -1.0, 1.0), rot, [np.clip(gripper, -1.0, 1.0)]])
        t0 = time.perf_counter()
        if self._stepper is not None:
            obs = self._stepper.step(action)
        else:
            obs, _, _, _ = self._env.step(action)
        self.sim_time += time.perf_counter() - t0
        self.sim_steps += 1
        return obs

    def step(self, action: np.ndarray) -> tuple[RawObservation, bool]:
        """Apply a 4-D action (xyz delta, gripper) and return (observation, success)."""
        action = np.asarray(action, dtype=np.float64).reshape(4)
        obs = self._step_sim(action[:3], float(action[3]))
        self._steps += 1
        self._last = obs
        return self._raw(obs), self.success()

    def success(self) -> bool:
        """LIBERO's own success check for the task's goal."""
        return bool(self._env.check_success())

    @property
    def steps(self) -> int:
        return self._steps

    def close(self) -> None:
        self._env.close()
