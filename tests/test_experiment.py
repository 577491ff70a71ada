"""The experiment runner on the small preset, for real: LIBERO datasets, training,
closed-loop evaluation, tables; then resume and selective invalidation."""

import json
import os
import time
from pathlib import Path

import pandas as pd
import pytest

from lerobot_phasecure import curate
from lerobot_phasecure.experiments.cells import dataset_dir
from lerobot_phasecure.experiments.config import load_experiment
from lerobot_phasecure.experiments.runner import run_experiment

pytestmark = pytest.mark.libero


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    base = tmp_path_factory.mktemp("experiment")
    cfg = load_experiment("smoke")
    cfg.data_dir = str(base / "datasets")
    t0 = time.perf_counter()
    summary = run_experiment(cfg, base / "results", workers=2, work_dir=base / "work", progress=False)
    return cfg, base, summary, time.perf_counter() - t0


def cells_dir(base, cfg, results=None):
    return (results or base / "results") / cfg.name / "cells" / cfg.tasks[0]


@pytest.fixture
def own_copy(smoke, tmp_path):
    """The smoke run's results copied for a test that changes them: no test depends on
    what another test removed or rewrote."""
    import shutil

    cfg, base, _, _ = smoke
    shutil.copytree(base / "results", tmp_path / "results")
    return cfg, base, tmp_path / "results"


def test_every_cell_and_table_is_written(smoke):
    cfg, base, summary, _ = smoke
    results = base / "results" / cfg.name
    labels = sorted(p.stem for p in cells_dir(base, cfg).glob("*.json"))
    assert labels == sorted(
        [
            "oracle__s42",
            "global__s42",
            "uniform__s42",
            "phase_gated__s42",
            "phase_gated_threshold__s42",
            "contaminated__s42",
        ]
        + [f"sweep__{p}__gripper_timing__s42" for p in ("PREGRASP", "DESCEND", "LIFT", "TRANSPORT")]
    )
    for table in ("main", "main_bootstrap", "per_seed", "paired", "defective_kept", "selection", "sweep", "threshold"):
        assert (results / f"{table}.md").is_file() and (results / f"{table}.csv").is_file(), table
    main = pd.read_csv(results / "main.csv")
    assert set(main["condition"]) == set(cfg.conditions)
    assert summary["timing"]["cells"] == 10 and summary["timing"]["env_steps"] > 0
    assert (results / "main.png").is_file() and (results / "paired.png").is_file() and (results / "README.md").is_file()


def test_detection_table_matches_the_cells_rankings(smoke):
    cfg, base, _, _ = smoke
    results = base / "results" / cfg.name
    detection = pd.read_csv(results / "detection.csv").set_index("strategy")
    assert list(detection.index) == [
        "global:gripper_timing",
        "uniform",
        "sweep_free",
        "sweep_free_global",
        "phase_gated",
        "phase_gated_threshold",
        "worst_phase",
        "weighted",
        "sweep_free",
        "sweep_free",
        "label_best",
        "label_best",
        "label_best",
    ]
    assert detection.loc["label_best", "aggregate"].tolist() == ["mean", "worst_phase", "weighted"]
    # The same curate call as the cells: the uniform cell's ranking gives the same AUROC.
    uniform = json.loads((cells_dir(base, cfg) / "uniform__s42.json").read_text())
    assert detection.loc["uniform", "auroc"] == pytest.approx(uniform["auroc"], abs=1e-3)
    assert detection.loc["uniform", "defective_kept"] == uniform["defective_kept"]
    choice = pd.read_csv(results / "metric_choice.csv")
    selection = json.loads((results / "selection" / f"{cfg.tasks[0]}.json").read_text())["phase_metrics"]
    assert dict(zip(choice["phase"], choice["sweep"])) == selection
    assert choice["sweep_free_agrees"].all()  # one candidate: every choice is the same metric


def test_oracle_and_contaminated_are_the_ceiling_and_floor_sets(smoke):
    cfg, base, _, _ = smoke
    truth = json.loads((dataset_dir(cfg) / cfg.tasks[0] / "phasecure_ground_truth.json").read_text())["episodes"]
    clean = sorted(e["episode_index"] for e in truth if not e["defective"])
    oracle = json.loads((cells_dir(base, cfg) / "oracle__s42.json").read_text())
    contaminated = json.loads((cells_dir(base, cfg) / "contaminated__s42.json").read_text())
    assert oracle["kept_episodes"] == clean and oracle["defective_kept"] == 0
    assert contaminated["num_kept"] == cfg.num_episodes and contaminated["defective_kept"] == cfg.num_defective
    uniform = json.loads((cells_dir(base, cfg) / "uniform__s42.json").read_text())
    assert uniform["num_kept"] == cfg.keep and 0.0 <= uniform["auroc"] <= 1.0
    assert 0.0 <= uniform["success_rate"] <= 1.0 and uniform["rollouts"] == cfg.rollouts


def test_selection_file_is_read_by_curate_as_is(smoke):
    cfg, base, _, _ = smoke
    path = base / "results" / cfg.name / "selection" / f"{cfg.tasks[0]}.json"
    selection = json.loads(path.read_text())
    assert set(selection["phase_metrics"]) == {"PREGRASP", "DESCEND", "LIFT", "TRANSPORT"}
    result = curate(dataset_dir(cfg) / cfg.tasks[0], "phase_gated", selection=path, keep=cfg.keep)
    gated = json.loads((cells_dir(base, cfg) / "phase_gated__s42.json").read_text())
    assert result.kept_episodes == gated["kept_episodes"]


def test_a_rerun_skips_finished_cells_and_a_change_reruns_only_what_it_touches(own_copy, smoke):
    import copy

    cfg, base, results = own_copy
    first_wall = smoke[3]
    cells = cells_dir(base, cfg, results)
    files = {p.name: p.stat().st_mtime_ns for p in cells.glob("*.json")}
    recorded = smoke[2]["timing"]["wall_seconds"]
    t0 = time.perf_counter()
    summary = run_experiment(cfg, results, workers=2, work_dir=base / "work", progress=False)
    resumed = time.perf_counter() - t0
    assert {p.name: p.stat().st_mtime_ns for p in cells.glob("*.json")} == files
    assert resumed < first_wall / 3
    # The resumed run's wall time is added to the first run's, not put in its place.
    assert recorded < summary["timing"]["wall_seconds"] <= recorded + resumed

    changed_cfg = copy.deepcopy(cfg)  # the shared configuration stays as the smoke run made it
    changed_cfg.global_metric.metric = "gripper_timing"
    run_experiment(changed_cfg, results, workers=2, work_dir=base / "work", progress=False)
    changed = {p.name for p in cells.glob("*.json") if p.stat().st_mtime_ns != files[p.name]}
    assert changed == {"global__s42.json"}
    assert json.loads((cells / "global__s42.json").read_text())["curation"]["metric"] == "gripper_timing"


def test_results_notebook_draws_the_tables(smoke):
    import nbformat
    from nbclient import NotebookClient

    cfg, base, _, _ = smoke
    notebook = Path(__file__).resolve().parents[1] / "notebooks" / "results.ipynb"
    nb = nbformat.read(notebook, as_version=4)
    os.environ["PHASECURE_RESULTS"] = str(base / "results" / cfg.name)
    try:
        NotebookClient(
            nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(notebook.parent)}}
        ).execute()
    finally:
        del os.environ["PHASECURE_RESULTS"]
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert f"{cfg.name}: 10 cells" in outputs
    tables = "".join(
        o.get("data", {}).get("text/plain", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert "mean_a_minus_b" in tables and "phase_gated" in tables  # the paired differences were drawn
    assert any(
        o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
        for c in nb.cells
        for o in c.get("outputs", [])
    )


def test_ray_executor_runs_a_cell_on_a_local_ray_instance(own_copy):
    cfg, base, results = own_copy
    target = cells_dir(base, cfg, results) / "oracle__s42.json"
    before = json.loads(target.read_text())
    target.unlink()
    run_experiment(cfg, results, workers=1, executor="ray", work_dir=base / "work", progress=False)
    after = json.loads(target.read_text())
    assert after["key"] == before["key"] and after["kept_episodes"] == before["kept_episodes"]
    import ray

    try:  # the local instance's workers run at this process's priority, not Ray's default niceness 15
        assert ray.get(ray.remote(num_cpus=1)(lambda: os.nice(0)).remote()) == os.nice(0)
    finally:
        ray.shutdown()


def test_a_part_of_the_run_reuses_the_whole_runs_cells(smoke):
    cfg, base, _, _ = smoke
    oracle = cells_dir(base, cfg) / "oracle__s42.json"
    before = oracle.stat().st_mtime_ns
    t0 = time.perf_counter()
    summary = run_experiment(
        cfg, base / "results", workers=1, work_dir=base / "work", progress=False, only_conditions=["oracle"]
    )
    assert time.perf_counter() - t0 < 30, "the part re-ran a finished cell"
    assert oracle.stat().st_mtime_ns == before
    assert summary["timing"]["cells"] == 10  # the tables still hold every finished cell


def test_tables_only_rebuilds_tables_from_finished_cells(own_copy):
    from lerobot_phasecure.experiments.runner import collect_results

    cfg, base, root = own_copy
    results = root / cfg.name
    (results / "main.md").unlink()
    (cells_dir(base, cfg, root) / "uniform__s42.json").unlink()  # an unfinished cell
    summary = collect_results(cfg, root)
    assert summary["timing"]["cells"] == 9
    assert "uniform" not in pd.read_csv(results / "main.csv")["condition"].tolist()


def test_a_cell_doing_another_cells_work_is_not_run_again(own_copy):
    import dataclasses

    cfg, base, results = own_copy
    cells = cells_dir(base, cfg, results)
    original = json.loads((cells / "global__s42.json").read_text())
    metric = original["curation"]["metric"]
    both = dataclasses.replace(cfg, conditions=[*cfg.conditions, "global_candidates"], candidates=[metric])
    twin_path = cells / f"global-{metric}__s42.json"

    # Finished under one name: written for the other without running anything.
    before = (cells / "global__s42.json").stat().st_mtime_ns
    t0 = time.perf_counter()
    run_experiment(
        both, results, workers=1, work_dir=base / "work", progress=False, only_conditions=["global_candidates"]
    )
    assert time.perf_counter() - t0 < 30, "the twin cell was trained and evaluated again"
    twin = json.loads(twin_path.read_text())
    assert (cells / "global__s42.json").stat().st_mtime_ns == before
    assert twin["same_work_as"] == original.get("same_work_as", "global") and twin["condition"] == f"global:{metric}"
    assert twin["kept_episodes"] == original["kept_episodes"] and twin["success_rate"] == original["success_rate"]
    assert twin["key"] != original["key"]

    # Neither finished: one run, both written.
    (cells / "global__s42.json").unlink()
    twin_path.unlink()
    run_experiment(
        both,
        results,
        workers=1,
        work_dir=base / "work",
        progress=False,
        only_conditions=["global", "global_candidates"],
    )
    first, second = (json.loads(p.read_text()) for p in (cells / "global__s42.json", twin_path))
    # At most one of them trained (both may reuse a finished cell that kept the same set).
    assert second["same_work_as"] in ("global", first.get("same_work_as"))
    assert second["kept_episodes"] == first["kept_episodes"] == original["kept_episodes"]
    assert second["success_rate"] == first["success_rate"]


def test_the_training_key_is_the_kept_set_and_settings_not_the_condition():
    from lerobot_phasecure.experiments.cells import Cell, cell_payload, training_key

    cfg = load_experiment("smoke")
    uniform, global_ = (cell_payload(Cell("libero_object_0", c, 42), cfg, None) for c in ("uniform", "global"))
    assert uniform["curation"] != global_["curation"]
    assert training_key(uniform, [3, 1, 2]) == training_key(global_, [1, 2, 3])
    assert training_key(uniform, [1, 2, 3]) != training_key(global_, [1, 2, 4])
    other_seed = cell_payload(Cell("libero_object_0", "uniform", 0), cfg, None)
    assert training_key(other_seed, [1, 2, 3]) != training_key(uniform, [1, 2, 3])


def test_the_cell_key_hashes_the_stack():
    """A cell's key (and its training key, which finds twins) hashes the software stack."""
    from lerobot_phasecure.experiments.cells import (
        Cell,
        StackMismatchError,
        cell_key,
        cell_payload,
        check_stack,
        current_stack,
        describe_stack,
        training_key,
    )

    cfg = load_experiment("smoke")
    cell = Cell("libero_object_0", "uniform", 42)
    here = cell_payload(cell, cfg, None)
    assert here["stack"] == current_stack()
    assert {"lerobot", "torch", "mujoco", "numpy", "python", "machine"} <= set(here["stack"])
    other = cell_payload(cell, cfg, None, stack={**current_stack(), "lerobot": "0.6.1", "torch": "2.11.0"})
    assert cell_key(other) != cell_key(here)
    assert training_key(other, [1, 2, 3]) != training_key(here, [1, 2, 3])
    assert describe_stack(other["stack"]).startswith("lerobot 0.6.1, torch 2.11.0, mujoco ")
    check_stack(here)
    with pytest.raises(StackMismatchError, match="lerobot 0.6.1"):
        check_stack(other)  # run_cell's first step: a worker never runs a cell keyed for another stack


def test_every_cell_records_its_stack(smoke):
    from lerobot_phasecure.experiments.cells import current_stack

    cfg, base, summary, _ = smoke
    for path in cells_dir(base, cfg).glob("*.json"):
        result = json.loads(path.read_text())
        assert result["payload"]["stack"] == current_stack(), path.name
        if "same_work_as" not in result:
            assert result["stack"] == current_stack(), path.name
    assert json.loads((base / "results" / cfg.name / "summary.json").read_text())["cell_stack"] == current_stack()


def _restack(results: Path, stack: dict | None) -> None:
    """Rewrite every cell under `results` as a valid cell of `stack` (None: from before stack keys)."""
    from lerobot_phasecure.experiments.cells import cell_key

    for path in (results / "cells").glob("*/*.json"):
        result = json.loads(path.read_text())
        payload = {k: v for k, v in result["payload"].items() if k != "stack"}
        if stack is not None:
            payload["stack"] = stack
        result.update(payload=payload, key=cell_key(payload))
        if stack is not None:
            result["stack"] = stack
        path.write_text(json.dumps(result))


def test_a_run_on_another_stack_reuses_no_cell(smoke, tmp_path):
    """Cells made on another stack (here: the committed results' LeRobot 0.6.1 stack) are never
    reused by a run: it refuses to resume into their folder, and runs elsewhere from scratch;
    their tables can still be rewritten, labelled with their stack, from one stack only."""
    import shutil

    from lerobot_phasecure.experiments.cells import StackMismatchError, cell_key, cell_payload, current_stack
    from lerobot_phasecure.experiments.runner import cell_path, collect_results, condition_cells, load_result

    cfg, base, _, _ = smoke
    copy = tmp_path / "results"
    shutil.copytree(base / "results" / cfg.name, copy / cfg.name)
    old = {**current_stack(), "lerobot": "0.6.1", "torch": "2.11.0", "numpy": "2.2.6"}
    _restack(copy / cfg.name, old)
    files = {p: p.read_bytes() for p in (copy / cfg.name / "cells").glob("*/*.json")}

    cell = condition_cells(cfg, cfg.tasks[0], dependent=False)[0]
    assert load_result(cell_path(copy / cfg.name, cell), cell_key(cell_payload(cell, cfg, None))) is None
    with pytest.raises(
        StackMismatchError, match=r"cells on \[lerobot 0\.6\.1, torch 2\.11\.0.*this run is on \[lerobot "
    ):
        run_experiment(cfg, copy, workers=1, work_dir=base / "work", progress=False)
    assert {p: p.read_bytes() for p in files} == files  # nothing was touched

    summary = collect_results(cfg, copy)
    assert summary["timing"]["cells"] == 10 and summary["cell_stack"] == old
    assert "Cells ran on: lerobot 0.6.1, torch 2.11.0" in (copy / cfg.name / "README.md").read_text()

    # Cells from before stack keys (the committed results) are a stack of their own.
    _restack(copy / cfg.name, None)
    assert collect_results(cfg, copy)["cell_stack"] is None
    with pytest.raises(StackMismatchError, match="not recorded"):
        run_experiment(cfg, copy, workers=1, work_dir=base / "work", progress=False)
    mixed = next(iter(files))
    result = json.loads(mixed.read_text())
    result["payload"]["stack"] = old
    result["key"] = cell_key(result["payload"])
    mixed.write_text(json.dumps(result))
    with pytest.raises(StackMismatchError, match="mixes the cells of several stacks"):
        collect_results(cfg, copy)
