"""Ground truth and what it tells about a curation: detection AUROC, defective kept.

Only evaluation reads ground truth. The curation engine never imports this module's
readers; a dataset's ground truth lives in a sidecar file that the reader of episodes
(`lerobot_phasecure.engine.episodes`) does not open.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from lerobot_phasecure.engine.io import atomic_write_text

GROUND_TRUTH_FILE = "phasecure_ground_truth.json"


def write_ground_truth(root: Path, episodes: list[dict], **about) -> Path:
    """Write per-episode ground truth ({"episode_index", "defective", ...}) beside a dataset,
    after `about` (how the dataset was made: task, defect, seed, ...)."""
    path = Path(root) / GROUND_TRUTH_FILE
    atomic_write_text(path, json.dumps({**about, "episodes": episodes}, indent=1) + "\n")
    return path


def load_ground_truth(root: str | Path) -> pd.DataFrame | None:
    """The ground truth of a dataset as a DataFrame indexed by episode_index, or None."""
    path = Path(root) / GROUND_TRUTH_FILE
    if not path.is_file():
        return None
    frame = pd.DataFrame(json.loads(path.read_text())["episodes"])
    return frame.set_index("episode_index").sort_index()


def detection_auroc(scores: np.ndarray, defective: np.ndarray) -> float:
    """AUROC of `scores` (higher = better) at telling clean from defective episodes:
    the probability that a random clean episode outscores a random defective one (ties
    count half). NaN scores count as the lowest. NaN when one class is empty."""
    scores = np.where(np.isfinite(scores), scores, -np.inf)
    defective = np.asarray(defective, dtype=bool)
    clean, bad = scores[~defective], scores[defective]
    if clean.size == 0 or bad.size == 0:
        return float("nan")
    # scipy.stats is imported for an AUROC only: the dataset generator imports this module
    # for the ground-truth file alone.
    from scipy.stats import rankdata

    ranks = rankdata(np.concatenate([clean, bad]))
    return float((ranks[: clean.size].sum() - clean.size * (clean.size + 1) / 2) / (clean.size * bad.size))


def curation_diagnostics(scores: pd.DataFrame, truth: pd.DataFrame) -> dict:
    """Detection AUROC of the aggregate and of every scored column, and how many defective
    episodes were kept, for a scores table from `curate`."""
    defective = truth.loc[scores["episode_index"], "defective"].to_numpy(dtype=bool)
    kept = scores["kept"].to_numpy(dtype=bool)
    out = {
        "num_defective": int(defective.sum()),
        "num_kept": int(kept.sum()),
        "defective_kept": int((defective & kept).sum()),
        "clean_kept": int((~defective & kept).sum()),
        "auroc": detection_auroc(scores["aggregate"].to_numpy(), defective),
        "auroc_by_column": {
            col: detection_auroc(scores[col].to_numpy(), defective)
            for col in scores.columns
            if col.startswith("score.")
        },
    }
    return out
