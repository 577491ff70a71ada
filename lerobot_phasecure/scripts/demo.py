"""`phasecure demo`: the main job on its embedded default.

Builds a contaminated pick-and-place dataset (16 clean, 64 early-release episodes), scores
it, curates it with the uniform gripper-timing strategy and with phase-gating, and prints
how many defective episodes each keeps. Everything is written under `output_dir`.
"""


import json
import logging
from dataclasses import dataclass
from pathlib import Path

import draccus

from lerobot_phasecure.configs import CurateConfig, CurationSettings, DatasetSource
from lerobot_phasecure.curation import curate
from lerobot_phasecure.diagnostics import curation_diagnostics, load_ground_truth


@dataclass
class DemoConfig:
    # Where the demo writes its dataset, scores and curated copy.
    output_dir: str = "outputs/demo"
    # Episodes in the contaminated dataset, and how many of them are defective.
    episodes: int = 80
    defective: int = 64
    # Seed of the generated dataset.
    seed: int = 0


@draccus.wrap()
def main(cfg: DemoConfig) -> None:
    logging.basicConfig(level=logging.WARNING)
    from lerobot_phasecure.scripts import curate as curate_script
    from lerobot_phasecure.synthetic import make_episodes, write_dataset

    out = Path(cfg.output_dir)
    source = out / "source"
    if not (source / "meta" / "info.json").is_file():
        print(f"Writing a contaminated dataset ({cfg.defective} of {cfg.episodes} defective) to {source}")
        write_dataset(make_episodes(cfg.episodes, num_defective=cfg.defective, seed=cfg.seed), source)
    truth = load_ground_truth(source)
    summary = {}
    for name, settings in {
        "global/gripper_timing": CurationSettings(strategy="global", metric="gripper_timing"),
        "uniform/gripper_timing": CurationSettings(strategy="uniform", metric="gripper_timing"),
        "phase_gated": CurationSettings(
            strategy="phase_gated",
            phase_metrics={"PREGRASP": "isolation_forest", "DESCEND": "knn_distance",
                           "LIFT": "gripper_timing", "TRANSPORT": "smoothness"},
        ),
    }.items():
        result = curate(source, **settings.curate_kwargs())
        diag = curation_diagnostics(result.scores, truth)
        summary[name] = {k: diag[k] for k in ("num_kept", "defective_kept", "clean_kept", "auroc")}
    curated = out / "curated_uniform_gripper_timing"
    curate_script.run(CurateConfig(dataset=DatasetSource(root=str(source)), output_root=str(curated), overwrite=True,
                                   curation=CurationSettings(strategy="uniform", metric="gripper_timing")))
    print(json.dumps(summary, indent=2))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
