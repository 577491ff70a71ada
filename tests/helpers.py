"""A small synthetic pick-and-place LeRobotDataset in the testbed's schema, for the policy tests.

`make_synthetic_dataset` writes episodes whose action is a function of what the policy
observes (end-effector minus a per-episode goal, the phase), so a policy can learn it in a
few hundred optimiser steps. Test files import it from here (`from helpers import ...`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_phasecure.engine.phases import Phase

STATE_NAMES = ["ee_x", "ee_y", "ee_z", "gripper", "rel_x", "rel_y", "rel_z"]
ACTION_NAMES = ["delta_x", "delta_y", "delta_z", "gripper"]
PHASE_FRAMES = (12, 6, 6, 12)  # frames per phase, PREGRASP .. TRANSPORT

FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": STATE_NAMES},
    "observation.phase": {"dtype": "int64", "shape": (1,), "names": ["phase"]},
    "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": ACTION_NAMES},
}


def synthetic_episode(rng: np.random.Generator, phase_frames: tuple[int, ...] = PHASE_FRAMES) -> dict[str, np.ndarray]:
    """One episode: move above a random object, descend, close and lift, carry to a target."""
    obj = rng.uniform(-0.2, 0.2, size=3).astype(np.float32)
    obj[2] = 0.0
    target = np.array([0.3, 0.3, 0.1], dtype=np.float32)
    ee = np.array([0.0, 0.0, 0.3], dtype=np.float32) + rng.normal(0, 0.02, 3).astype(np.float32)
    states, phases, actions = [], [], []
    for phase, frames in zip(Phase, phase_frames):
        for _ in range(frames):
            if phase == Phase.PREGRASP:
                goal, grip = obj + np.array([0, 0, 0.15], np.float32), -1.0
            elif phase == Phase.DESCEND:
                goal, grip = obj, -1.0
            elif phase == Phase.LIFT:
                goal, grip = obj + np.array([0, 0, 0.15], np.float32), 1.0
            else:
                goal, grip = target, 1.0
            delta = np.clip((4.0 / frames) * (goal - ee), -0.05, 0.05)
            gripper_state = 0.04 if grip < 0 else 0.0
            states.append(np.concatenate([ee, [gripper_state], ee - obj]).astype(np.float32))
            phases.append([int(phase)])
            actions.append(np.concatenate([delta, [grip]]).astype(np.float32))
            ee = ee + delta
    return {
        "observation.state": np.stack(states),
        "observation.phase": np.asarray(phases, dtype=np.int64),
        "action": np.stack(actions),
    }


def make_synthetic_dataset(
    root: Path,
    num_episodes: int = 6,
    *,
    seed: int = 0,
    features: dict | None = None,
    repo_id: str = "local/phasecure_synthetic",
    phase_offset: int = 0,
    phase_frames: tuple[int, ...] = PHASE_FRAMES,
    state_dim: int = len(STATE_NAMES),
) -> Path:
    """Write `num_episodes` synthetic episodes as a LeRobotDataset under `root`; return `root`.

    `features` replaces the feature schema (to drop a feature in bad-input tests);
    `phase_offset` shifts every phase label (to write labels outside 0..3); `phase_frames`
    sets the frames per phase; `state_dim` pads the state with zero channels.
    """
    from lerobot.datasets import LeRobotDataset

    features = FEATURES if features is None else features
    dataset = LeRobotDataset.create(repo_id, fps=20, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(num_episodes):
        episode = synthetic_episode(rng, phase_frames)
        episode["observation.phase"] = episode["observation.phase"] + phase_offset
        state = episode["observation.state"]
        episode["observation.state"] = np.pad(state, ((0, 0), (0, state_dim - state.shape[1])))
        for t in range(len(episode["action"])):
            frame = {key: episode[key][t] for key in features}
            dataset.add_frame({**frame, "task": "pick the object and place it on the target"})
        dataset.save_episode()
    dataset.finalize()
    return Path(root)
