"""One closed-loop episode: observe, track the phase, act, step; shared by demo generation
and policy evaluation so both see exactly the same observation frames."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lerobot_phasecure.engine.phases import PHASE_KEY, Phase
from lerobot_phasecure.testbed.env import STATE_INDEX, LiberoPickPlaceEnv, RawObservation, policy_observation
from lerobot_phasecure.testbed.tracker import PhaseTracker

PROGRESS = STATE_INDEX["phase_progress"]


class FailureWatch:
    """Decides that a rollout can no longer succeed, so that it may stop before the horizon.

    A rollout is decided (a failure) once, all at the same frame:
    - the tracker is in TRANSPORT, the last phase, which it never leaves;
    - the gripper closed during LIFT or TRANSPORT and is open again (at least
      `open_fraction` of its opening at reset): the policy has released, and policies
      trained on these demonstrations keep the gripper open after a release;
    - the object has moved less than `rest_motion` (m) per frame for `rest_frames`
      frames, and the end effector is at least `clear_distance` (m) from it (the arm is
      not pushing it);
    - LIBERO's success check has not held (the caller checks it first).
    It is a rule about what the policies do, not a physical certainty; that it changes
    no outcome is measured by `benchmarks/bench_cells.py`, which runs committed cells'
    rollouts to the horizon and counts successes after the decided frame.
    """

    def __init__(
        self,
        *,
        rest_frames: int = 10,
        rest_motion: float = 1e-4,
        open_fraction: float = 0.9,
        clear_distance: float = 0.05,
    ):
        self.rest_frames, self.rest_motion = rest_frames, rest_motion
        self.open_fraction, self.clear_distance = open_fraction, clear_distance
        self._open = 0.0

    def reset(self, first: RawObservation) -> None:
        self._open = self.open_fraction * first.gripper_opening
        self._closed = False
        self._still = 0
        self._previous = first.object_pos

    def update(self, phase: Phase, raw: RawObservation) -> bool:
        """Feed the observation after a step taken in `phase`; True once decided."""
        moved = float(np.linalg.norm(raw.object_pos - self._previous))
        self._previous = raw.object_pos
        if phase < Phase.LIFT:
            return False
        if raw.gripper_opening < self._open:
            self._closed, self._still = True, 0
            return False
        if phase != Phase.TRANSPORT:
            return False
        clear = float(np.linalg.norm(raw.eef_pos - raw.object_pos)) >= self.clear_distance
        self._still = self._still + 1 if (self._closed and moved < self.rest_motion and clear) else 0
        return self._still >= self.rest_frames


@dataclass
class Episode:
    """The frames of one episode.

    Attributes:
        state: float32 (T, len(STATE_NAMES)), the `observation.state` of every frame.
        phase: int64 (T,), the tracked phase of every frame.
        action: float32 (T, 4), the action taken at every frame.
        object_pos: float64 (T, 3), the object's position after every frame (diagnostics).
        success: whether LIBERO's success check held at any step.
        success_at_end: whether it held after the last step.
        seed: the reset seed.
        success_step: the first step (0-based) after which LIBERO's check held, or None.
        decided_step: the first step after which `FailureWatch` called the rollout
            decided, or None (also recorded when the rollout was not stopped there).
        policy_seconds: wall time spent inside the policy's `act`.
    """

    state: np.ndarray
    phase: np.ndarray
    action: np.ndarray
    object_pos: np.ndarray
    success: bool
    success_at_end: bool
    seed: int
    policy_seconds: float = 0.0
    success_step: int | None = None
    decided_step: int | None = None
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.phase)


def run_episode(
    env: LiberoPickPlaceEnv,
    policy,
    seed: int,
    *,
    horizon: int | None = None,
    stop_on_success: bool = True,
    stop_when_done: bool = False,
    stop_when_decided: bool = False,
    record: bool = True,
    action_noise: float = 0.0,
    noise_rng: np.random.Generator | None = None,
) -> Episode:
    """Run `policy` from a seeded reset until success, the policy's `done`, or the horizon.

    Args:
        env: the environment.
        policy: any object with `reset()` and `act(obs) -> action` (4-D numpy); `obs` is the
            dict of `policy_observation` plus "task" (the language instruction).
        seed: the reset seed (placement of the objects).
        horizon: step limit (default: the task's).
        stop_on_success: end at the first step where LIBERO reports success.
        stop_when_done: end once `policy.done` is true (the scripted expert's own end).
        stop_when_decided: end once `FailureWatch` says the rollout can no longer succeed
            (its frame is recorded in `decided_step` either way).
        record: keep every frame (otherwise only the outcome is returned).
        action_noise: standard deviation of Gaussian noise added to the executed xyz
            command (DART-style collection: the policy's own, noise-free action is what is
            recorded, so a demonstration shows corrections from perturbed states).
        noise_rng: generator of that noise (required when action_noise > 0).
    """
    horizon = env.task.horizon if horizon is None else horizon
    tracker = PhaseTracker(env.task)
    raw = env.reset(seed)
    policy.reset()
    watch = FailureWatch()
    watch.reset(raw)
    success_step = decided_step = None
    states, phases, actions, positions = [], [], [], []
    success = False
    ok = False
    policy_seconds = 0.0
    for step in range(horizon):
        obs = policy_observation(raw, 0, 0.0)
        phase, progress = tracker.update(obs["observation.state"])
        obs["observation.state"][PROGRESS] = progress
        obs[PHASE_KEY][0] = int(phase)
        obs["task"] = env.language
        t0 = time.perf_counter()
        action = np.asarray(policy.act(obs), dtype=np.float32).reshape(4)
        policy_seconds += time.perf_counter() - t0
        executed = action
        if action_noise > 0:
            executed = action.copy()
            executed[:3] = np.clip(executed[:3] + noise_rng.normal(0.0, action_noise, 3), -1.0, 1.0)
        raw, ok = env.step(executed)
        if record:
            states.append(obs["observation.state"])
            phases.append(int(phase))
            actions.append(action)
            positions.append(raw.object_pos)
        if ok and success_step is None:
            success_step = step
        success = success or ok
        if not success and decided_step is None and watch.update(phase, raw):
            decided_step = step
        if (
            (stop_on_success and ok)
            or (stop_when_done and getattr(policy, "done", False))
            or (stop_when_decided and decided_step is not None)
        ):
            break
    n_state = len(obs["observation.state"])
    return Episode(
        state=np.asarray(states, dtype=np.float32).reshape(-1, n_state),
        phase=np.asarray(phases, dtype=np.int64),
        action=np.asarray(actions, dtype=np.float32).reshape(-1, 4),
        object_pos=np.asarray(positions, dtype=np.float64).reshape(-1, 3),
        success=bool(success),
        success_at_end=bool(ok),
        seed=int(seed),
        policy_seconds=policy_seconds,
        success_step=success_step,
        decided_step=decided_step,
    )
