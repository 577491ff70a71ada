"""`phasecure curate`: write the kept episodes of a LeRobotDataset as a new dataset (and
optionally push it, with a dataset card recording its provenance, to the hub)."""


import logging
from pathlib import Path

import draccus

from lerobot_phasecure.scripts import quiet_lerobot

from lerobot_phasecure.configs import CurateConfig
from lerobot_phasecure.curation import curate
from lerobot_phasecure.diagnostics import load_ground_truth
from lerobot_phasecure.export import PROVENANCE_DIR, push_curated_dataset, write_curated_dataset
from lerobot_phasecure.io import check_output_root
from lerobot_phasecure.report import write_report


def run(cfg: CurateConfig) -> Path:
    source = cfg.dataset.location()
    if not cfg.output_root:
        raise ValueError("Give the curated dataset's root: --output_root=PATH (a new folder).")
    from lerobot_phasecure.episodes import resolve_root

    # Refuse a bad output before any scoring work.
    check_output_root(Path(cfg.output_root), sources=[resolve_root(source)], overwrite=cfg.overwrite)
    result = curate(source, **cfg.curation.curate_kwargs(), **cfg.dataset.read_kwargs(), progress=True)
    out = write_curated_dataset(source, result, cfg.output_root, repo_id=cfg.output_repo_id, overwrite=cfg.overwrite)
    if cfg.report:
        truth = load_ground_truth(result.settings["dataset"])
        write_report(out / PROVENANCE_DIR / "report.html", result.scores, result.settings, truth)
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
