"""Synthetic pick-and-place episodes, for tests, benchmarks and a simulator-free demo.

The episodes are kinematic, not simulated: an end effector moves to an object, descends,
closes the gripper, lifts, carries to a target and opens. The early-release defect opens
the gripper at a uniform point between 30% and 70% of LIFT, as in the LIBERO testbed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_phasecure.phases import Phase

OPEN, CLOSED = 0.04, 0.0  # finger opening (m)
CARTESIAN_NAMES = ["eef_x", "eef_y", "eef_z", "gripper", "object_x", "object_y", "object_z"]
JOINT_NAMES = [
    "shoulder_pan.pos",
    "shoulder_lift.pos",
    "elbow_flex.pos",
    "wrist_flex.pos",
    "wrist_roll.pos",
    "gripper.pos",
]


@dataclass
class SyntheticEpisodes:
    """Episodes as arrays: per-episode lists, because lengths differ."""

    states: list[np.ndarray]
    actions: list[np.ndarray]
    phases: list[np.ndarray]
    defective: np.ndarray
    release_fraction: np.ndarray
    state_names: list[str]
    action_names: list[str]
    fps: int


def make_episodes(
    num_episodes: int,
    *,
    num_defective: int = 0,
    seed: int = 0,
    descend_frames: int = 12,
    lift_frames: int = 16,
    pregrasp_frames: tuple[int, int] = (24, 40),
    transport_frames: tuple[int, int] = (30, 46),
    joint_space: bool = False,
    fps: int = 20,
) -> SyntheticEpisodes:
    """`num_episodes` episodes, `num_defective` of them (chosen at random) with an early
    release. `joint_space` gives an SO-101-like 6-joint state whose last channel is
    `gripper.pos` (in degrees-like units, open = 30, closed = 2)."""
    rng = np.random.default_rng(seed)
    defective = np.zeros(num_episodes, dtype=bool)
    defective[rng.choice(num_episodes, size=num_defective, replace=False)] = True
    release = np.where(defective, rng.uniform(0.3, 0.7, num_episodes), np.nan)
    states, actions, phases = [], [], []
    for e in range(num_episodes):
        n_pre = int(rng.integers(*pregrasp_frames, endpoint=True))
        n_tr = int(rng.integers(*transport_frames, endpoint=True))
        lengths = [n_pre, descend_frames, lift_frames, n_tr]
        phase = np.concatenate([np.full(n, p, dtype=np.int64) for p, n in zip(Phase, lengths)])
        start = rng.normal([0.0, 0.0, 0.25], 0.03)
        obj = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.02])
        target = np.array([0.25, 0.15, 0.05]) + rng.normal(0, 0.01, 3)
        above = obj + [0, 0, 0.12]
        waypoints = [start, above, obj, above, target + [0, 0, 0.1]]
        path = []
        for (a, b), n in zip(zip(waypoints[:-1], waypoints[1:]), lengths):
            s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n, endpoint=False))  # smooth ramp
            path.append(a + s[:, None] * (b - a))
        pos = np.concatenate(path) + rng.normal(0, 0.0015, (len(phase), 3)).cumsum(0) * 0.2
        command = np.where(phase >= Phase.LIFT, 1.0, -1.0)  # +1 close
        lift_start = n_pre + descend_frames
        release_at = len(phase) - max(3, n_tr // 6)  # open at the target
        if defective[e]:
            release_at = lift_start + int(round(release[e] * lift_frames))
        command[release_at:] = -1.0
        grip = np.empty(len(phase))
        g = OPEN
        for t, c in enumerate(command):  # first-order finger response
            goal = CLOSED if c > 0 else OPEN
            g += 0.5 * (goal - g)
            grip[t] = g
        delta = np.diff(pos, axis=0, append=pos[-1:])
        action = np.concatenate([delta, command[:, None]], axis=1).astype(np.float32)
        if joint_space:
            # A smooth, invertible-looking map from Cartesian to 5 joint angles (degrees).
            x, y, z = pos.T
            joints = np.stack(
                [np.degrees(np.arctan2(y, x + 0.3)), 60 * z + 20 * x, -80 * z + 10 * y, 30 * x - 40 * z, 5 * np.sin(3 * x)],
                axis=1,
            )
            gripper = 2.0 + (grip - CLOSED) / (OPEN - CLOSED) * 28.0
            state = np.concatenate([joints, gripper[:, None]], axis=1)
            # Like a leader arm, the action is the commanded joint position.
            action = np.concatenate([joints, gripper[:, None]], axis=1)
        else:
            state = np.concatenate([pos, grip[:, None], np.repeat(obj[None], len(phase), 0)], axis=1)
        states.append(state.astype(np.float32))
        actions.append(action.astype(np.float32))
        phases.append(phase)
    if joint_space:
        state_names, action_names = JOINT_NAMES, JOINT_NAMES
    else:
        state_names, action_names = CARTESIAN_NAMES, ["delta_x", "delta_y", "delta_z", "gripper"]
    return SyntheticEpisodes(states, actions, phases, defective, release, state_names, action_names, fps)


def write_dataset(
    episodes: SyntheticEpisodes,
    root: Path,
    *,
    repo_id: str = "local/synthetic_pick_place",
    with_phase_labels: bool = True,
    task: str = "pick up the object and place it on the target",
    ground_truth: bool = True,
) -> Path:
    """Write `episodes` as a LeRobotDataset v3 at `root` (state-only, no videos), with the
    ground truth in `<root>/phasecure_ground_truth.json` when `ground_truth`."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_phasecure.diagnostics import GROUND_TRUTH_FILE, write_ground_truth

    features = {
        "observation.state": {"dtype": "float32", "shape": (len(episodes.state_names),), "names": episodes.state_names},
        "action": {"dtype": "float32", "shape": (len(episodes.action_names),), "names": episodes.action_names},
    }
    if with_phase_labels:
        features["observation.phase"] = {"dtype": "int64", "shape": (1,), "names": ["phase"]}
    dataset = LeRobotDataset.create(repo_id, episodes.fps, features, root=root, use_videos=False)
    for state, action, phase in zip(episodes.states, episodes.actions, episodes.phases):
        for t in range(len(state)):
            frame = {"observation.state": state[t], "action": action[t], "task": task}
            if with_phase_labels:
                frame["observation.phase"] = phase[t : t + 1]
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    if ground_truth:
        write_ground_truth(
            Path(root),
            [
                {
                    "episode_index": i,
                    "defective": bool(d),
                    "defect": "early_release" if d else None,
                    "release_fraction": None if np.isnan(r) else float(r),
                }
                for i, (d, r) in enumerate(zip(episodes.defective, episodes.release_fraction))
            ],
        )
        assert (Path(root) / GROUND_TRUTH_FILE).is_file()
    return Path(root)
