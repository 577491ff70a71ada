"""The replication's parts: the `labels` condition (metrics chosen from a few labelled
episodes, the ground truth playing the labeller) and the hierarchical bootstrap that pools
dataset draws."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from lerobot_phasecure.engine.curation import curate
from lerobot_phasecure.engine.diagnostics import load_ground_truth
from lerobot_phasecure.engine.metric_choice import select_from_labels
from lerobot_phasecure.experiments.cells import Cell, curate_cell, curation_spec, draw_labels
from lerobot_phasecure.experiments.config import EXPERIMENTS_DIR, load_experiment
from lerobot_phasecure.experiments.replication import (
    draws_needed,
    hierarchical_bootstrap,
    paired_diffs,
    paired_table,
    projected_half_width,
    same_draw_table,
    variance_components,
)


def test_labels_condition_labels_from_the_ground_truth_and_curates_with_what_select_chose(contaminated_dataset):
    cfg = load_experiment("replication_draw1")
    spec = curation_spec(Cell("pick_place", "labels", 42), cfg, None)
    assert spec["labels"] == {"good": 4, "bad": 4, "seed": 0}  # no sweep selection needed
    truth = load_ground_truth(contaminated_dataset)
    kept, auroc = curate_cell(contaminated_dataset, spec, 12, truth)

    labels = spec["labelled"]
    assert len(labels["good"]) == 4 and len(labels["bad"]) == 4
    assert not truth.loc[labels["good"], "defective"].any() and truth.loc[labels["bad"], "defective"].all()
    # The same cell on any training seed labels the same episodes: the label seed is the config's.
    again = curation_spec(Cell("pick_place", "labels", 7), cfg, None)
    curate_cell(contaminated_dataset, again, 12, truth)
    assert again["labelled"] == labels and "candidates" not in again

    chosen = select_from_labels(contaminated_dataset, labels, cfg.candidates)
    assert spec["phase_metrics"] == chosen.phase_metrics and spec["directions"] == dict(chosen.directions)
    assert kept == curate(contaminated_dataset, "phase_gated", selection=chosen, keep=12).kept_episodes
    assert 0.0 <= auroc <= 1.0

    # Another label seed draws other episodes.
    other = {**spec, "labels": {"good": 4, "bad": 4, "seed": 1}, "candidates": cfg.candidates}
    other.pop("labelled")
    curate_cell(contaminated_dataset, other, 12, truth)
    assert other["labelled"] != labels


def test_draw_labels_takes_each_class_from_its_own_episodes():
    clean, defective = np.arange(0, 16), np.arange(16, 80)
    labels = draw_labels(clean, defective, 4, 4, seed=3)
    assert set(labels["good"]) <= set(clean) and set(labels["bad"]) <= set(defective)
    assert len(set(labels["good"])) == 4 and labels == draw_labels(clean, defective, 4, 4, seed=3)


def _runs(values: dict[tuple[str, str], dict[str, list[float]]]) -> pd.DataFrame:
    """Runs from {(task, draw): {condition: success per seed}}."""
    rows = []
    for (task, draw), conds in values.items():
        for condition, successes in conds.items():
            rows += [{"task": task, "draw": draw, "condition": condition, "seed": s, "success": v}
                     for s, v in enumerate(successes)]  # fmt: skip
    return pd.DataFrame(rows)


def test_pairs_are_matched_by_task_draw_and_seed():
    runs = _runs(
        {
            ("t", "d0"): {"a": [50, 60, 70], "b": [40, 40]},  # b lacks seed 2
            ("t", "d1"): {"a": [10, 20], "b": [30, 20]},
        }
    )
    diffs = paired_diffs(runs, "a", "b")
    assert diffs["t"]["d0"].tolist() == [10, 20] and diffs["t"]["d1"].tolist() == [-20, 0]


def test_hierarchical_interval_sees_the_spread_between_draws_that_seeds_alone_hide():
    # Seeds agree within each draw; the draws disagree (+20 and -20). A seeds-only
    # bootstrap of the pooled seeds would still be wide here; the point is that the
    # interval covers both draws' values and is centred on their mean.
    one_task = {"t": {"d0": np.array([20.0, 21, 19, 20, 20]), "d1": np.array([-20.0, -21, -19, -20, -20])}}
    est, lo, hi = hierarchical_bootstrap(one_task, n=4000)["t"]
    assert est == pytest.approx(0.0)
    assert lo < -15 and hi > 15  # resampling draws: a replicate is often one draw twice
    s2_draw, s2_seed, seeds = variance_components(one_task["t"])
    # Draw means +20 and -20: their variance (ddof 1) is 800, less the seeds' share 0.5 / 5.
    assert s2_seed == pytest.approx(0.5) and seeds == 5
    assert s2_draw == pytest.approx(800 - 0.5 / 5)

    # The same seed values all in one draw: no between-draw variance can be estimated.
    single = {"t": {"d0": np.array([20.0, 21, 19, 20, 20])}}
    est, lo, hi = hierarchical_bootstrap(single, n=4000)["t"]
    assert est == pytest.approx(20.0) and 19 <= lo < hi <= 21
    assert math.isnan(variance_components(single["t"])[0])


def test_pooled_is_the_mean_of_the_tasks_each_resampled_on_its_own():
    diffs = {
        "a": {"d0": np.array([10.0, 10, 10]), "d1": np.array([10.0, 10, 10])},
        "b": {"d0": np.array([-30.0, -30, -30]), "d1": np.array([-30.0, -30, -30])},
    }
    out = hierarchical_bootstrap(diffs, n=2000)
    assert out["pooled"] == pytest.approx((-10.0, -10.0, -10.0))  # no spread anywhere: a point
    assert out["a"][0] == 10 and out["b"][0] == -30


def test_projected_half_width_and_draws_needed_follow_the_components():
    comps = [(100.0, 225.0, 5.0)] * 3  # s_draw 10, s_seed 15, 5 seeds, three tasks
    per_draw = (100 + 225 / 5) * 3  # sum over tasks of draw + seed share
    assert projected_half_width(comps, 4) == pytest.approx(1.959964 * math.sqrt(per_draw / 4) / 3)
    need = draws_needed(comps, target=8.0)
    assert projected_half_width(comps, need) <= 8.0 < projected_half_width(comps, need - 1)


def test_paired_table_has_per_task_and_pooled_rows():
    values = {}
    for task, shift in (("t1", 10), ("t2", -10)):
        for d, noise in (("d0", 0), ("d1", 4)):
            values[(task, d)] = {"phase_gated": [50 + shift + noise] * 5, "uniform": [50.0, 52, 48, 50, 50]}
    table = paired_table(_runs(values), pairs=(("phase_gated", "uniform"),), n=2000).set_index("task")
    assert list(table.index) == ["t1", "t2", "pooled"]
    assert table.loc["t1", "mean_a_minus_b"] == pytest.approx(12.0)
    assert table.loc["pooled", "mean_a_minus_b"] == pytest.approx(2.0)
    assert table.loc["pooled", "draws"] == 2 and table.loc["pooled", "differences"] == 20
    assert table.loc["t1", "per_draw"] == "d0: +10.0; d1: +14.0"
    # t1's draws differ by 4 points and its seeds by 2: one draw already gives +-8 there. t2's
    # draws differ by 40 points: the target needs many.
    assert table.loc["t1", "draws_for_8"] == 1 and table.loc["t1", "half_width"] < 8
    wide = {**values, ("t2", "d1"): {"phase_gated": [80.0] * 5, "uniform": [50.0, 52, 48, 50, 50]}}
    t2 = paired_table(_runs(wide), pairs=(("phase_gated", "uniform"),), n=2000).set_index("task").loc["t2"]
    assert t2.draws_for_8 > 10 and t2.projected_half_width > 8


def test_label_draws_over_dataset_draws_label_k_episodes_on_each(contaminated_dataset, tmp_path):
    import json
    import shutil

    from lerobot_phasecure.experiments.cells import dataset_dir
    from lerobot_phasecure.experiments.label_draws import main

    truth = load_ground_truth(contaminated_dataset)
    raw = json.loads((EXPERIMENTS_DIR / "replication_draw1.json").read_text())
    configs = []
    for seed in (0, 1):  # two "dataset draws" that share the fixture's episodes
        cfg = {**raw, "name": f"draw{seed}", "tasks": ["libero_object_0"], "dataset_seed": seed,
               "num_episodes": len(truth), "num_clean": int((~truth["defective"].astype(bool)).sum()), "keep": 12,
               "data_dir": str(tmp_path / "data")}  # fmt: skip
        path = tmp_path / f"draw{seed}.json"
        path.write_text(json.dumps(cfg))
        shutil.copytree(contaminated_dataset, dataset_dir(load_experiment(path)) / "libero_object_0")
        configs.append(str(path))
    out = tmp_path / "out"
    assert main(["--configs", ",".join(configs), "--k", "4,8", "--draws", "2", "--output", str(out)]) == 0
    frame = pd.read_csv(out / "draws.csv")
    assert set(frame["dataset_draw"]) == {"draw0", "draw1"} and set(frame["k"]) == {4, 8}
    for k, sub in frame.groupby("k"):
        assert (sub["num_unlabelled"] == len(truth) - k).all()
        labelled = sub[sub.ranking == "labels:phase_gated"]["labels"].map(json.loads)
        assert all(len(lab["good"]) == k // 2 and len(lab["bad"]) == k // 2 for lab in labelled)
    assert "sweep:phase_gated" not in set(frame["ranking"])  # no sweep ran: no selection to compare
    assert "| 8 | libero_object_0 | labels:phase_gated |" in (out / "README.md").read_text()


def test_global_swept_runs_every_candidate_on_the_sweep_seed_then_the_best_on_the_others():
    from lerobot_phasecure.experiments.runner import condition_cells, swept_global_cells

    cfg = load_experiment("replication_draw1")
    first = condition_cells(cfg, "libero_goal_8", dependent=False)
    candidates = [c for c in first if c.condition.startswith("global:")]
    assert {c.seed for c in candidates} == {cfg.sweep_seed} and len(candidates) == len(cfg.candidates)
    both = dataclasses.replace(cfg, conditions=[*cfg.conditions, "global_candidates"])
    cells = condition_cells(both, "libero_goal_8", dependent=False)
    assert len(cells) == len(set(cells))  # global_candidates and global_swept share the sweep-seed cells
    assert sum(c.condition.startswith("global:") for c in cells) == len(cfg.candidates) * len(cfg.seeds)

    done = {c: {"success_rate": 0.5} for c in candidates[:-1]}
    assert swept_global_cells(cfg, "libero_goal_8", done) == []  # a candidate has not run yet
    done[candidates[-1]] = {"success_rate": 0.9}
    done[candidates[1]] = {"success_rate": 0.9}  # a tie goes to the earlier candidate
    chosen = swept_global_cells(cfg, "libero_goal_8", done)
    assert {c.condition for c in chosen} == {f"global:{cfg.candidates[1]}"}
    assert sorted(c.seed for c in chosen) == sorted(s for s in cfg.seeds if s != cfg.sweep_seed)
    assert swept_global_cells(load_experiment("paper"), "libero_goal_8", done) == []  # not asked for


def test_verdict_reads_the_pooled_row_and_says_when_draw_variance_is_unknown():
    from lerobot_phasecure.experiments.replication import verdict

    values = {}
    for task in ("t1", "t2"):
        for d, shift in (("d0", -30), ("d1", -20)):
            values[(task, d)] = {"phase_gated": [40.0 + shift, 42 + shift, 38 + shift], "uniform": [40.0, 42, 38]}
    two = paired_table(_runs(values), pairs=(("phase_gated", "uniform"),), n=2000)
    (line,) = verdict(two)
    assert "phase_gated is worse than uniform" in line and "projected" in line
    one = paired_table(_runs({k: v for k, v in values.items() if k[1] == "d0"}), pairs=(("phase_gated", "uniform"),))
    (line,) = verdict(one)
    assert "unknown" in line and "reaches" not in line


def test_unequal_seed_counts_take_the_seed_share_by_the_harmonic_mean():
    # No variance between draws: both draws centre on 0; 2 seeds in one, 10 in the other.
    rng = np.random.default_rng(0)
    small, large = rng.normal(0, 10, 2), rng.normal(0, 10, 10)
    small, large = small - small.mean(), large - large.mean()
    s2_draw, s2_seed, seeds = variance_components({"a": small, "b": large})
    assert seeds == pytest.approx(2 / (1 / 2 + 1 / 10)) and s2_draw == 0.0


def test_a_task_with_one_seed_per_draw_has_no_variance_estimate_and_no_crash():
    diffs = {"t": {"d0": np.array([10.0]), "d1": np.array([-10.0])}}
    s2_draw, s2_seed, _ = variance_components(diffs["t"])
    assert math.isnan(s2_draw) and math.isnan(s2_seed)
    runs = _runs(
        {
            ("t", "d0"): {"phase_gated": [50.0], "uniform": [40.0]},
            ("t", "d1"): {"phase_gated": [30.0], "uniform": [40.0]},
        }
    )
    row = paired_table(runs, pairs=(("phase_gated", "uniform"),), n=500).iloc[0]
    assert row.draws_for_8 is None and math.isnan(row.projected_half_width)


def test_held_out_leaves_out_each_draws_sweep_seed_for_the_sweep_chosen_pairs():
    from lerobot_phasecure.experiments.replication import held_out_table

    values = {("t", d): {"phase_gated": [10.0, 20, 30], "uniform": [0.0, 0, 0], "oracle": [1.0, 1, 1],
                         "contaminated": [0.0, 0, 0]} for d in ("d0", "d1")}  # fmt: skip
    runs = _runs(values)
    table = held_out_table(runs, {"d0": 0, "d1": 2}, n=500).set_index(["a", "b"])
    assert ("oracle", "contaminated") not in table.index  # nothing chosen on the sweep seed
    assert table.loc[("phase_gated", "uniform"), "per_draw"] == "d0: +25.0; d1: +15.0"


def test_finished_cells_reads_the_swept_globals_other_seeds_once_its_choice_is_known(tmp_path):
    import json

    from lerobot_phasecure.experiments.cells import cell_key, cell_payload
    from lerobot_phasecure.experiments.runner import cell_path, finished_cells

    cfg = dataclasses.replace(load_experiment("replication_draw1"), tasks=["libero_goal_8"])
    results = tmp_path / "results"

    def write(cell, rate):
        payload = cell_payload(cell, cfg, None)
        path = cell_path(results / cfg.name, cell)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"key": cell_key(payload), "payload": payload, "success_rate": rate}))

    rates = dict(zip(cfg.candidates, [0.2, 0.7, 0.5, 0.1, 0.3, 0.6], strict=True))
    for metric, rate in rates.items():
        write(Cell("libero_goal_8", f"global:{metric}", cfg.sweep_seed), rate)
    others = [s for s in cfg.seeds if s != cfg.sweep_seed]
    write(Cell("libero_goal_8", "global:smoothness", others[0]), 0.9)  # not the choice: never read
    done, _, _ = finished_cells(cfg, results)
    assert {c.condition for c in done} == {f"global:{m}" for m in cfg.candidates}
    assert all(c.seed == cfg.sweep_seed for c in done)

    best = max(rates, key=rates.get)
    for seed in others:
        write(Cell("libero_goal_8", f"global:{best}", seed), 0.4)
    done, _, _ = finished_cells(cfg, results)
    assert {c.seed for c in done if c.condition == f"global:{best}"} == set(cfg.seeds)
    assert Cell("libero_goal_8", "global:smoothness", others[0]) not in done


def test_same_draw_compares_the_cells_both_runs_hold_and_names_the_ones_that_differ(tmp_path):
    def cell(run, task, name, successes, kept):
        path = tmp_path / run / "cells" / task / f"{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"successes": successes, "kept_episodes": kept}))

    cell("old", "t", "uniform__s0", 10, [0, 1, 2])
    cell("new", "t", "uniform__s0", 10, [2, 1, 0])  # same set, another order
    cell("old", "t", "oracle__s0", 20, [0, 1])
    cell("new", "t", "oracle__s0", 19, [0, 1])
    cell("old", "t", "global__s0", 5, [3])
    cell("new", "t", "global__s0", 5, [4])
    cell("new", "t", "labels__s0", 7, [0])  # only in one run: not compared
    table = same_draw_table(tmp_path, "old", "new")
    row = table.iloc[0]
    assert (row.cells_compared, row.same_successes, row.same_kept_episodes) == (3, 2, 2)
    assert row.differing == "oracle__s0: 20 -> 19"
