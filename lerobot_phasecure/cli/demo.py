"""`phasecure demo`: the main job on its embedded default, a short real LIBERO run.

1. Generates a small contaminated dataset on `libero_object` task 0 (scripted expert in
   MuJoCo; most episodes carry the early-release defect).
2. Scores every episode with every metric in every phase and writes the scores table and
   an HTML report (with detection AUROC against the ground truth).
3. Writes the uniform gripper-timing curated copy as a new LeRobotDataset.
4. Runs the `demo` experiment: oracle, global, uniform and contaminated, each trained
   with the phase-conditioned MLP and evaluated closed-loop in LIBERO.

Everything goes under `output_dir`; the tables are printed at the end.
"""

import logging
from dataclasses import dataclass
from pathlib import Path

import draccus

from lerobot_phasecure.cli import quiet_lerobot


@dataclass
class DemoConfig:
    # Experiment configuration to run (a path or a name in lerobot_phasecure/configs/experiments/).
    config: str = "demo"
    # Where the demo writes its datasets, scores, curated copy, checkpoints and tables.
    output_dir: str = "outputs/demo"
    # Parallel worker processes.
    workers: int = 2


@draccus.wrap()
def main(cfg: DemoConfig) -> None:
    logging.basicConfig(level=logging.WARNING)
    quiet_lerobot()
    # Imported when the demo runs: `phasecure demo --help` must not pay for the scoring and
    # experiment stack (numpy, pandas, scikit-learn, scipy).
    from lerobot_phasecure.cli import curate as curate_script
    from lerobot_phasecure.cli import score as score_script
    from lerobot_phasecure.cli.configs import CurateConfig, CurationSettings, DatasetSource, ScoreConfig
    from lerobot_phasecure.experiments.cells import dataset_dir
    from lerobot_phasecure.experiments.config import load_experiment
    from lerobot_phasecure.experiments.runner import ensure_datasets, run_experiment

    out = Path(cfg.output_dir)
    experiment = load_experiment(cfg.config)
    experiment.data_dir = str(out / "datasets")
    ensure_datasets(experiment, cfg.workers)
    source = dataset_dir(experiment) / experiment.tasks[0]
    score_script.run(ScoreConfig(dataset=DatasetSource(root=str(source)), output=str(out / "scores")))
    curate_script.run(
        CurateConfig(
            dataset=DatasetSource(root=str(source)),
            output_root=str(out / "curated"),
            overwrite=True,
            curation=CurationSettings(strategy="uniform", metric="gripper_timing"),
        )
    )
    run_experiment(experiment, out / "results", workers=cfg.workers, work_dir=out / "work")
    print((out / "results" / experiment.name / "README.md").read_text())
