"""The synthetic testbed-schema dataset of `helpers.make_synthetic_dataset`."""

import numpy as np
from helpers import PHASE_FRAMES, make_synthetic_dataset

from lerobot_phasecure.engine.phases import NUM_PHASES


def test_synthetic_dataset_has_the_testbed_schema(tmp_path):
    from lerobot.datasets import LeRobotDataset

    root = make_synthetic_dataset(tmp_path / "ds", num_episodes=2)
    dataset = LeRobotDataset("local/phasecure_synthetic", root=root)
    assert dataset.num_episodes == 2
    assert dataset.num_frames == 2 * sum(PHASE_FRAMES)
    phases = np.asarray(dataset.hf_dataset["observation.phase"])
    assert phases.dtype == np.int64
    assert set(np.unique(phases).tolist()) == set(range(NUM_PHASES))
    assert any("gripper" in name for name in dataset.meta.features["observation.state"]["names"])
