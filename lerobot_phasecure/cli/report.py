"""`phasecure report`: the HTML report of a scores table written by `phasecure score`."""

import json
from dataclasses import dataclass
from pathlib import Path

import draccus
import pandas as pd

from lerobot_phasecure.engine.diagnostics import load_ground_truth
from lerobot_phasecure.engine.report import write_report


@dataclass
class ReportConfig:
    # Scores table (.parquet) written by `phasecure score`; its settings are read from the
    # .json beside it.
    scores: str = "outputs/scores.parquet"
    # The HTML file to write (default: beside the table).
    output: str | None = None


@draccus.wrap()
def main(cfg: ReportConfig) -> None:
    table = Path(cfg.scores)
    if not table.is_file():
        raise FileNotFoundError(f"No scores table at {table}; write one with `phasecure score`.")
    settings = json.loads(table.with_suffix(".json").read_text())
    truth = load_ground_truth(settings["dataset"]) if settings.get("dataset") else None
    out = write_report(Path(cfg.output or table.with_suffix(".html")), pd.read_parquet(table), settings, truth)
    print(f"Wrote {out}")
