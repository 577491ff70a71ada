"""One closed-loop episode: observe, track the phase, act, step; shared by demo generation
and policy evaluation so both see exactly the same observation frames."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from lerobot_phasecure.engine.phases import PHASE_KEY
from lerobot_phasecure.testbed.env import STATE_INDEX, LiberoPickPlaceEnv, policy_observation
from lerobot_phasecure.testbed.tracker import PhaseTracker

PROGRESS = STATE_INDEX["phase_progress"]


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
    states, phases, actions, positions = [], [], [], []
    success = False
    ok = False
    policy_seconds = 0.0
    for _ in range(horizon):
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
        success = success or ok
        if (stop_on_success and ok) or (stop_when_done and getattr(policy, "done", False)):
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
    )
