"""`phasecure select`: a metric per phase chosen from a few labelled episodes, written as
the selection file that `phasecure curate --curation.selection=` reads."""

import logging
from pathlib import Path

import draccus

from lerobot_phasecure.cli import quiet_lerobot
from lerobot_phasecure.cli.configs import SelectConfig
from lerobot_phasecure.engine.errors import UsageError
from lerobot_phasecure.engine.metric_choice import MIN_LABELS, labels_from_feature, labels_from_file, select_from_labels
from lerobot_phasecure.engine.strategies import Selection

log = logging.getLogger(__name__)


def run(cfg: SelectConfig) -> Selection:
    source = cfg.dataset.location()
    if cfg.labels.file:
        labels = labels_from_file(cfg.labels.file)
    elif cfg.labels.feature:
        labels = labels_from_feature(source, cfg.labels.feature)
    else:
        raise UsageError(
            'Give the labels: --labels.file=labels.json ({"good": [...], "bad": [...]}) or '
            "--labels.feature=next.success (a per-frame success flag)."
        )
    if min(len(labels["good"]), len(labels["bad"])) < MIN_LABELS:
        log.warning(
            "Only %d good and %d bad labelled episodes; %d of each give a steadier choice.",
            len(labels["good"]),
            len(labels["bad"]),
            MIN_LABELS,
        )
    selection = select_from_labels(source, labels, cfg.candidates, **cfg.dataset.read_kwargs())
    out = Path(cfg.output)
    selection.save(out)
    sep = selection.extra["label_separation"]
    print(f"Chose from {len(labels['good'])} good and {len(labels['bad'])} bad episodes -> {out}")
    for seg, metric in {**selection.phase_metrics, "trajectory": selection.extra["global_metric"]}.items():
        flip = " (lower is better)" if selection.directions.get(f"{seg}.{metric}", 1) < 0 else ""
        print(f"  {seg:<10} {metric}{flip}: separates the labels with AUROC {sep[seg]:.3f}")
    print(f"  uniform    {selection.uniform_metric}")
    return selection


@draccus.wrap()
def main(cfg: SelectConfig) -> None:
    logging.basicConfig(level=logging.INFO)
    quiet_lerobot()
    run(cfg)
