"""Closed-loop evaluation: a policy's LIBERO success rate with a Wilson confidence interval.

A policy is any object with `reset()` and `act(obs) -> action` (see `run_episode`). Each
rollout starts from a seeded placement (evaluation seeds never overlap demonstration
seeds), runs closed-loop from reset to LIBERO's success check or the horizon, and reads
its phase from the online tracker. Rollouts run in parallel worker processes; each worker
builds its own environment and its own policy from `policy_factory`, a picklable
zero-argument callable (a class, or `functools.partial(CheckpointPolicy, path)`).

    phasecure eval --task=libero_object_0 --checkpoint=runs/x/pretrained_model
    phasecure eval --task=libero_object_0 --policy=expert    # the evaluator's own check
"""

# No `from __future__ import annotations`: draccus reads the real type of `main`'s argument.

import functools
import json
import math
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, field

import draccus
from tqdm.auto import tqdm

from lerobot_phasecure.testbed.config import TaskConfig, load_task
from lerobot_phasecure.testbed.seeds import eval_seed


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (0, 1) when n == 0."""
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import norm  # scipy only when an interval is computed

    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class EvalResult:
    """Outcome of N rollouts.

    Attributes:
        task: task name.
        successes: rollouts in which LIBERO's success check held.
        n: rollouts run.
        ci_low, ci_high: Wilson interval of the success rate at `confidence`.
        seeds, success, lengths: per rollout, its reset seed, outcome and step count.
        decided: per rollout, the step after which it was decided a failure (see
            `rollout.FailureWatch`), or None.
        steps: total environment steps over all rollouts.
        wall_seconds: wall time of the whole evaluation.
        sim_seconds: time spent inside the simulator's step, summed over workers.
        policy_seconds: time spent inside the policy's `act`, summed over workers.
    """

    task: str
    successes: int
    n: int
    ci_low: float
    ci_high: float
    confidence: float
    seeds: list[int] = field(default_factory=list)
    success: list[bool] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    decided: list[int | None] = field(default_factory=list)
    steps: int = 0
    wall_seconds: float = 0.0
    sim_seconds: float = 0.0
    policy_seconds: float = 0.0

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else 0.0

    def summary(self) -> str:
        return (
            f"{self.task}: success {self.successes}/{self.n} = {100 * self.rate:.1f}% "
            f"({100 * self.confidence:.0f}% Wilson CI {100 * self.ci_low:.1f}-{100 * self.ci_high:.1f}%)"
        )


# -- worker side --------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(task: TaskConfig, policy_factory) -> None:
    # LIBERO (env, rollout, expert) and torch (the checkpoint) load in the workers only.
    from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv

    _WORKER["env"] = LiberoPickPlaceEnv(task)
    _WORKER["policy"] = policy_factory()


def _rollout(args) -> tuple[int, bool, int, float, float, int | None]:
    from lerobot_phasecure.testbed.rollout import run_episode

    index, seed, horizon, stop_when_decided = args
    env = _WORKER["env"]
    sim_before = env.sim_time
    ep = run_episode(
        env, _WORKER["policy"], seed, horizon=horizon, stop_on_success=True, stop_when_decided=stop_when_decided,
        record=False,
    )  # fmt: skip
    return index, ep.success, env.steps, env.sim_time - sim_before, ep.policy_seconds, ep.decided_step


def evaluate(
    task: TaskConfig | str,
    policy_factory,
    num_rollouts: int = 30,
    *,
    seed: int = 0,
    num_workers: int = 2,
    horizon: int | None = None,
    confidence: float = 0.95,
    progress: bool = False,
    stop_when_decided: bool = True,
) -> EvalResult:
    """Run `num_rollouts` closed-loop rollouts of the policy `policy_factory()` builds.

    Args:
        task: a TaskConfig or a task config name.
        policy_factory: picklable zero-argument callable returning a policy object with
            `reset()` and `act(obs) -> action` (4-D numpy).
        num_rollouts: rollouts to run.
        seed: evaluation seed; rollout i resets with `eval_seed(seed, i)`.
        num_workers: worker processes (1 runs in this process).
        horizon: step limit per rollout (default: the task's).
        confidence: level of the Wilson interval.
        progress: show a progress bar.
        stop_when_decided: end a rollout once it can no longer succeed (a failure decided
            early, `rollout.FailureWatch`); False runs every failure to the horizon.
    """
    task = load_task(task) if isinstance(task, str) else task
    if num_rollouts < 1:
        raise ValueError("num_rollouts must be at least 1.")
    jobs = [(i, eval_seed(seed, i), horizon, stop_when_decided) for i in range(num_rollouts)]
    outcomes = []
    t0 = time.perf_counter()
    bar = tqdm(total=num_rollouts, desc=f"eval {task.name}", disable=not progress, unit="rollout")
    if num_workers <= 1:
        _init_worker(task, policy_factory)
        for job in jobs:
            outcomes.append(_rollout(job))
            bar.update()
    else:
        ctx = mp.get_context("spawn")  # MuJoCo state must not be shared through fork
        with ctx.Pool(
            min(num_workers, num_rollouts), initializer=_init_worker, initargs=(task, policy_factory)
        ) as pool:
            for out in pool.imap_unordered(_rollout, jobs):
                outcomes.append(out)
                bar.update()
    bar.close()
    wall = time.perf_counter() - t0
    outcomes.sort()
    success = [bool(o[1]) for o in outcomes]
    lo, hi = wilson_interval(sum(success), num_rollouts, confidence)
    return EvalResult(
        task=task.name,
        successes=sum(success),
        n=num_rollouts,
        ci_low=lo,
        ci_high=hi,
        confidence=confidence,
        seeds=[j[1] for j in jobs],
        success=success,
        lengths=[int(o[2]) for o in outcomes],
        decided=[o[5] for o in outcomes],
        steps=int(sum(o[2] for o in outcomes)),
        wall_seconds=wall,
        sim_seconds=float(sum(o[3] for o in outcomes)),
        policy_seconds=float(sum(o[4] for o in outcomes)),
    )


# -- policies the command line can build ------------------------------------------------------
def expert_factory(task: TaskConfig):
    """A picklable factory of the task's scripted expert (the evaluator's self-check)."""
    from lerobot_phasecure.testbed.expert import ScriptedExpert

    return functools.partial(ScriptedExpert, task)


def _load_checkpoint(path: str, device: str):
    import torch

    from lerobot_phasecure.testbed.checkpoint_policy import CheckpointPolicy

    # One frame at a time is far too little work for intra-op threads: a second thread only
    # adds contention on a busy machine, and the actions are bitwise equal with one.
    torch.set_num_threads(1)
    return CheckpointPolicy(path, device=device)


def checkpoint_factory(path: str, device: str = "cpu"):
    """A picklable factory that loads a saved `phase_mlp` checkpoint in each worker."""
    return functools.partial(_load_checkpoint, str(path), device)


@dataclass
class EvalConfig:
    """Options of `phasecure eval`."""

    # Task config name (a stem of lerobot_phasecure/configs/tasks/*.json) or path to a config file.
    task: str = "libero_object_0"
    # Which policy to roll out: "checkpoint" (a saved phase_mlp policy, see --checkpoint)
    # or "expert" (the scripted expert: the evaluator's own check).
    policy: str = "checkpoint"
    # Folder of a saved phase_mlp checkpoint (config.json, model.safetensors, processors).
    checkpoint: str | None = None
    # Torch device the policy runs on.
    device: str = "cpu"
    # Closed-loop rollouts.
    num_rollouts: int = 30
    # Evaluation seed: rollout i resets with a seed drawn from the evaluation range, which
    # never overlaps the demonstration seeds.
    seed: int = 0
    # Worker processes (1 runs in this process).
    num_workers: int = 2
    # Step limit per rollout (default: the task's horizon).
    horizon: int | None = None
    # Level of the Wilson confidence interval.
    confidence: float = 0.95
    # End a rollout once it can no longer succeed (the object released and at rest away
    # from the target in the last phase); false runs every failure to the horizon.
    stop_when_decided: bool = True
    # Write the per-rollout results to this JSON file.
    output_json: str | None = None


def run(cfg: EvalConfig) -> EvalResult:
    """Evaluate the policy `cfg` names; print and return the result. Checks run first."""
    task = load_task(cfg.task)
    if cfg.policy == "expert":
        factory = expert_factory(task)
    elif cfg.policy == "checkpoint":
        if not cfg.checkpoint:
            raise SystemExit("phasecure eval: --checkpoint=PATH is required with --policy=checkpoint.")
        if not os.path.isdir(cfg.checkpoint):
            raise SystemExit(f"phasecure eval: checkpoint folder {cfg.checkpoint!r} does not exist.")
        factory = checkpoint_factory(cfg.checkpoint, cfg.device)
    else:
        raise SystemExit(f"phasecure eval: unknown --policy={cfg.policy!r} (checkpoint or expert).")
    result = evaluate(
        task, factory, cfg.num_rollouts, seed=cfg.seed, num_workers=cfg.num_workers,
        horizon=cfg.horizon, confidence=cfg.confidence, progress=True, stop_when_decided=cfg.stop_when_decided,
    )  # fmt: skip
    print(result.summary())
    if cfg.output_json:
        with open(cfg.output_json, "w") as fh:
            json.dump({**asdict(result), "rate": result.rate, "checkpoint": cfg.checkpoint}, fh, indent=1)
    return result


@draccus.wrap()
def main(cfg: EvalConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
