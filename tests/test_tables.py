"""The experiment tables' statistics, on hand-made cell results with known answers."""

import json

import numpy as np
import pandas as pd
import pytest

from lerobot_phasecure.experiments.tables import (
    bootstrap_ci,
    candidates_frame,
    held_out_paired_frame,
    paired_frame,
    swept_global,
    timing_frame,
)


def runs(rows):
    return pd.DataFrame(
        [{"task": t, "condition": c, "seed": s, "success": v, "kept": tuple(k)} for t, c, s, v, k in rows]
    )


def test_bootstrap_interval_brackets_the_mean_and_is_empty_for_one_seed():
    lo, hi = bootstrap_ci(np.array([10.0, 20.0, 30.0, 40.0, 50.0]))
    assert lo < 30.0 < hi and 10.0 <= lo and hi <= 50.0
    assert bootstrap_ci(np.array([7.0, 7.0, 7.0])) == (7.0, 7.0)
    assert all(np.isnan(bootstrap_ci(np.array([5.0]))))


def test_paired_differences_use_only_the_seeds_both_conditions_ran():
    frame = runs(
        [
            ("t1", "phase_gated", 42, 100.0, [1, 2]),
            ("t1", "uniform", 42, 70.0, [1, 3]),
            ("t1", "phase_gated", 0, 50.0, [1, 2]),
            ("t1", "uniform", 0, 50.0, [1, 3]),
            ("t1", "phase_gated", 7, 40.0, [1, 2]),
            ("t1", "uniform", 7, 60.0, [1, 3]),
            ("t1", "phase_gated", 1, 90.0, [1, 2]),  # uniform did not run seed 1: left out
            ("t2", "phase_gated", 42, 80.0, [4]),
            ("t2", "uniform", 42, 80.0, [4]),
            ("t1", "contaminated", 42, 20.0, [1, 2, 3]),
        ]
    )
    table = paired_frame(
        frame,
        ["t1", "t2"],
        pairs=(("phase_gated", "uniform"), ("weighted", "uniform"), ("phase_gated", "contaminated")),
    )
    t1 = table[table.task == "t1"].iloc[0]
    assert (t1.seeds, t1.wins, t1.ties, t1.losses) == (3, 1, 1, 1)
    assert t1.mean_a_minus_b == pytest.approx((30.0 + 0.0 - 20.0) / 3, abs=0.05)
    assert t1.ci_low <= t1.mean_a_minus_b <= t1.ci_high and not t1.same_episodes
    t2 = table[table.task == "t2"].iloc[0]
    assert t2.same_episodes and t2.mean_a_minus_b == 0.0
    pooled = table[table.task == "all tasks"].iloc[0]
    assert (table.task == "all tasks").sum() == 1  # only the pair that two tasks ran is pooled
    assert pooled.seeds == 4 and pooled.mean_a_minus_b == pytest.approx(10.0 / 4, abs=0.05)
    assert not (table.a == "weighted").any()  # a condition that never ran has no row


def test_held_out_comparison_leaves_out_the_sweep_seed_and_the_pairs_it_did_not_choose():
    frame = runs(
        [
            ("t1", "phase_gated", 42, 100.0, [1]),
            ("t1", "uniform", 42, 40.0, [2]),  # chosen on seed 42
            ("t1", "phase_gated", 0, 50.0, [1]),
            ("t1", "uniform", 0, 60.0, [2]),
            ("t1", "phase_gated", 7, 30.0, [1]),
            ("t1", "uniform", 7, 50.0, [2]),
            ("t1", "global", 42, 10.0, [3]),
            ("t1", "global", 0, 20.0, [3]),
        ]
    )
    full = paired_frame(frame, ["t1"], pairs=(("phase_gated", "uniform"),))
    held = held_out_paired_frame(frame, ["t1"], sweep_seed=42)
    assert full.iloc[0].mean_a_minus_b == pytest.approx((60.0 - 10.0 - 20.0) / 3, abs=0.05)
    row = held[(held.a == "phase_gated") & (held.b == "uniform")].iloc[0]
    assert (row.seeds, row.wins, row.losses, row.mean_a_minus_b) == (2, 0, 2, -15.0)  # the win on 42 is gone
    assert not ((held.a == "uniform") & (held.b == "global")).any()  # neither chosen on the sweep seed
    assert ((held.a == "phase_gated") & (held.b == "global")).any()


def test_metric_choice_compares_the_sweep_with_the_sweep_free_choice():
    from lerobot_phasecure.experiments.detection import choice_frame

    sweep = {
        "PREGRASP": "knn_distance",
        "DESCEND": "smoothness",
        "LIFT": "gripper_timing",
        "TRANSPORT": "gripper_timing",
    }
    free = {**sweep, "DESCEND": "isolation_forest"}
    rows = [
        ("phase_gated", "mean", sweep),
        ("sweep_free", "mean", free),
        ("sweep_free", "worst_phase", sweep),
        ("label_best", "mean", sweep),
    ]
    detection = pd.DataFrame(
        [{"task": "t", "strategy": s, "aggregate": a, "metrics": json.dumps(m)} for s, a, m in rows]
        + [{"task": "u", "strategy": "sweep_free", "aggregate": "mean", "metrics": json.dumps(free)}]
    )
    choice = choice_frame(detection)
    t = choice[choice.task == "t"].set_index("phase")
    assert t["sweep_free_agrees"].tolist() == [True, False, True, True]
    assert t.loc["DESCEND", "sweep_free"] == "isolation_forest" and t.loc["DESCEND", "sweep"] == "smoothness"
    u = choice[choice.task == "u"]  # no sweep yet: nothing to agree with
    assert (u["sweep"] == "").all() and u["sweep_free_agrees"].isna().all()


def test_global_candidates_are_compared_with_global_and_uniform_on_shared_seeds():
    from types import SimpleNamespace

    cfg = SimpleNamespace(tasks=["t1", "t2"], candidates=["gripper_timing", "smoothness"], sweep_seed=0)
    rows = [
        ("t1", "global:gripper_timing", 42, 80.0, [1]),
        ("t1", "global:gripper_timing", 0, 60.0, [1]),
        ("t1", "global:smoothness", 42, 40.0, [2]),
        ("t1", "global:smoothness", 0, 20.0, [2]),
        ("t1", "global", 42, 40.0, [2]),
        ("t1", "global", 0, 20.0, [2]),
        ("t1", "uniform", 42, 70.0, [1]),
    ]  # uniform ran one seed only
    frame = runs(rows).assign(defective_kept=[44, 44, 47, 47, 47, 47, 44], auroc=[1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 1.0])
    table = candidates_frame(frame, cfg)
    assert table["task"].tolist() == ["t1", "t1"]  # t2 ran nothing: no rows
    gt = table.set_index("metric").loc["gripper_timing"]
    assert (gt.seeds, gt["mean"], gt.minus_global, gt.minus_uniform) == (2, 70.0, 40.0, 10.0)
    assert gt.best and not table.set_index("metric").loc["smoothness", "best"]
    assert table.set_index("metric").loc["smoothness", "minus_global"] == 0.0
    assert table.set_index("metric")["chosen_on_sweep_seed"].to_dict() == {"gripper_timing": True, "smoothness": False}
    assert gt.sweep_seed_success == 60.0
    swept = swept_global(frame, table)  # the chosen candidate's runs, renamed
    assert set(swept.condition) == {"global_swept"} and sorted(swept.success) == [60.0, 80.0]
    assert table.set_index("metric").loc["smoothness", "same_episodes_as"] == "global"  # same kept set on every seed
    assert (
        table.set_index("metric").loc["gripper_timing", "same_episodes_as"] == "uniform"
    )  # uniform kept [1] on the one seed it ran


def test_global_candidates_choose_nothing_while_candidates_are_still_running():
    """A partial grid must not name a best or a swept global: the missing candidate could win."""
    from types import SimpleNamespace

    cfg = SimpleNamespace(tasks=["t"], candidates=["gripper_timing", "smoothness", "knn_distance"], sweep_seed=0)
    rows = [
        ("t", "global:gripper_timing", 0, 60.0, [1]),
        ("t", "global:gripper_timing", 42, 80.0, [1]),
        ("t", "global:smoothness", 0, 20.0, [2]),
        ("t", "global:smoothness", 42, 40.0, [2]),
        ("t", "global:knn_distance", 42, 90.0, [3]),
    ]  # knn has not run on the sweep seed yet
    frame = runs(rows).assign(defective_kept=44, auroc=0.5)
    table = candidates_frame(frame, cfg)
    assert len(table) == 3 and not table["best"].any() and not table["chosen_on_sweep_seed"].any()
    assert swept_global(frame, table).empty
    done = runs(rows + [("t", "global:knn_distance", 0, 10.0, [3])]).assign(defective_kept=44, auroc=0.5)
    table = candidates_frame(done, cfg).set_index("metric")
    assert table["chosen_on_sweep_seed"].to_dict() == {
        "gripper_timing": True,
        "smoothness": False,
        "knn_distance": False,
    }
    assert table["best"].to_dict() == {"gripper_timing": True, "smoothness": False, "knn_distance": False}


def test_timing_shares_count_each_run_cell_once():
    cell = dict(
        curate_s=0.0, train_s=30.0, sim_s=60.0, policy_s=6.0, eval_s=70.0, total_s=100.0, env_steps=600, rollouts=2
    )
    frame = pd.DataFrame(
        [
            {"condition": "global", "same_work_as": None, **cell},
            {"condition": "global:smoothness", "same_work_as": "global", **cell},  # not run
            {"condition": "global:knn_distance", "same_work_as": None, **cell, "train_s": 10.0, "total_s": 80.0},
        ]
    )
    table = timing_frame(frame).set_index("cells")
    assert table.loc["global:<candidate>", "run"] == 1 and table.loc["global", "run"] == 1
    assert table.loc["global", "train_pct"] == 30.0 and table.loc["global", "sim_pct"] == 60.0
    assert table.loc["global", "other_pct"] == 4.0  # evaluation outside simulator and policy
    assert table.loc["global", "steps_per_rollout"] == 300.0 and table.loc["global", "sim_ms_per_step"] == 100.0
    assert table.loc["all", "run"] == 2 and table.loc["all", "min_per_cell"] == round(180 / 2 / 60, 2)


def test_detection_keeps_the_rows_of_tasks_without_a_dataset_here(tmp_path):
    """A part run (or a machine holding only some datasets) rewrites the detection table;
    the tasks it cannot recompute keep their rows if they came from the same dataset."""
    from lerobot_phasecure.experiments.cells import dataset_dir
    from lerobot_phasecure.experiments.config import load_experiment
    from lerobot_phasecure.experiments.detection import write_detection

    cfg = load_experiment("paper")
    cfg.data_dir = str(tmp_path / "no-datasets")  # no task's dataset exists here
    results = tmp_path / "results"
    (results / cfg.name).mkdir(parents=True)
    same, other = dataset_dir(cfg).name, "early_release-n10-c2-seed0-noise0-v1"
    pd.DataFrame(
        [
            {
                "task": "libero_goal_8",
                "dataset": same,
                "defect": cfg.defect,
                "strategy": "uniform",
                "aggregate": "mean",
                "metrics": "gripper_timing",
                "auroc": 1.0,
                "defective_kept": 44,
                "of_defective": 64,
            },
            {
                "task": "libero_object_0",
                "dataset": same,
                "defect": cfg.defect,
                "strategy": "uniform",
                "aggregate": "mean",
                "metrics": "gripper_timing",
                "auroc": 0.9,
                "defective_kept": 45,
                "of_defective": 64,
            },
            {
                "task": "libero_spatial_0",
                "dataset": other,
                "defect": cfg.defect,
                "strategy": "uniform",
                "aggregate": "mean",
                "metrics": "gripper_timing",
                "auroc": 0.5,
                "defective_kept": 50,
                "of_defective": 64,
            },
        ]
    ).to_csv(results / cfg.name / "detection.csv", index=False)
    frame = write_detection(cfg, results)
    # Kept in the configuration's task order; the row from another dataset is dropped.
    assert frame["task"].tolist() == ["libero_object_0", "libero_goal_8"]
    assert frame["auroc"].tolist() == [0.9, 1.0]
    assert pd.read_csv(results / cfg.name / "detection.csv")["task"].tolist() == ["libero_object_0", "libero_goal_8"]
