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

from lerobot_phasecure.synthetic import make_episodes, write_dataset  # noqa: E402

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
