"""Shared fixtures: real LeRobotDataset folders written by the tests themselves."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")

from lerobot_phasecure.engine.synthetic import make_bimanual, make_dexterous, make_episodes, write_dataset

CONTAMINATED = {"num_episodes": 24, "num_defective": 18, "seed": 3}


@pytest.fixture(scope="session")
def contaminated_dataset(tmp_path_factory) -> Path:
    """24 labelled pick-and-place episodes, 18 with an early release in LIFT."""
    root = tmp_path_factory.mktemp("contaminated") / "pick_place"
    n = CONTAMINATED["num_episodes"]
    write_dataset(make_episodes(n, num_defective=CONTAMINATED["num_defective"], seed=CONTAMINATED["seed"]), root)
    return root


@pytest.fixture(scope="session")
def so101_dataset(tmp_path_factory) -> Path:
    """An SO-101-style layout: joint-space state whose gripper is `gripper.pos`, no phase
    labels, episodes of different lengths, and a camera listed in info.json whose video
    files are absent (as after downloading a dataset without its videos)."""
    root = tmp_path_factory.mktemp("so101") / "so101_pick"
    episodes = make_episodes(12, num_defective=6, seed=5, joint_space=True, transport_frames=(20, 60))
    write_dataset(episodes, root, repo_id="someone/so101_pick", with_phase_labels=False)
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.images.front"] = {
        "dtype": "video",
        "shape": [480, 640, 3],
        "names": ["height", "width", "channels"],
        "info": {"video.fps": 20, "video.codec": "av1"},
    }
    info["video_path"] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    info["robot_type"] = "so101_follower"
    info_path.write_text(json.dumps(info, indent=4))
    return root


# Real-robot-shaped datasets (see PROTOCOL.md, "Real-robot recordings"). The episodes as
# generated are kept beside each folder's path so that tests can compare with what the
# generator did (the reader never sees them).
REST_CLOSED = {"num_episodes": 16, "num_defective": 4, "never_grasp": 1, "seed": 11}


@pytest.fixture(scope="session")
def so101_rest_closed(tmp_path_factory):
    """An SO-101 follower as recorded: `gripper.pos` in 0-100 resting closed (2-4) at the
    start, opening to 30-39 to approach, holding at 10-11 on the object, opening to 25-30 to
    release and returning to rest; joint-space actions; no phase labels; 4 early releases
    and one episode that never grasps."""
    root = tmp_path_factory.mktemp("so101_rest") / "so101_rest_closed"
    episodes = make_episodes(
        REST_CLOSED["num_episodes"],
        num_defective=REST_CLOSED["num_defective"],
        never_grasp=REST_CLOSED["never_grasp"],
        seed=REST_CLOSED["seed"],
        joint_space=True,
        gripper_profile="rest_closed",
        transport_frames=(30, 60),
    )
    write_dataset(episodes, root, repo_id="someone/so101_rest_closed", with_phase_labels=False)
    return root, episodes


@pytest.fixture(scope="session")
def so101_start_open(tmp_path_factory):
    """An arm whose gripper starts open (as scripted picks do), joint space, no labels,
    one episode that never grasps, no video features."""
    root = tmp_path_factory.mktemp("so101_open") / "so101_start_open"
    episodes = make_episodes(12, num_defective=3, never_grasp=1, seed=12, joint_space=True, transport_frames=(30, 60))
    write_dataset(episodes, root, repo_id="someone/so101_start_open", with_phase_labels=False)
    return root, episodes


@pytest.fixture(scope="session")
def bimanual_dataset(tmp_path_factory):
    """Two arms, two grippers (`left_gripper.pos`, `right_gripper.pos`), no labels."""
    root = tmp_path_factory.mktemp("bimanual") / "bimanual"
    episodes = make_bimanual(12, num_defective=3, seed=13)
    write_dataset(episodes, root, repo_id="someone/bimanual", with_phase_labels=False)
    return root, episodes


@pytest.fixture(scope="session")
def dexterous_dataset(tmp_path_factory):
    """Two arms with dexterous hands: keys `state` / `actions`, 34 joints, no gripper,
    no labels; 3 jerky and 2 frozen episodes among 20."""
    root = tmp_path_factory.mktemp("dexterous") / "dexterous"
    episodes = make_dexterous(20, jerky=3, frozen=2, seed=14)
    write_dataset(
        episodes, root, repo_id="someone/dexterous", with_phase_labels=False, state_key="state", action_key="actions"
    )
    return root, episodes


def logging_off() -> list[str]:
    """The flag that turns experiment tracking off (Trackio in LeRobot 0.7, W&B before)."""
    import dataclasses

    from lerobot.configs.train import TrainPipelineConfig

    names = {f.name for f in dataclasses.fields(TrainPipelineConfig)}
    return ["--trackio.enable=false"] if "trackio" in names else ["--wandb.enable=false"]


def lerobot_train(*args, env: dict | None = None):
    """A real `lerobot-train` subprocess of two steps on the CPU; fails the test on error."""
    import subprocess
    import sys

    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"),
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=4",
        "--num_workers=0",
        "--save_freq=2",
        *logging_off(),
        *args,
    ]
    full_env = {
        **os.environ,
        "HF_HUB_OFFLINE": "1",
        "WANDB_MODE": "disabled",
        "CUDA_VISIBLE_DEVICES": "",
        **(env or {}),
    }
    proc = subprocess.run(cmd, capture_output=True, text=True, env=full_env, timeout=600)
    if proc.returncode != 0:
        raise AssertionError(f"lerobot-train failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}")
    return proc


def phasecure(*args, check: bool = True, env: dict | None = None):
    """The `phasecure` command in a real subprocess."""
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "lerobot_phasecure.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **(env or {})},
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"phasecure {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def tree_digest(root: Path) -> str:
    """A digest of every file's path and bytes under `root`: equal before and after means
    untouched."""
    h = hashlib.sha256()
    for path in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@pytest.fixture
def digest():
    return tree_digest


def clean_indices(root: Path) -> list[int]:
    truth = json.loads((Path(root) / "phasecure_ground_truth.json").read_text())["episodes"]
    return sorted(e["episode_index"] for e in truth if not e["defective"])


@pytest.fixture
def rng():
    return np.random.default_rng(0)
