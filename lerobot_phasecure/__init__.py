"""lerobot-phasecure: score, rank and drop the episodes of a LeRobotDataset, per task phase
or over the whole trajectory.

    from lerobot_phasecure import curate
    result = curate("path/to/dataset", strategy="uniform", metric="gripper_timing")
    result.kept_episodes, result.scores
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# Imported lazily so that LeRobot's start-up import of the plugin stays cheap.
_EXPORTS = {
    "curate": "lerobot_phasecure.engine.curation",
    "CurationResult": "lerobot_phasecure.engine.curation",
    "load_episodes": "lerobot_phasecure.engine.episodes",
    "EpisodeBatch": "lerobot_phasecure.engine.episodes",
    "DatasetError": "lerobot_phasecure.engine.episodes",
    "Selection": "lerobot_phasecure.engine.strategies",
    "CurationConfigError": "lerobot_phasecure.engine.strategies",
    "Phase": "lerobot_phasecure.engine.phases",
    "write_curated_dataset": "lerobot_phasecure.engine.export",
}
__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'lerobot_phasecure' has no attribute {name!r}")
