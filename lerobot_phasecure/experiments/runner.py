"""Run an experiment: datasets, the per-phase sweep, the selection, every condition, the
tables. Finished cells are skipped, so a killed run resumes where it stopped. A results
folder holds the cells of one software stack (`cells.current_stack`): a run on another
stack refuses to resume into it, and its tables are written from one stack's cells."""

from __future__ import annotations

import dataclasses
import json
import logging
import multiprocessing as mp
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm.auto import tqdm

from lerobot_phasecure.engine.episodes import load_episodes
from lerobot_phasecure.engine.io import atomic_write_text
from lerobot_phasecure.engine.phases import PHASE_NAMES
from lerobot_phasecure.engine.strategies import Selection
from lerobot_phasecure.experiments.cells import (
    Cell,
    StackMismatchError,
    cell_key,
    cell_payload,
    curated_set,
    current_stack,
    dataset_dir,
    describe_stack,
    payload_stack,
    run_cell,
    training_key,
)
from lerobot_phasecure.experiments.config import SELECTION_DEPENDENT, ExperimentConfig, ExperimentConfigError
from lerobot_phasecure.experiments.detection import write_detection
from lerobot_phasecure.experiments.tables import write_tables
from lerobot_phasecure.testbed.generate import GenerateConfig, generate

log = logging.getLogger(__name__)


def cell_path(results: Path, cell: Cell) -> Path:
    return results / "cells" / cell.task / f"{cell.label}.json"


def sweep_cells(cfg: ExperimentConfig, task: str) -> list[Cell]:
    return [Cell(task, "sweep", cfg.sweep_seed, phase, metric) for phase in PHASE_NAMES for metric in cfg.candidates]


def condition_cells(cfg: ExperimentConfig, task: str, dependent: bool) -> list[Cell]:
    """The condition cells of `task`, seed by seed, so that a partial run has every
    condition for its first seeds."""
    cells = []
    for seed in cfg.seeds:
        for condition in cfg.conditions:
            if (condition in SELECTION_DEPENDENT) != dependent:
                continue
            if condition == "global_candidates":
                cells += [Cell(task, f"global:{m}", seed) for m in cfg.candidates]
            elif condition == "global_swept":  # the candidates on the sweep seed; the chosen one later
                cells += [Cell(task, f"global:{m}", seed) for m in cfg.candidates] if seed == cfg.sweep_seed else []
            else:
                cells.append(Cell(task, condition, seed))
    if not dependent and "global_swept" in cfg.conditions and cfg.sweep_seed not in cfg.seeds:
        cells += [Cell(task, f"global:{m}", cfg.sweep_seed) for m in cfg.candidates]
    return list(dict.fromkeys(cells))  # global_candidates and global_swept share cells


def swept_global_cells(cfg: ExperimentConfig, task: str, done: dict[Cell, dict]) -> list[Cell]:
    """With `global_swept`: once every candidate has run as global on the sweep seed, the
    best of them (ties: the earlier candidate) on the other seeds; before that, none. The
    global analogue of the per-phase sweep, at the cost of one seed per candidate."""
    if "global_swept" not in cfg.conditions:
        return []
    on_sweep_seed = [done.get(Cell(task, f"global:{m}", cfg.sweep_seed)) for m in cfg.candidates]
    if any(r is None for r in on_sweep_seed):
        return []
    best = max(range(len(cfg.candidates)), key=lambda i: (on_sweep_seed[i]["success_rate"], -i))
    return [Cell(task, f"global:{cfg.candidates[best]}", s) for s in cfg.seeds if s != cfg.sweep_seed]


def load_result(path: Path, key: str) -> dict | None:
    """A finished cell's result, or None if absent or made from other inputs."""
    if not path.is_file():
        return None
    try:
        result = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    return result if result.get("key") == key else None


def _stack_id(stack: dict | None) -> str:
    return json.dumps(stack, sort_keys=True)


def stacks_in(results: Path) -> dict[str, int]:
    """{stack id: number of cells} of the cell files under `results/cells/` (a stack id is
    the JSON of the stack; "null" for cells from before stack keys)."""
    counts: dict[str, int] = {}
    for path in sorted((results / "cells").glob("*/*.json")):
        try:
            payload = json.loads(path.read_text())["payload"]
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
        counts[_stack_id(payload_stack(payload))] = counts.get(_stack_id(payload_stack(payload)), 0) + 1
    return counts


def check_results_stack(results: Path) -> None:
    """Refuse to run into a results folder that holds cells of another software stack:
    they would not be reused (their keys hash their stack), and the folder's tables would
    mix two stacks."""
    here = current_stack()
    other = {s: n for s, n in stacks_in(results).items() if s != _stack_id(here)}
    if other:
        found = "; ".join(f"{n} cells on [{describe_stack(json.loads(s))}]" for s, n in other.items())
        raise StackMismatchError(
            f"{results} holds {found}; this run is on [{describe_stack(here)}]. A cell is never reused on "
            "another stack and a results folder holds one stack's cells: run into another --results_dir "
            "(e.g. results/<experiment>_<stack>), or move those cells away to re-run them here."
        )


def _key_on_stack(cell: Cell, cfg: ExperimentConfig, selection: dict | None, stack: dict | None) -> str:
    """The key `cell` has under the current configuration on `stack` (None: a cell from
    before stack keys, whose payload has no stack)."""
    payload = cell_payload(cell, cfg, selection, stack=stack or {})
    if stack is None:
        payload.pop("stack")
    return cell_key(payload)


class LocalExecutor:
    """Worker processes on this machine (spawned: MuJoCo state must not be forked)."""

    def __init__(self, workers: int):
        self.workers = workers

    def map(self, fn: Callable, jobs: list[tuple]) -> Iterable:
        if self.workers <= 1:
            for job in jobs:
                yield fn(*job)
            return
        with ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(fn, *job) for job in jobs]
            for future in as_completed(futures):
                yield future.result()


class RayExecutor:
    """Cells as Ray tasks on an existing cluster (`address`), or a local Ray instance."""

    def __init__(self, address: str | None, workers: int):
        # Ray is the optional `ray` extra, imported only for --executor=ray.
        import ray

        if not ray.is_initialized():
            # Ray starts its workers at niceness 15, below everything else on the machine; on a
            # machine that is also doing other work (a CI runner, a workstation) the local
            # instance's cells then starve. A local instance runs its cells at the local
            # executor's priority; a cluster keeps its own setting.
            local = {"num_cpus": workers, "runtime_env": {"env_vars": {"RAY_worker_niceness": "0"}}}
            ray.init(address=address, log_to_driver=False, include_dashboard=False, **({} if address else local))
        self.ray = ray

    def map(self, fn: Callable, jobs: list[tuple]) -> Iterable:
        remote = self.ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(*job) for job in jobs]
        while pending:
            done, pending = self.ray.wait(pending, num_returns=1)
            yield self.ray.get(done[0])


def finished_by_training(
    results: Path, tasks: set[str] | None = None, key: Callable[[dict, list[int]], str] = training_key
) -> dict[str, dict]:
    """The finished cells of `tasks` (default: every task) under `results/cells/`, by `key`
    of their payload and kept episodes (default `training_key`: what is trained, on this
    stack); the first cell in path order wins a key. A file that does not parse, or whose
    key is not its payload's, is left out."""
    found = {}
    for path in sorted((results / "cells").glob("*/*.json")):
        if tasks is not None and path.parent.name not in tasks:
            continue
        try:
            result = json.loads(path.read_text())
            if result.get("key") == cell_key(result["payload"]):
                found.setdefault(key(result["payload"], result["kept_episodes"]), result)
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return found


def _twin(result: dict, payload: dict, key: str, curated: dict) -> dict:
    """The result of a cell that trains and evaluates exactly what `result`'s cell did
    (same kept episodes, seeds and settings), recorded without running it again: its own
    key, condition and curation (AUROC, resolved spec), `result`'s success and timing."""
    return {
        **result,
        **curated,
        "key": key,
        "payload": payload,
        **{k: payload["cell"][k] for k in ("condition", "seed", "phase", "metric")},
        "same_work_as": result.get("same_work_as") or result["payload"]["cell"]["condition"],
    }


def run_cells(
    cells: list[Cell],
    cfg: ExperimentConfig,
    results: Path,
    work_dir: Path,
    executor,
    selections: dict[str, dict],
    progress: bool = True,
) -> dict[Cell, dict]:
    """Run the cells not already finished with the same key; return every cell's result.

    Each pending cell is curated here first (a fraction of a second): a cell whose kept
    episodes, seeds and settings are those of a finished or queued cell (`training_key`;
    e.g. `global:<m>` and `global` with metric m, or a thresholded phase-gating that fell
    back to uniform everywhere) is not trained again: that cell's result is written for
    it, marked `same_work_as`."""
    out: dict[Cell, dict] = {}
    jobs, waiting, followers, queued, batches = [], {}, {}, {}, {}
    twins = finished_by_training(results, {c.task for c in cells})
    for cell in cells:
        payload = cell_payload(cell, cfg, selections.get(cell.task))
        key = cell_key(payload)
        path = cell_path(results, cell)
        done = load_result(path, key)
        if done is not None:
            out[cell] = done
            continue
        root = payload["dataset"]["root"]
        if root not in batches:
            batches[root] = load_episodes(root)
        curated = curated_set(payload, batches[root])
        work = training_key(payload, curated["kept_episodes"])
        if work in twins:
            out[cell] = _twin(twins[work], payload, key, curated)
            atomic_write_text(path, json.dumps(out[cell], indent=1) + "\n")
            continue
        if work in queued:
            followers.setdefault(queued[work], []).append((cell, payload, key, path, curated))
            continue
        queued[work] = key
        jobs.append((payload, str(work_dir)))
        waiting[key] = (cell, path)
    bar = tqdm(total=len(cells), initial=len(out), desc="cells", unit="cell", disable=not progress)
    for result in executor.map(run_cell, jobs):
        # The driver writes every result, so Ray workers need not share its file system
        # for results (they do need the datasets at the same paths).
        cell, path = waiting[result["key"]]
        atomic_write_text(path, json.dumps(result, indent=1) + "\n")
        out[cell] = result
        for cell, payload, key, path, curated in followers.get(result["key"], []):
            out[cell] = _twin(result, payload, key, curated)
            atomic_write_text(path, json.dumps(out[cell], indent=1) + "\n")
            bar.update()
        bar.update()
        bar.set_postfix_str(f"{result['task']} {result['condition']} s{result['seed']}: {result['success_rate']:.2f}")
    bar.close()
    return out


def select_metrics(cfg: ExperimentConfig, task: str, sweep: dict[Cell, dict]) -> dict:
    """The sweep's best metric per phase (ties: the earlier candidate) and its success."""
    phase_metrics, phase_success, table = {}, {}, {}
    for phase in PHASE_NAMES:
        rows = [(c.metric, sweep[c]["success_rate"]) for c in sweep if c.task == task and c.phase == phase]
        order = {m: i for i, m in enumerate(cfg.candidates)}
        rows.sort(key=lambda r: (-r[1], order[r[0]]))
        phase_metrics[phase], phase_success[phase] = rows[0]
        table[phase] = dict(rows)
    return {"phase_metrics": phase_metrics, "phase_success": phase_success, "sweep_success": table}


def ensure_datasets(cfg: ExperimentConfig, workers: int) -> None:
    generate(
        GenerateConfig(
            tasks=list(cfg.tasks),
            output_dir=str(dataset_dir(cfg)),
            num_episodes=cfg.num_episodes,
            num_defective=cfg.num_defective,
            defect=cfg.defect,
            seed=cfg.dataset_seed,
            action_noise=cfg.action_noise,
            num_workers=workers,
        )
    )


def finished_cells(cfg: ExperimentConfig, results_dir: str | Path = "results") -> tuple[dict, dict, dict]:
    """The cells of `cfg` finished so far under `results_dir/<name>/` (on whichever stack
    they ran), the sweep's selections, and {stack id: cells} of the stacks they ran on."""
    results = Path(results_dir) / cfg.name
    done, selections, stacks = {}, {}, {}
    for task in cfg.tasks:
        planned = sweep_cells(cfg, task) + condition_cells(cfg, task, dependent=False)
        path = results / "selection" / f"{task}.json"
        if path.is_file():
            saved = json.loads(path.read_text())
            selections[task] = {
                "phase_metrics": saved["phase_metrics"],
                "phase_success": saved["phase_success"],
                "sweep_success": saved.get("sweep_success", {}),
            }
            planned += condition_cells(cfg, task, dependent=True)
        for cell in planned:
            # A finished cell of this configuration on whichever stack it ran (one stack for
            # the whole folder, checked below): the tables of a folder made on another stack
            # can be rewritten, and say which stack they come from.
            path = cell_path(results, cell)
            if not path.is_file():
                continue
            try:
                result = json.loads(path.read_text())
                stack = payload_stack(result["payload"])
            except (json.JSONDecodeError, KeyError, TypeError):
                continue
            if result.get("key") == _key_on_stack(cell, cfg, selections.get(task), stack):
                done[cell] = result
                stacks.setdefault(_stack_id(stack), []).append(cell)
        # The swept global's other seeds, known once its candidates on the sweep seed are read.
        for cell in swept_global_cells(cfg, task, done):
            if cell in done:  # also planned, by global_candidates
                continue
            path = cell_path(results, cell)
            try:
                result = json.loads(path.read_text())
                stack = payload_stack(result["payload"])
            except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError):
                continue
            if result.get("key") == _key_on_stack(cell, cfg, None, stack):
                done[cell] = result
                stacks.setdefault(_stack_id(stack), []).append(cell)
    return done, selections, stacks


def collect_results(cfg: ExperimentConfig, results_dir: str | Path = "results", add_wall_seconds: float = 0.0) -> dict:
    """Write the tables from the cells finished so far (of the current configuration),
    without running anything: the state of a run that is still going or was stopped.
    `add_wall_seconds` is added to the wall time recorded by earlier parts of the run."""
    results = Path(results_dir) / cfg.name
    done, selections, stacks = finished_cells(cfg, results_dir)
    if not done:
        raise FileNotFoundError(f"No finished cells of {cfg.name} under {results}.")
    if len(stacks) > 1:
        found = "; ".join(f"{len(c)} cells on [{describe_stack(json.loads(s))}]" for s, c in stacks.items())
        raise StackMismatchError(f"{results} mixes the cells of several stacks ({found}); its tables would mix them.")
    wall = _previous_wall(results) + add_wall_seconds
    return write_tables(cfg, results, done, selections, wall_seconds=wall, data_seconds=float("nan"))


def _previous_wall(results: Path) -> float:
    """The wall time recorded by the invocations that wrote `results`' tables before (0 if
    none did; an invocation stopped before writing its tables is not counted)."""
    previous = results / "summary.json"
    wall = json.loads(previous.read_text())["timing"]["wall_seconds"] if previous.is_file() else 0.0
    return wall if wall == wall else 0.0  # NaN (unknown) counts as 0


def restrict(cfg: ExperimentConfig, tasks: list[str] | None, conditions: list[str] | None) -> ExperimentConfig:
    """`cfg` with only some of its tasks and conditions (a part of a run, e.g. one task
    first). Cell keys do not depend on the rest of the configuration, so the cells a part
    runs are the cells the whole run would run."""
    for name, chosen, known in (("tasks", tasks, cfg.tasks), ("conditions", conditions, cfg.conditions)):
        unknown = sorted(set(chosen or []) - set(known))
        if unknown:
            raise ExperimentConfigError(f"only_{name}: {unknown} not in experiment {cfg.name!r}'s {name} {known}.")
    return dataclasses.replace(
        cfg,
        tasks=[t for t in cfg.tasks if tasks is None or t in tasks],
        conditions=[c for c in cfg.conditions if conditions is None or c in conditions],
    )


def run_experiment(
    cfg: ExperimentConfig,
    results_dir: str | Path = "results",
    *,
    workers: int = 2,
    executor: str = "local",
    ray_address: str | None = None,
    work_dir: str | Path = "outputs/experiments",
    progress: bool = True,
    only_tasks: list[str] | None = None,
    only_conditions: list[str] | None = None,
) -> dict:
    """Run (or resume) the experiment and write its tables. Returns a summary.

    `only_tasks` / `only_conditions` run a part of it; the tables are then written from
    every finished cell of the whole configuration (`collect_results`)."""
    results = Path(results_dir) / cfg.name
    work = Path(work_dir) / cfg.name
    t0 = time.perf_counter()
    check_results_stack(results)
    atomic_write_text(results / "config.json", json.dumps(cfg.to_dict(), indent=2) + "\n")
    full = cfg
    part = only_tasks is not None or only_conditions is not None
    if part:
        cfg = restrict(cfg, only_tasks, only_conditions)
    ensure_datasets(cfg, workers)
    t_data = time.perf_counter() - t0
    pool = LocalExecutor(workers) if executor == "local" else RayExecutor(ray_address, workers)

    # Task by task, so that a partial run holds complete tasks: the sweep and the
    # conditions that do not need its selection first, then the ones that do.
    needs_sweep = any(c in SELECTION_DEPENDENT for c in cfg.conditions)
    done: dict[Cell, dict] = {}
    selections = {}
    for task in cfg.tasks:
        # Main conditions first, then the sweep, then the candidate metrics as global: a
        # run stopped early still holds the conditions that the main table needs.
        independent = condition_cells(cfg, task, dependent=False)
        candidates = [c for c in independent if c.condition.startswith("global:")]
        main = [c for c in independent if not c.condition.startswith("global:")]
        first = main + (sweep_cells(cfg, task) if needs_sweep else []) + candidates
        done.update(run_cells(first, cfg, results, work, pool, {}, progress))
        swept = swept_global_cells(cfg, task, done)
        if not needs_sweep:
            done.update(run_cells(swept, cfg, results, work, pool, {}, progress))
            continue
        selection = select_metrics(
            cfg, task, {c: r for c, r in done.items() if c.condition == "sweep" and c.task == task}
        )
        selections[task] = selection
        Selection(
            phase_metrics=selection["phase_metrics"],
            phase_success=selection["phase_success"],
            uniform_metric=cfg.uniform_metric.metric,
            threshold=cfg.threshold,
            extra={"task": task, "sweep_success": selection["sweep_success"], "sweep_seed": cfg.sweep_seed},
        ).save(results / "selection" / f"{task}.json")
        done.update(
            run_cells(
                condition_cells(cfg, task, dependent=True) + swept, cfg, results, work, pool, selections, progress
            )
        )
    elapsed = time.perf_counter() - t0
    write_detection(full, results_dir)
    if part:
        return collect_results(full, results_dir, add_wall_seconds=elapsed)
    # A resumed run adds the wall time of the earlier parts that wrote tables.
    wall = _previous_wall(results) + elapsed
    return write_tables(cfg, results, done, selections, wall_seconds=wall, data_seconds=t_data)
