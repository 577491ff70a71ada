"""Writing a curation's kept episodes as a new LeRobotDataset, and pushing it to a hub."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np

from lerobot_phasecure import __version__
from lerobot_phasecure.engine import dataset_writer  # called by attribute: replaceable in tests
from lerobot_phasecure.engine.curation import CurationResult
from lerobot_phasecure.engine.episodes import DatasetError, read_info, resolve_root
from lerobot_phasecure.engine.io import atomic_directory, atomic_write_frame, atomic_write_text, check_output_root
from lerobot_phasecure.engine.phases import NUM_PHASES, PHASE_KEY

PROVENANCE_DIR = "phasecure"


def _missing_videos(root: Path, info: dict) -> list[str]:
    video_keys = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    if not video_keys:
        return []
    return [k for k in video_keys if not any((root / "videos" / k).glob("**/*.mp4"))]


PHASE_FEATURE = {"dtype": "int64", "shape": [1], "names": ["phase"]}


def _phase_feature(phase_labels: dict, kept: list[int]) -> dict:
    """`phase_labels` checked and shaped as the fast writer's `extra_features` entry."""
    values = {}
    for ep in kept:
        if ep not in phase_labels:
            raise DatasetError(f"phase_labels has no entry for kept episode {ep}.")
        arr = np.asarray(phase_labels[ep])
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
            raise DatasetError(f"phase_labels[{ep}] must be a 1-D integer array (one phase index a frame).")
        if arr.size and (arr.min() < 0 or arr.max() >= NUM_PHASES):
            raise DatasetError(f"phase_labels[{ep}] holds values outside 0..{NUM_PHASES - 1}.")
        values[ep] = arr.astype(np.int64)
    return {PHASE_KEY: (values, dict(PHASE_FEATURE))}


def write_curated_dataset(
    source: str | Path,
    result: CurationResult,
    output_root: str | Path,
    *,
    repo_id: str | None = None,
    overwrite: bool = False,
    phase_labels: dict | None = None,
) -> Path:
    """Write the kept episodes of `source` as a new LeRobotDataset at `output_root`.

    The source is never modified. Episodes are re-indexed from 0 in source order, the
    per-episode statistics are the source's and the dataset statistics are aggregated over
    the kept episodes with LeRobot's `aggregate_stats`, as LeRobot's `delete_episodes`
    does; the scores table and the exact curation settings go into
    `output_root/phasecure/`. The folder appears in one rename when complete; staging
    folders that a killed run left beside it are removed first.

    The copy is written by `lerobot_phasecure.engine.dataset_writer.write_episode_subset`, in
    one pass over the files (seconds for thousands of episodes), for state-only datasets
    and for video datasets whose every video file is kept or dropped whole (copied as
    they are). Where a video file mixes kept and dropped episodes the video part needs a
    re-encode, and the whole copy is LeRobot's `delete_episodes`, whose cost grows as
    kept x total episodes (minutes for 1,000 episodes); with `phase_labels` the fast
    writer then adds the phases to that copy.

    Args:
        phase_labels: None, or {source episode index: int array of per-frame phase
            indices (0-3), the whole episode} for every kept episode; the copy then has
            the per-frame feature `observation.phase` (int64, shape [1], names ["phase"])
            with its statistics, replacing the source's values if it has one.

    Returns:
        The output root.
    """
    source = resolve_root(source)
    info = read_info(source)
    output = check_output_root(Path(output_root), sources=[source], overwrite=overwrite)
    missing = _missing_videos(source, info)
    if missing:
        raise DatasetError(
            f"{source} lists video features {missing} whose files are missing. Scoring works "
            "without them, but a curated copy needs them: download the videos, or score with "
            "`phasecure score` and train with `--dataset.episodes`."
        )
    if not result.kept_episodes:
        raise DatasetError("The curation keeps no episode; nothing to write.")
    src_repo = info.get("repo_id") or f"local/{source.name}"
    repo_id = repo_id or f"{src_repo}_curated"
    kept = list(result.kept_episodes)
    dropped = result.dropped_episodes
    extra = _phase_feature(phase_labels, kept) if phase_labels is not None else None
    with atomic_directory(output) as staging:
        try:
            dataset_writer.write_episode_subset(source, kept, staging, repo_id, extra_features=extra)
        except dataset_writer.VideoDatasetError as err:
            logging.info("%s; writing the copy with LeRobot's delete_episodes.", err)
            if staging.exists():
                shutil.rmtree(staging)
            _write_with_delete_episodes(source, src_repo, kept, dropped, staging, repo_id, extra)
        provenance = staging / PROVENANCE_DIR
        scores = result.scores.assign(
            new_episode_index=result.scores["episode_index"].map(
                {old: new for new, old in enumerate(result.kept_episodes)}
            )
        )
        atomic_write_frame(scores, provenance / "scores.parquet")
        atomic_write_frame(scores, provenance / "scores.csv")
        settings = {
            **result.settings,
            "source": str(source),
            "source_repo_id": src_repo,
            "repo_id": repo_id,
            "kept_episodes": result.kept_episodes,
            "dropped_episodes": dropped,
            "phase_feature": PHASE_KEY if phase_labels is not None else None,
        }
        atomic_write_text(provenance / "curation.json", json.dumps(settings, indent=2) + "\n")
    logging.info(
        "Wrote %d of %d episodes to %s", len(result.kept_episodes), result.settings.get("num_episodes"), output
    )
    return output


def _write_with_delete_episodes(
    source: Path, src_repo: str, kept: list[int], dropped: list[int], staging: Path, repo_id: str, extra: dict | None
) -> None:
    """The copy by LeRobot's `delete_episodes` (video files to cut), then, with `extra`,
    the fast writer over that copy (all its episodes kept, so its videos are copied whole)."""
    # LeRobot's dataset classes import torch: only a video re-encode and a push need them.
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    cut = staging.with_name("delete_episodes") if extra else staging
    dataset = LeRobotDataset(repo_id=src_repo, root=source)
    if dropped:
        delete_episodes(dataset, dropped, output_dir=cut, repo_id=repo_id)
    else:
        shutil.copytree(source, cut, ignore=shutil.ignore_patterns("phasecure", "*.tmp"))
    if extra:
        remapped = {
            name: ({new: values[old] for new, old in enumerate(kept)}, feature)
            for name, (values, feature) in extra.items()
        }
        dataset_writer.write_episode_subset(cut, list(range(len(kept))), staging, repo_id, extra_features=remapped)
        shutil.rmtree(cut)


def dataset_card_description(settings: dict) -> str:
    """Markdown recording how a curated dataset was made."""
    lines = [
        "This dataset was curated with "
        f"lerobot-phasecure {__version__}: every episode of the source was "
        "scored and the best were kept.",
        "",
        f"- **Source:** `{settings.get('source_repo_id')}` ({settings.get('num_episodes')} episodes)",
        f"- **Strategy:** `{settings.get('strategy')}`, aggregate `{settings.get('aggregate')}`",
        f"- **Metrics:** {', '.join(f'{k}: `{v}`' for k, v in settings.get('assignments', {}).items())}",
        f"- **Kept:** {len(settings.get('kept_episodes', []))} episodes (keep_fraction "
        f"{settings.get('keep_fraction')}), truncation {settings.get('truncate')} frames, phases from "
        f"{settings.get('phase_source')}",
        "",
        "The per-episode scores and the exact settings are in `phasecure/scores.parquet` and "
        "`phasecure/curation.json`; source episode indices map to the new ones in the "
        "`new_episode_index` column.",
    ]
    return "\n".join(lines)


def push_curated_dataset(root: str | Path, *, private: bool = False, tags: list[str] | None = None) -> str:
    """Push a curated dataset written by `write_curated_dataset` to the hub, with a card
    recording its provenance. Returns the repo id."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    settings = json.loads((root / PROVENANCE_DIR / "curation.json").read_text())
    dataset = LeRobotDataset(repo_id=settings["repo_id"], root=root)
    dataset.push_to_hub(
        tags=["phasecure", "curated", *(tags or [])],
        private=private,
        dataset_description=dataset_card_description(settings),
    )
    return settings["repo_id"]
