"""`phasecure generate`: contaminated LeRobotDatasets of scripted demonstrations.

For each task, episodes are first simulated into per-episode `.npz` files in a work folder
(by parallel worker processes; finished episodes are skipped, so a killed run resumes where
it stopped), then assembled into a LeRobotDataset v3 in a temporary folder that is moved
into place in one `os.replace`. The ground truth (which episodes are defective, the
release point, the reset seed) goes to `<root>/phasecure_ground_truth.json`, which no
curation code reads.

    phasecure generate --tasks='[libero_object_0]' --output_dir=outputs/datasets
"""

# No `from __future__ import annotations`: draccus reads the real type of `main`'s argument.

import json
import multiprocessing as mp
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
from tqdm.auto import tqdm

from lerobot_phasecure.engine.diagnostics import write_ground_truth
from lerobot_phasecure.engine.io import atomic_directory
from lerobot_phasecure.engine.phases import NUM_PHASES, PHASE_KEY
from lerobot_phasecure.testbed.config import TaskConfig, load_task, task_to_dict
from lerobot_phasecure.testbed.defects import DEFECTS, DefectivePolicy, make_defect
from lerobot_phasecure.testbed.env import ACTION_NAMES, STATE_NAMES, LiberoPickPlaceEnv
from lerobot_phasecure.testbed.expert import ScriptedExpert
from lerobot_phasecure.testbed.rollout import run_episode
from lerobot_phasecure.testbed.seeds import demo_seed
from lerobot_phasecure.testbed.tracker import PhaseTracker

DEFAULT_TASKS = ["libero_object_0", "libero_spatial_0", "libero_goal_8"]


@dataclass
class GenerateConfig:
    """Options of `phasecure generate`: one contaminated dataset per task."""

    # Task config names (stems of lerobot_phasecure/configs/tasks/*.json) or paths to config files; one
    # dataset is written per task.
    tasks: list[str] = field(default_factory=lambda: list(DEFAULT_TASKS))
    # Folder that receives one dataset folder per task, named after the task.
    output_dir: str = "outputs/datasets"
    # Episodes per dataset.
    num_episodes: int = 80
    # How many of them carry the defect; the rest are clean expert demonstrations.
    num_defective: int = 64
    # Name of the defect applied to the defective episodes (a key of testbed.defects.DEFECTS).
    defect: str = "early_release"
    # Dataset seed: fixes the shuffled order of clean and defective episodes, every reset
    # seed and every defect parameter, so the same command gives the same dataset.
    seed: int = 0
    # Standard deviation of Gaussian noise added to the executed xyz command (normalised
    # units, 1 = 5 cm/step) while the expert's noise-free command is recorded (DART-style:
    # the demonstrations then show corrections from perturbed states). 0 = no noise.
    action_noise: float = 0.0
    # Simulation worker processes (1 simulates in this process).
    num_workers: int = 2
    # Reset seeds tried per episode before giving up: a clean expert episode that fails,
    # or a defective one that succeeds, is re-drawn with the slot's next seed (recorded in
    # the ground truth as rejected_seeds).
    max_attempts: int = 5
    # Each dataset's repo_id is <repo_id_prefix>/<task name>.
    repo_id_prefix: str = "phasecure"
    # Folder for the per-episode files that make a killed run resumable
    # (default: <output_dir>/.work).
    work_dir: str | None = None
    # Replace an existing dataset folder (otherwise it is left as it is).
    overwrite: bool = False
    # Keep the per-episode files after the dataset is assembled.
    keep_work: bool = False
    # Show progress bars.
    progress: bool = True


def dataset_features() -> dict:
    """The LeRobotDataset feature spec of a generated dataset."""
    return {
        "observation.state": {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": list(STATE_NAMES)},
        PHASE_KEY: {"dtype": "int64", "shape": (1,), "names": ["phase"]},
        "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)},
    }


def episode_plan(num_episodes: int, num_defective: int, seed: int) -> list[bool]:
    """Which episode indices are defective: `num_defective` of `num_episodes`, shuffled by `seed`."""
    if not 0 <= num_defective <= num_episodes:
        raise ValueError(f"num_defective={num_defective} must lie between 0 and num_episodes={num_episodes}.")
    flags = np.array([True] * num_defective + [False] * (num_episodes - num_defective))
    return [bool(f) for f in np.random.default_rng([seed, 0]).permutation(flags)]


# -- one episode (runs in a worker) -------------------------------------------------------
_WORKER_ENVS: dict = {}


def _env_for(task: TaskConfig):
    if task.name not in _WORKER_ENVS:
        _WORKER_ENVS[task.name] = LiberoPickPlaceEnv(task)
    return _WORKER_ENVS[task.name]


def simulate_demo(
    task: TaskConfig, episode_index: int, defective: bool, defect: str, seed: int, max_attempts: int,
    action_noise: float = 0.0,
):  # fmt: skip
    """Simulate one demonstration slot; return (Episode, ground-truth dict).

    The slot's reset seeds are tried in order until a clean episode succeeds (or a
    defective one fails).

    Raises:
        RuntimeError: when no attempt gives an acceptable episode.
    """
    env = _env_for(task)
    rejected = []
    for attempt in range(max_attempts):
        reset_seed = demo_seed(seed, episode_index, attempt)
        policy = ScriptedExpert(task)
        gt = {"episode_index": episode_index, "defective": defective, "defect": None, "release_fraction": None}
        if defective:
            policy = DefectivePolicy(
                policy, make_defect(defect, task), np.random.default_rng([seed, episode_index, attempt])
            )
        noise = np.random.default_rng([seed, episode_index, attempt, 1])
        ep = run_episode(env, policy, reset_seed, stop_on_success=False, stop_when_done=True,
                         action_noise=action_noise, noise_rng=noise)  # fmt: skip
        finished = bool(getattr(policy, "done", False))
        if defective:  # a quality defect (must_fail False) is kept whatever its outcome
            ok = not ep.success or not policy.defect.must_fail
        else:
            ok = ep.success_at_end and finished
        if ok:
            if defective:
                gt.update(defect=defect, **policy.defect.ground_truth())
            gt.update(
                success=bool(ep.success),
                seed=reset_seed,
                placement_redraws=env.reset_redraws,
                rejected_seeds=rejected,
                length=len(ep),
            )
            return ep, gt
        rejected.append(reset_seed)
    kind = "defective episode still succeeded" if defective else "clean expert episode failed"
    raise RuntimeError(
        f"{task.name} episode {episode_index}: the {kind} on all {max_attempts} reset seeds {rejected}. "
        "Check the task config's geometry."
    )


def check_demo(
    task: TaskConfig | str,
    episode_index: int,
    defective: bool,
    defect: str = "early_release",
    seed: int = 0,
    defect_params: dict | None = None,
) -> dict:
    """Simulate one demonstration on its first reset seed and report what the gates check.

    Returns a dict: success (LIBERO's check held at any step), success_at_end, finished
    (the expert reached its end), phase_lengths (frames per phase), sequential (phase
    labels never go backwards), tracker_agrees (replaying the recorded observations through
    a fresh PhaseTracker gives the recorded labels), object_lift (the object's highest rise
    above its start, m), the defect's ground truth, and the recorded `phase` and `action`
    arrays. `defect_params` override the defect's parameters (see `make_defect`).
    """
    task = load_task(task) if isinstance(task, str) else task
    policy = ScriptedExpert(task)
    if defective:
        policy = DefectivePolicy(
            policy, make_defect(defect, task, **(defect_params or {})), np.random.default_rng([seed, episode_index, 0])
        )
    ep = run_episode(
        _env_for(task), policy, demo_seed(seed, episode_index, 0), stop_on_success=False, stop_when_done=True
    )
    tracker = PhaseTracker(task)
    replay = [int(tracker.update(s)[0]) for s in ep.state]
    return {
        "success": ep.success,
        "success_at_end": ep.success_at_end,
        "finished": bool(policy.done),
        "phase_lengths": np.bincount(ep.phase, minlength=NUM_PHASES).tolist(),
        "sequential": bool(np.all(np.diff(ep.phase) >= 0)),
        "tracker_agrees": replay == ep.phase.tolist(),
        "object_lift": float(ep.object_pos[:, 2].max() - ep.object_pos[0, 2]),
        "ground_truth": policy.defect.ground_truth() if defective else {},
        "phase": ep.phase,
        "action": ep.action,
    }


def _episode_file(work: Path, index: int) -> Path:
    return work / f"episode_{index:05d}.npz"


def _job(args) -> int:
    task, index, defective, defect, seed, max_attempts, action_noise, work = args
    out = _episode_file(Path(work), index)
    if out.exists():
        return index
    ep, gt = simulate_demo(task, index, defective, defect, seed, max_attempts, action_noise)
    tmp = out.with_suffix(f".tmp{os.getpid()}.npz")
    fps = _env_for(task).fps
    np.savez(tmp, state=ep.state, phase=ep.phase, action=ep.action, fps=fps, ground_truth=json.dumps(gt))
    os.replace(tmp, out)
    return index


# -- a whole dataset -------------------------------------------------------------------
def _signature(task: TaskConfig, cfg: GenerateConfig) -> dict:
    return {
        "task": task_to_dict(task),
        "num_episodes": cfg.num_episodes,
        "num_defective": cfg.num_defective,
        "defect": cfg.defect,
        "seed": cfg.seed,
        "max_attempts": cfg.max_attempts,
        "action_noise": cfg.action_noise,
    }


def _prepare_work(work: Path, signature: dict) -> None:
    work.mkdir(parents=True, exist_ok=True)
    plan_file = work / "plan.json"
    if plan_file.exists():
        old = json.loads(plan_file.read_text())
        if old != signature:
            raise ValueError(
                f"{work} holds episodes generated with other settings ({plan_file}). "
                "Delete that folder, or pass another --work_dir."
            )
    else:
        plan_file.write_text(json.dumps(signature, indent=2))


def simulate_all(task: TaskConfig, cfg: GenerateConfig, work: Path) -> None:
    """Simulate every missing episode of `task` into `work`, in `cfg.num_workers` processes."""
    flags = episode_plan(cfg.num_episodes, cfg.num_defective, cfg.seed)
    jobs = [
        (task, i, flags[i], cfg.defect, cfg.seed, cfg.max_attempts, cfg.action_noise, str(work))
        for i in range(cfg.num_episodes)
        if not _episode_file(work, i).exists()
    ]
    bar = tqdm(total=cfg.num_episodes, initial=cfg.num_episodes - len(jobs), desc=f"simulate {task.name}",
               disable=not cfg.progress, unit="ep")  # fmt: skip
    if cfg.num_workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            _job(job)
            bar.update()
    else:
        # spawn: MuJoCo and LIBERO hold state that must not be shared through fork.
        with mp.get_context("spawn").Pool(min(cfg.num_workers, len(jobs))) as pool:
            for _ in pool.imap_unordered(_job, jobs):
                bar.update()
    bar.close()


def assemble_dataset(task: TaskConfig, cfg: GenerateConfig, work: Path, root: Path) -> Path:
    """Write the LeRobotDataset of `task` from the episode files in `work`; return its root.

    The dataset is written to a staging folder beside `root` and moved into place in one
    rename (`io.atomic_directory`), so `root` never holds a half-written dataset.
    """
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    # Imported here, after HF_HUB_OFFLINE is set (read at import), and only by the step that
    # writes the dataset: LeRobot's dataset class imports torch, which simulation never needs.
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()  # one bar per episode written is noise; ours suffices

    with np.load(_episode_file(work, 0)) as first:
        fps = int(first["fps"])
    with atomic_directory(root) as staging:
        dataset = LeRobotDataset.create(
            repo_id=f"{cfg.repo_id_prefix}/{task.name}",
            fps=fps,
            features=dataset_features(),
            root=staging,
            robot_type="panda",
            use_videos=False,
        )
        episodes = []
        for i in tqdm(range(cfg.num_episodes), desc=f"write {task.name}", disable=not cfg.progress, unit="ep"):
            with np.load(_episode_file(work, i)) as data:
                state, phase, action = data["state"], data["phase"], data["action"]
                gt = json.loads(str(data["ground_truth"]))
            for t in range(len(phase)):
                dataset.add_frame(
                    {
                        "observation.state": state[t],
                        PHASE_KEY: phase[t : t + 1],
                        "action": action[t],
                        "task": task.language,
                    }
                )
            dataset.save_episode()
            episodes.append(gt)
        dataset.finalize()
        write_ground_truth(
            staging,
            episodes,
            task=task.name,
            defect=cfg.defect,
            seed=cfg.seed,
            num_defective=cfg.num_defective,
            action_noise=cfg.action_noise,
        )
    return root


def generate(cfg: GenerateConfig) -> list[Path]:
    """Write one contaminated dataset per task of `cfg`; return their roots.

    Every config is validated and the contamination checked before any simulation.
    """
    if cfg.defect not in DEFECTS:
        raise ValueError(f"Unknown defect {cfg.defect!r}. Known defects: {', '.join(sorted(DEFECTS))}.")
    episode_plan(cfg.num_episodes, cfg.num_defective, cfg.seed)  # raises on a bad count
    if cfg.num_episodes < 1:
        raise ValueError("num_episodes must be at least 1.")
    tasks = [load_task(name) for name in cfg.tasks]
    out_dir = Path(cfg.output_dir)
    work_root = Path(cfg.work_dir) if cfg.work_dir else out_dir / ".work"
    roots = []
    for task in tasks:
        root = out_dir / task.name
        if root.exists() and not cfg.overwrite:
            print(f"{root} already exists; leaving it (pass --overwrite=true to regenerate).")
            roots.append(root)
            continue
        work = work_root / task.name
        _prepare_work(work, _signature(task, cfg))
        simulate_all(task, cfg, work)
        assemble_dataset(task, cfg, work, root)
        if not cfg.keep_work:
            shutil.rmtree(work, ignore_errors=True)
        print(f"wrote {root} ({cfg.num_episodes} episodes, {cfg.num_defective} with {cfg.defect})")
        roots.append(root)
    return roots


@draccus.wrap()
def main(cfg: GenerateConfig) -> None:
    generate(cfg)


if __name__ == "__main__":
    main()
