"""`phasecure reproduce`: run (or resume) an experiment configuration end to end and
write its results tables under `results_dir/<experiment name>/`."""

import logging
from dataclasses import dataclass

import draccus


@dataclass
class ReproduceConfig:
    # Experiment configuration: a path, or a name in lerobot_phasecure/configs/experiments/ (paper, demo,
    # smoke).
    config: str = "demo"
    # Folder of the results tables and per-cell JSON (one subfolder per experiment).
    results_dir: str = "results"
    # Folder of checkpoints and other bulky intermediate files.
    work_dir: str = "outputs/experiments"
    # Parallel worker processes (cells run in parallel; each cell uses one core).
    workers: int = 2
    # local (worker processes on this machine) or ray (tasks on a Ray cluster).
    executor: str = "local"
    # Address of an existing Ray cluster, e.g. "ray://head:10001" or "auto" (default: start a
    # local Ray instance).
    ray_address: str | None = None
    # Only write the tables from the cells finished so far; run nothing.
    tables_only: bool = False
    # Only generate the datasets (if missing) and write the detection table (each ranking's
    # AUROC and defective kept, from the ground truth; no training, no rollouts).
    detection_only: bool = False
    # Run only these of the experiment's tasks / conditions (a part of the run; the same
    # cells as the whole run, so parts add up), e.g. --only_tasks='[libero_object_0]'.
    only_tasks: list[str] | None = None
    only_conditions: list[str] | None = None


@draccus.wrap()
def main(cfg: ReproduceConfig) -> None:
    logging.basicConfig(level=logging.WARNING)
    # Imported when the command runs: `phasecure reproduce --help` must not pay for the
    # experiment stack (numpy, pandas, scikit-learn, scipy).
    from lerobot_phasecure.experiments.config import load_experiment
    from lerobot_phasecure.experiments.detection import write_detection
    from lerobot_phasecure.experiments.runner import collect_results, ensure_datasets, run_experiment

    if cfg.executor not in ("local", "ray"):
        raise ValueError(f"Unknown executor {cfg.executor!r}; use local or ray.")
    experiment = load_experiment(cfg.config)
    if cfg.detection_only:
        ensure_datasets(experiment, cfg.workers)
        print(write_detection(experiment, cfg.results_dir).to_string(index=False))
        return
    if cfg.tables_only:
        collect_results(experiment, cfg.results_dir)
        print(f"Tables of the finished cells in {cfg.results_dir}/{experiment.name}/")
        return
    summary = run_experiment(
        experiment,
        cfg.results_dir,
        workers=cfg.workers,
        executor=cfg.executor,
        ray_address=cfg.ray_address,
        work_dir=cfg.work_dir,
        only_tasks=cfg.only_tasks,
        only_conditions=cfg.only_conditions,
    )
    print(f"Results in {cfg.results_dir}/{experiment.name}/ (wall {summary['timing']['wall_seconds'] / 60:.1f} min)")
