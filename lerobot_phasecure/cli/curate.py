"""`phasecure curate`: write the kept episodes of a LeRobotDataset as a new dataset (and
optionally push it, with a dataset card recording its provenance, to the hub)."""

import logging
from pathlib import Path

import draccus
import numpy as np

from lerobot_phasecure.cli import quiet_lerobot
from lerobot_phasecure.cli.configs import CurateConfig
from lerobot_phasecure.engine.curation import CurationResult, curate
from lerobot_phasecure.engine.diagnostics import load_ground_truth
from lerobot_phasecure.engine.episodes import resolve_root
from lerobot_phasecure.engine.errors import UsageError
from lerobot_phasecure.engine.export import PROVENANCE_DIR, push_curated_dataset, write_curated_dataset
from lerobot_phasecure.engine.io import check_output_root
from lerobot_phasecure.engine.phases import labels_from_bounds
from lerobot_phasecure.engine.report import write_report

log = logging.getLogger(__name__)


def phase_labels(result: CurationResult, write: bool | None) -> dict[int, np.ndarray] | None:
    """Per-frame phase indices of every kept episode, from the phases `curate` found, or
    None when they are not to be written. `write=None`: when the phases came from the
    gripper and every kept episode has them."""
    batch = result.batch
    if write is False or batch is None:
        return None
    if write is None and batch.phase_source != "gripper":
        return None
    row = {int(e): i for i, e in enumerate(batch.episode_index)}
    missing = [e for e in result.kept_episodes if batch.unsegmented[row[e]]]
    if missing:
        message = (
            f"{len(missing)} kept episodes have no phases ({missing[:10]}), so observation.phase cannot be "
            "written for them. Drop them (a phase-based --curation.strategy ranks them last) or pass "
            "--write_phases=false."
        )
        if write:
            raise UsageError(message)
        log.warning("%s The copy is written without observation.phase.", message)
        return None
    labels = {}
    for e in result.kept_episodes:
        i = row[e]
        labels[e] = labels_from_bounds(batch.full_bounds[i : i + 1], int(batch.lengths[i]))[0]
    return labels


def run(cfg: CurateConfig) -> Path:
    source = cfg.dataset.location()
    if not cfg.output_root:
        raise UsageError("Give the curated dataset's root: --output_root=PATH (a new folder).")
    # Refuse a bad output before any scoring work.
    check_output_root(Path(cfg.output_root), sources=[resolve_root(source)], overwrite=cfg.overwrite)
    result = curate(source, **cfg.curation.curate_kwargs(), **cfg.dataset.read_kwargs(), progress=True)
    phases = phase_labels(result, cfg.write_phases)
    out = write_curated_dataset(
        source, result, cfg.output_root, repo_id=cfg.output_repo_id, overwrite=cfg.overwrite, phase_labels=phases
    )
    if cfg.report:
        truth = load_ground_truth(result.settings["dataset"])
        write_report(out / PROVENANCE_DIR / "report.html", result.scores, result.settings, truth, result.batch)
    print(f"Kept {len(result.kept_episodes)} of {result.settings['num_episodes']} episodes -> {out}")
    if cfg.push_to_hub:
        repo_id = push_curated_dataset(out, private=cfg.private)
        print(f"Pushed to the hub as {repo_id}")
    return out


@draccus.wrap()
def main(cfg: CurateConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    quiet_lerobot()
    run(cfg)
