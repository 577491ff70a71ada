"""LIBERO's control step without the work nobody reads, with the same physics.

robosuite 1.4's `step` runs, for each of its 25 physics sub-steps, a full `mj_forward`,
the arm controller (whose own update calls `mj_forward` again), `mj_step` (which runs a
third forward internally) and every observable. The controller reads only position- and
velocity-stage quantities (site pose, Jacobians, mass matrix, bias forces), which
MuJoCo's `mj_step1` computes exactly as `mj_forward` does; `mj_step2` then finishes the
same step `mj_step` would. So each sub-step here is `mj_step1`, the same controller
arithmetic (robosuite's own OSC functions on the same inputs), the same gripper update,
and `mj_step2`: the state after a control step is bit-for-bit robosuite's
(`tests/test_fast_step.py` checks it). Observations are sampled with robosuite's own
timing rule (an observable samples on the first sub-step of each sampling period), and
only those the testbed reads are computed.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

# Observables the testbed reads; each is sampled as robosuite samples it.
ROBOT_OBSERVABLES = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")


# Element-wise kernels: +, -, * and comparisons round exactly as NumPy's do (no fast-math,
# so no fused multiply-add); the matrix products stay NumPy's own calls.
@numba.njit(cache=True)
def _gather(jacp, jacr, full_m, a0, j_pos, j_ori, j_full, mass):  # pragma: no cover - jit
    n = j_pos.shape[1]
    for r in range(3):
        for k in range(n):
            j_pos[r, k] = jacp[r, a0 + k]
            j_ori[r, k] = jacr[r, a0 + k]
            j_full[r, k] = jacp[r, a0 + k]
            j_full[3 + r, k] = jacr[r, a0 + k]
    for r in range(n):
        for k in range(n):
            mass[r, k] = full_m[a0 + r, a0 + k]


@numba.njit(cache=True)
def _task_errors(goal_pos, ee_pos, ori_error, ee_pos_vel, ee_ori_vel, kp, kd, force, torque):  # pragma: no cover
    for i in range(3):
        force[i] = (goal_pos[i] - ee_pos[i]) * kp[i] + (-ee_pos_vel[i]) * kd[i]
        torque[i] = ori_error[i] * kp[3 + i] + (-ee_ori_vel[i]) * kd[3 + i]


@numba.njit(cache=True)
def _posture_error(initial, qpos, qvel, kv, out):  # pragma: no cover - jit
    for j in range(out.shape[0]):
        out[j] = 10.0 * (initial[j] - qpos[j]) - kv * qvel[j]


@numba.njit(cache=True)
def _torques(task, bias, null, low, high, torques, ctrl):  # pragma: no cover - jit
    for j in range(torques.shape[0]):
        t = (task[j] + bias[j]) + null[j]
        torques[j] = t
        # np.clip: maximum, then minimum; NaN stays NaN.
        if t < low[j]:
            t = low[j]
        if t > high[j]:
            t = high[j]
        ctrl[j] = t


@numba.njit(cache=True)
def _gripper(current, step, bias, weight, ctrl):  # pragma: no cover - jit
    for j in range(current.shape[0]):
        v = current[j] + step[j]
        if v < -1.0:
            v = -1.0
        if v > 1.0:
            v = 1.0
        current[j] = v
        ctrl[j] = bias[j] + weight[j] * v


def _contiguous(index, what: str) -> slice:
    index = [int(i) for i in index]
    if index != list(range(index[0], index[0] + len(index))):
        raise TypeError(f"the fast step needs the {what} contiguous, got {index}")
    return slice(index[0], index[0] + len(index))


class FastStepper:
    """Steps one robosuite single-arm OSC environment (LIBERO's) exactly as its `step` does.

    Args:
        env: the robosuite environment (``ControlEnv.env``), already reset.
        object_names: objects whose ``{name}_pos`` / ``{name}_quat`` observables are read.

    The controller goal, the gripper's integrated command and the sampling clocks of the
    observables it reads stay where robosuite keeps them. Observables it does not read are
    not updated, so build a new stepper after every reset and do not read the stock
    observation dict after a fast step.

    Raises:
        TypeError: for a set-up other than the one whose arithmetic is replicated here
            (OSC with fixed impedance, uncoupled, delta input, no interpolator; a Panda
            gripper; contiguous arm joints and actuators).
    """

    def __init__(self, env, object_names: list[str]):
        # robosuite is heavy and is imported only by the environment that builds this stepper
        # (after LIBERO's set-up, `libero_setup.import_libero`), so it is not imported above.
        from robosuite.controllers.osc import OperationalSpaceController
        from robosuite.models.grippers.panda_gripper import PandaGripper
        from robosuite.utils.control_utils import opspace_matrices, orientation_error
        from robosuite.utils.observables import NO_CORRUPTION, NO_DELAY, NO_FILTER

        (robot,) = env.robots
        ctrl = robot.controller
        if type(ctrl) is not OperationalSpaceController:
            raise TypeError(f"the fast step supports robosuite's OSC controller only, not {type(ctrl).__name__}")
        if ctrl.impedance_mode != "fixed" or not ctrl.uncoupling or not ctrl.use_delta:
            raise TypeError("the fast step supports the fixed-impedance, uncoupled, delta OSC only")
        if ctrl.interpolator_pos is not None or ctrl.interpolator_ori is not None:
            raise TypeError("the fast step does not support controller interpolators")
        if type(robot.gripper) is not PandaGripper:
            raise TypeError(f"the fast step supports the Panda gripper only, not {type(robot.gripper).__name__}")
        self.env, self.robot, self.ctrl = env, robot, ctrl
        # The jit-compiled functions robosuite's OSC itself calls.
        self._opspace_matrices, self._orientation_error = opspace_matrices, orientation_error
        sim_model = env.sim.model
        self.model = m = sim_model._model
        self.data = d = env.sim.data._data
        self.n_substeps = int(env.control_timestep / env.model_timestep)
        self.site_id = sim_model.site_name2id(ctrl.eef_name)
        if list(ctrl.qpos_index) != list(ctrl.qvel_index):
            raise TypeError("the fast step needs the arm's qpos and qvel indexes equal")
        self._arm = arm = _contiguous(ctrl.qvel_index, "arm joints")
        n_arm = arm.stop - arm.start
        self._full_m = np.zeros((m.nv, m.nv))
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._j_pos = np.empty((3, n_arm), order="F")
        self._j_ori = np.empty((3, n_arm), order="F")
        self._j_full = np.empty((6, n_arm), order="F")
        self._mass = np.empty((n_arm, n_arm), order="F")
        self._force, self._torque, self._posture = np.empty(3), np.empty(3), np.empty(n_arm)
        self._joint_kv = np.sqrt(10) * 2
        self._torque_low, self._torque_high = robot.torque_limits
        grip_actuators = [sim_model.actuator_name2id(a) for a in robot.gripper.actuators]
        ctrl_range = sim_model.actuator_ctrlrange[grip_actuators]
        self._grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self._grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        # Views into MjData's buffers, valid as long as this MjData lives.
        self._qvel = d.qvel
        self._site_pos = d.site_xpos[self.site_id]
        self._site_mat = d.site_xmat[self.site_id].reshape(3, 3)
        self._arm_qpos = d.qpos[arm]
        self._arm_qvel = d.qvel[arm]
        self._arm_bias = d.qfrc_bias[arm]
        self._arm_ctrl = d.ctrl[_contiguous(robot._ref_joint_actuator_indexes, "arm actuators")]
        self._grip_ctrl = d.ctrl[_contiguous(grip_actuators, "gripper actuators")]
        # Observations.
        self._gripper_qpos_index = list(robot._ref_gripper_joint_pos_indexes)
        self._eef_body = sim_model.body_name2id(robot.robot_model.eef_name)
        self._object_bodies = {name: env.obj_body_id[name] for name in object_names}
        self._names = list(ROBOT_OBSERVABLES)
        for name in object_names:
            self._names += [f"{name}_pos", f"{name}_quat"]
        self._observables = [env._observables[n] for n in self._names]
        first = self._observables[0]
        for obs in self._observables:
            if obs._sampling_timestep != first._sampling_timestep or not obs.is_enabled():
                raise TypeError("the fast step needs the observables it reads enabled and on one sampling rate")
            if obs._delayer is not NO_DELAY or obs._corrupter is not NO_CORRUPTION or obs._filter is not NO_FILTER:
                raise TypeError(f"the fast step does not replicate delays, corruption or filters ({obs.name})")

    # -- one physics sub-step's control -----------------------------------------------------
    def _control(self, goal: bool, arm_action: np.ndarray) -> None:
        """What robosuite's Controller.update, OperationalSpaceController.set_goal /
        run_controller (fixed impedance, no interpolator, uncoupled), the torque clip and
        the gripper update compute, in the same operations and order on arrays of the same
        layout, then written to `ctrl`. Runs between `mj_step1` and `mj_step2`."""
        c, d, m = self.ctrl, self.data, self.model
        site = self.site_id
        # Views are read before mj_step2 moves the state; copies only where robosuite keeps them.
        ee_pos, ee_ori = self._site_pos, self._site_mat
        jacp, jacr = self._jacp, self._jacr
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        qvel = self._qvel
        ee_pos_vel = np.dot(jacp, qvel)
        ee_ori_vel = np.dot(jacr, qvel)
        # robosuite's fancy indexing leaves the Jacobians and the mass matrix in Fortran
        # order; LAPACK and the dot products may round differently on another layout.
        j_pos, j_ori, j_full, mass = self._j_pos, self._j_ori, self._j_full, self._mass
        mujoco.mj_fullM(m, d, self._full_m)
        _gather(jacp, jacr, self._full_m, self._arm.start, j_pos, j_ori, j_full, mass)
        if goal:
            # robosuite's own set_goal; its update() is a no-op with new_update False.
            c.ee_pos, c.ee_ori_mat = ee_pos.copy(), ee_ori.copy()
            c.new_update = False
            c.set_goal(arm_action)
        ori_error = self._orientation_error(c.goal_ori, ee_ori)
        force, torque = self._force, self._torque
        _task_errors(c.goal_pos, ee_pos, ori_error, ee_pos_vel, ee_ori_vel, c.kp, c.kd, force, torque)
        _, lambda_pos, lambda_ori, nullspace_matrix = self._opspace_matrices(mass, j_full, j_pos, j_ori)
        decoupled_wrench = np.concatenate((np.dot(lambda_pos, force), np.dot(lambda_ori, torque)))
        task_torques = np.dot(j_full.T, decoupled_wrench)
        # robosuite's nullspace_torques with its default joint_kp=10.
        posture = self._posture
        _posture_error(c.initial_joint, self._arm_qpos, self._arm_qvel, self._joint_kv, posture)
        null_torques = np.dot(nullspace_matrix.transpose(), np.dot(mass, posture))
        # OSC torques plus gravity compensation, then SingleArm.control's clip to the limits.
        c.torques = torques = np.empty_like(null_torques)
        low, high = self._torque_low, self._torque_high
        _torques(task_torques, self._arm_bias, null_torques, low, high, torques, self._arm_ctrl)

    def _sample(self) -> dict[str, np.ndarray]:
        d = self.data
        values = {
            "robot0_eef_pos": np.array(d.site_xpos[self.site_id]),
            "robot0_eef_quat": np.array(d.xquat[self._eef_body])[[1, 2, 3, 0]],
            "robot0_gripper_qpos": np.array([d.qpos[x] for x in self._gripper_qpos_index]),
        }
        for name, body in self._object_bodies.items():
            values[f"{name}_pos"] = np.array(d.xpos[body])
            values[f"{name}_quat"] = np.array(d.xquat[body])[[1, 2, 3, 0]]
        return values

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """One control step with the 7-D OSC_POSE + gripper action; returns the observations
        the testbed reads (the values robosuite's `step` would return for them)."""
        env, ctrl, robot, d, m = self.env, self.ctrl, self.robot, self.data, self.model
        if env.done:
            raise ValueError("executing action in terminated episode")
        action = np.asarray(action)
        env.timestep += 1
        arm_action = action[: ctrl.control_dim]
        gripper_action = action[ctrl.control_dim :]
        gripper = robot.gripper
        grip_ctrl, grip_bias, grip_weight = self._grip_ctrl, self._grip_bias, self._grip_weight
        step_sign = np.array([-1.0, 1.0]) * gripper.speed * np.sign(gripper_action)
        # robosuite rebinds current_action every sub-step; one fresh array per step is updated in place.
        # (a fresh reset leaves a 1-element command that robosuite's sum broadcasts to 2).
        current = np.empty(step_sign.shape)
        current[:] = gripper.current_action
        gripper.current_action = current
        dt = env.model_timestep
        clock = self._observables[0]
        period = clock._sampling_timestep
        elapsed, sampled = clock._time_since_last_sample, clock._sampled
        for obs in self._observables[1:]:
            if obs._time_since_last_sample != elapsed or obs._sampled != sampled:
                raise RuntimeError("observables out of step; the fast step needs them sampled together")
        values = None
        for i in range(self.n_substeps):
            mujoco.mj_step1(m, d)
            self._control(i == 0, arm_action)
            # robosuite's PandaGripper.format_action: the command integrates every sub-step.
            _gripper(current, step_sign, grip_bias, grip_weight, grip_ctrl)
            mujoco.mj_step2(m, d)
            # robosuite's Observable.update, for observables with no delay.
            elapsed += dt
            if not sampled and period - 0.0 >= elapsed:
                values = self._sample()
                sampled = True
            if elapsed >= period:
                elapsed %= period
                sampled = False
        robot.torques = self._arm_ctrl.copy()
        for obs in self._observables:
            obs._time_since_last_sample, obs._sampled = elapsed, sampled
        if values is not None:
            for obs, name in zip(self._observables, self._names, strict=True):
                obs._current_observed_value = values[name]
                env._obs_cache[name] = np.array(values[name])
        env.cur_time += env.control_timestep
        env._post_process()
        return {name: obs._current_observed_value for obs, name in zip(self._observables, self._names, strict=True)}


__all__ = ["FastStepper"]
