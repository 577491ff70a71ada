"""`phasecure score`: score every episode of a LeRobotDataset with every metric in every
phase, and write the table (parquet and CSV) and an HTML report."""

import logging
from pathlib import Path

import draccus

from lerobot_phasecure.cli import quiet_lerobot
from lerobot_phasecure.cli.configs import ScoreConfig
from lerobot_phasecure.engine.curation import curate
from lerobot_phasecure.engine.diagnostics import load_ground_truth
from lerobot_phasecure.engine.io import atomic_write_frame, atomic_write_text
from lerobot_phasecure.engine.report import write_report


def run(cfg: ScoreConfig) -> Path:
    result = curate(
        cfg.dataset.location(),
        **cfg.curation.curate_kwargs(),
        **cfg.dataset.read_kwargs(),
        score_all=True,
        progress=True,
    )
    out = Path(cfg.output)
    atomic_write_frame(result.scores, out.with_suffix(".parquet"))
    atomic_write_frame(result.scores, out.with_suffix(".csv"))
    atomic_write_text(out.with_suffix(".json"), result.settings_json())
    if cfg.report:
        truth = load_ground_truth(result.settings["dataset"])
        write_report(out.with_suffix(".html"), result.scores, result.settings, truth, result.batch)
    print(
        f"Scored {len(result.scores)} episodes -> {out.with_suffix('.parquet')} (and .csv"
        f"{', .html' if cfg.report else ''}); the strategy keeps {len(result.kept_episodes)}."
    )
    return out


@draccus.wrap()
def main(cfg: ScoreConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    quiet_lerobot()
    run(cfg)
