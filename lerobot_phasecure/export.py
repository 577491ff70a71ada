"""Writing a curation's kept episodes as a new LeRobotDataset, and pushing it to a hub."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

from lerobot_phasecure.curation import CurationResult
from lerobot_phasecure.episodes import DatasetError, read_info, resolve_root
from lerobot_phasecure.io import atomic_directory, atomic_write_frame, atomic_write_text, check_output_root

PROVENANCE_DIR = "phasecure"


def _missing_videos(root: Path, info: dict) -> list[str]:
    video_keys = [k for k, f in info["features"].items() if f.get("dtype") == "video"]
    if not video_keys:
        return []
    return [k for k in video_keys if not any((root / "videos" / k).glob("**/*.mp4"))]


def write_curated_dataset(
    source: str | Path,
    result: CurationResult,
    output_root: str | Path,
    *,
    repo_id: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the kept episodes of `source` as a new LeRobotDataset at `output_root`.

    The source is never modified. Episodes are re-indexed from 0, statistics are
    recomputed from the kept episodes (LeRobot's `delete_episodes`), and the scores table
    and the exact curation settings go into `output_root/phasecure/`. The folder appears
    in one rename when complete.

    Returns:
        The output root.
    """
    from lerobot.datasets.dataset_tools import delete_episodes
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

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
    dropped = result.dropped_episodes
    with atomic_directory(output) as staging:
        dataset = LeRobotDataset(repo_id=src_repo, root=source)
        if dropped:
            delete_episodes(dataset, dropped, output_dir=staging, repo_id=repo_id)
        else:
            shutil.copytree(source, staging, ignore=shutil.ignore_patterns("phasecure", "*.tmp"))
        provenance = staging / PROVENANCE_DIR
        scores = result.scores.assign(
            new_episode_index=result.scores["episode_index"].map(
                {old: new for new, old in enumerate(result.kept_episodes)}
            )
        )
        atomic_write_frame(scores, provenance / "scores.parquet")
        atomic_write_frame(scores, provenance / "scores.csv")
        settings = {**result.settings, "source": str(source), "source_repo_id": src_repo, "repo_id": repo_id,
                    "kept_episodes": result.kept_episodes, "dropped_episodes": dropped}
        atomic_write_text(provenance / "curation.json", json.dumps(settings, indent=2) + "\n")
    logging.info("Wrote %d of %d episodes to %s", len(result.kept_episodes), result.settings.get("num_episodes"), output)
    return output


def dataset_card_description(settings: dict) -> str:
    """Markdown recording how a curated dataset was made."""
    from lerobot_phasecure import __version__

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
