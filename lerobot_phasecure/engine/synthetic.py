"""Synthetic pick-and-place episodes, for tests, benchmarks and a simulator-free demo.

The episodes are kinematic, not simulated: an end effector moves to an object, descends,
closes the gripper, lifts, carries to a target and opens. The early-release defect opens
the gripper at a uniform point between 30% and 70% of LIFT, as in the LIBERO testbed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_phasecure.engine.diagnostics import GROUND_TRUTH_FILE, write_ground_truth
from lerobot_phasecure.engine.phases import PHASE_KEY, Phase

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
    defect: np.ndarray | None = None  # (E,) defect name per episode, None when clean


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
    gripper_profile: str = "start_open",
    never_grasp: int = 0,
    fps: int = 20,
) -> SyntheticEpisodes:
    """`num_episodes` episodes, `num_defective` of them (chosen at random) with an early
    release. `joint_space` gives an SO-101-like 6-joint state whose last channel is
    `gripper.pos` (in degrees-like units, open = 30, closed = 2).

    `gripper_profile="rest_closed"` (joint space only) makes the gripper behave like a
    real SO-101 follower: it rests closed (2-4) for the first part of PREGRASP, opens to
    30-39 to approach, closes on the object to 10-11 and holds, opens to 25-30 to release,
    and returns to rest (about 2) for the last frames. `never_grasp` further episodes
    (distinct from the defective ones, counted as defective) open to approach and never
    close on the object: a failed attempt that returns to rest at the end.
    """
    if gripper_profile not in ("start_open", "rest_closed"):
        raise ValueError(f"gripper_profile is start_open or rest_closed, not {gripper_profile!r}.")
    if gripper_profile == "rest_closed" and not joint_space:
        raise ValueError("gripper_profile='rest_closed' is an SO-101 profile; pass joint_space=True.")
    rng = np.random.default_rng(seed)
    defective = np.zeros(num_episodes, dtype=bool)
    picked = rng.choice(num_episodes, size=num_defective + never_grasp, replace=False)
    defective[picked] = True
    missed = np.zeros(num_episodes, dtype=bool)
    missed[picked[num_defective:]] = True
    release = np.where(defective & ~missed, rng.uniform(0.3, 0.7, num_episodes), np.nan)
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
        if defective[e] and not missed[e]:
            release_at = lift_start + int(round(release[e] * lift_frames))
        command[release_at:] = -1.0
        if missed[e]:
            command[:] = -1.0  # never closes on the object
        grip = np.empty(len(phase))
        g = OPEN
        for t, c in enumerate(command):  # first-order finger response
            goal = CLOSED if c > 0 else OPEN
            g += 0.5 * (goal - g)
            grip[t] = g
        delta = np.diff(pos, axis=0, append=pos[-1:])
        action = np.concatenate([delta, command[:, None]], axis=1).astype(np.float32)
        if gripper_profile == "rest_closed":
            grip = _so101_gripper(
                rng, len(phase), n_pre, lift_start, release_at, n_tr, defective[e] and not missed[e], missed[e]
            )
        if joint_space:
            # A smooth, invertible-looking map from Cartesian to 5 joint angles (degrees).
            x, y, z = pos.T
            joints = np.stack(
                [
                    np.degrees(np.arctan2(y, x + 0.3)),
                    60 * z + 20 * x,
                    -80 * z + 10 * y,
                    30 * x - 40 * z,
                    5 * np.sin(3 * x),
                ],
                axis=1,
            )
            gripper = grip if gripper_profile == "rest_closed" else 2.0 + (grip - CLOSED) / (OPEN - CLOSED) * 28.0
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
    out = SyntheticEpisodes(states, actions, phases, defective, release, state_names, action_names, fps)
    out.defect = np.where(missed, "never_grasps", np.where(defective, "early_release", None))
    return out


def _so101_gripper(rng, n, n_pre, lift_start, release_at, n_tr, defective, missed) -> np.ndarray:
    """`gripper.pos` of an SO-101 follower (0-100, larger = more open), first-order response."""
    rest_until = int(rng.uniform(0.3, 0.5) * n_pre)
    back_at = n - 4  # return to rest for the last frames
    if not defective:
        release_at = n - max(10, n_tr // 4)  # open at the target, well before the return
    open_level, hold, release_level = rng.uniform(30, 39), rng.uniform(10, 11), rng.uniform(25, 30)
    goal = np.full(n, rng.uniform(2, 4))
    goal[rest_until:lift_start] = open_level
    if missed:  # never closes on the object: stays open, then back to rest
        goal[lift_start:back_at] = open_level
    else:
        goal[lift_start:release_at] = hold
        goal[release_at:back_at] = release_level
    goal[back_at:] = rng.uniform(1.5, 2.5)
    out = np.empty(n)
    g = goal[0]
    for t in range(n):
        g += 0.5 * (goal[t] - g)
        out[t] = g
    return out + rng.normal(0, 0.3, n)


def make_bimanual(num_episodes: int, *, num_defective: int = 0, seed: int = 0, fps: int = 20) -> SyntheticEpisodes:
    """A bimanual arm: two SO-101-like arms, `left_*` and `right_*` joint channels each with
    its own gripper (`left_gripper.pos`, `right_gripper.pos`). The left arm picks (with
    the early-release defect in `num_defective` episodes); the right arm holds still with
    its gripper at rest but for a little jitter."""
    base = make_episodes(
        num_episodes,
        num_defective=num_defective,
        seed=seed,
        joint_space=True,
        gripper_profile="rest_closed",
        transport_frames=(30, 50),
        fps=fps,
    )
    rng = np.random.default_rng(seed + 1)
    states, actions = [], []
    for state in base.states:
        right = np.repeat(rng.normal([10, -20, 30, 5, 0, 3], 1.0)[None], len(state), 0)
        right += rng.normal(0, 0.05, right.shape)
        both = np.concatenate([state, right], axis=1).astype(np.float32)
        states.append(both)
        actions.append(both.copy())
    names = [f"left_{n}" for n in JOINT_NAMES] + [f"right_{n}" for n in JOINT_NAMES]
    out = SyntheticEpisodes(states, actions, base.phases, base.defective, base.release_fraction, names, names, fps)
    out.defect = base.defect
    return out


HAND_NAMES = [f"{side}_arm_joint_{i}" for side in ("left", "right") for i in range(7)] + [
    f"{side}_hand_joint_{i}" for side in ("left", "right") for i in range(10)
]


def make_dexterous(
    num_episodes: int,
    *,
    jerky: int = 0,
    frozen: int = 0,
    seed: int = 0,
    length: tuple[int, int] = (90, 120),
    fps: int = 30,
) -> SyntheticEpisodes:
    """A bimanual robot with dexterous hands: 34 joint positions (7 per arm, 10 per hand),
    no channel named like a gripper, action = the commanded positions. `jerky` episodes
    carry high-frequency tremor on every joint; `frozen` episodes stop dead for the
    middle half of the episode (a teleoperation drop-out), then jump to catch up."""
    rng = np.random.default_rng(seed)
    kind = np.array(["clean"] * num_episodes, dtype=object)
    bad = rng.choice(num_episodes, size=jerky + frozen, replace=False)
    kind[bad[:jerky]] = "jerky"
    kind[bad[jerky:]] = "frozen"
    dim = len(HAND_NAMES)
    states, actions, phases = [], [], []
    for e in range(num_episodes):
        n = int(rng.integers(*length, endpoint=True))
        t = np.linspace(0.0, 1.0, n)[:, None]
        amp, freq, shift = rng.uniform(0.2, 0.6, dim), rng.uniform(0.5, 1.5, dim), rng.uniform(0, np.pi, dim)
        q = amp * np.sin(np.pi * freq * t + shift) + rng.normal(0, 0.05, dim)
        q += np.cumsum(rng.normal(0, 2e-4, (n, dim)), axis=0)
        if kind[e] == "jerky":
            q += 0.02 * rng.standard_normal((n, dim)) + 0.03 * np.sin(2 * np.pi * 9 * t * n / fps)
        elif kind[e] == "frozen":
            a, b = n // 4, 3 * n // 4
            q[a:b] = q[a]
        states.append(q.astype(np.float32))
        actions.append(q.astype(np.float32))
        phases.append(np.zeros(n, dtype=np.int64))
    defective = kind != "clean"
    out = SyntheticEpisodes(
        states, actions, phases, defective, np.full(num_episodes, np.nan), HAND_NAMES, HAND_NAMES, fps
    )
    out.defect = np.where(defective, kind, None)
    return out


def write_dataset(
    episodes: SyntheticEpisodes,
    root: Path,
    *,
    repo_id: str = "local/synthetic_pick_place",
    with_phase_labels: bool = True,
    task: str | list[str] = "pick up the object and place it on the target",
    ground_truth: bool = True,
    state_key: str = "observation.state",
    action_key: str = "action",
    extra_features: dict | None = None,
) -> Path:
    """Write `episodes` as a LeRobotDataset v3 at `root` (state-only, no videos), with the
    ground truth in `<root>/phasecure_ground_truth.json` when `ground_truth`.

    `task` is one task for all episodes or one per episode; `state_key` / `action_key`
    name the features (a robot may call them `state` / `actions`); `extra_features` maps a
    feature name to (its LeRobot feature spec, a function (episode, frame) -> value), e.g.
    an image or a per-frame success flag."""
    # LeRobot's dataset writer imports torch; making episodes in memory does not need it.
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        state_key: {"dtype": "float32", "shape": (len(episodes.state_names),), "names": episodes.state_names},
        action_key: {"dtype": "float32", "shape": (len(episodes.action_names),), "names": episodes.action_names},
    }
    extra_features = extra_features or {}
    features.update({name: spec for name, (spec, _) in extra_features.items()})
    tasks = [task] * len(episodes.states) if isinstance(task, str) else list(task)
    if with_phase_labels:
        features[PHASE_KEY] = {"dtype": "int64", "shape": (1,), "names": ["phase"]}
    dataset = LeRobotDataset.create(repo_id, episodes.fps, features, root=root, use_videos=False)
    for e, (state, action, phase) in enumerate(zip(episodes.states, episodes.actions, episodes.phases)):
        for t in range(len(state)):
            frame = {state_key: state[t], action_key: action[t], "task": tasks[e]}
            for name, (_, value) in extra_features.items():
                frame[name] = value(e, t)
            if with_phase_labels:
                frame[PHASE_KEY] = phase[t : t + 1]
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
                    "defect": (episodes.defect[i] if episodes.defect is not None else ("early_release" if d else None)),
                    "release_fraction": None if np.isnan(r) else float(r),
                }
                for i, (d, r) in enumerate(zip(episodes.defective, episodes.release_fraction))
            ],
        )
        assert (Path(root) / GROUND_TRUTH_FILE).is_file()
    return Path(root)
