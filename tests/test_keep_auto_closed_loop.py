"""The closed-loop keep experiment's bookkeeping: which committed cell a cut may reuse, and
how auto and fixed are paired and set against the oracle."""

from __future__ import annotations

import pandas as pd
import pytest

from lerobot_phasecure.experiments.keep_auto_closed_loop import summarise, work_key

PAYLOAD = {
    "version": [1, 2],
    "stack": None,
    "cell": {"task": "t", "condition": "uniform", "seed": 0, "phase": None, "metric": None},
    "task_config": {"name": "t"},
    "dataset": {"root": "d/t", "num_episodes": 80},
    "curation": {"strategy": "uniform", "metric": "gripper_timing"},
    "keep": 60,
    "training": {"seed": 0, "epochs": 300, "batch_size": 256},
    "evaluation": {"rollouts": 30, "seed": 0},
}


def test_work_key_is_what_is_trained_not_what_chose_it():
    other = {**PAYLOAD, "stack": {"torch": "x"}, "keep": "auto", "cell": {**PAYLOAD["cell"], "condition": "oracle"}}
    other["curation"] = {"episodes": "clean"}
    assert work_key(PAYLOAD, [3, 1, 2]) == work_key(other, [1, 2, 3])
    assert work_key(PAYLOAD, [1, 2, 3]) != work_key(PAYLOAD, [1, 2, 4])
    assert work_key(PAYLOAD, [1, 2]) != work_key({**PAYLOAD, "training": {**PAYLOAD["training"], "seed": 1}}, [1, 2])


def test_auto_and_fixed_are_paired_by_task_and_seed():
    rows = []
    # auto - fixed: +10, +20 on task a; 0, -30 on task b (points).
    for task, seed, fixed, auto in [("a", 0, 10, 13), ("a", 1, 5, 11), ("b", 0, 20, 20), ("b", 1, 15, 6)]:
        for keep, successes in (("60", fixed), ("auto", auto)):
            rows.append({"config": "c", "task": task, "ranking": "uniform", "keep": keep, "seed": seed,
                         "successes": successes, "rollouts": 30, "num_kept": 16 if keep == "auto" else 60,
                         "defective_kept": 0 if keep == "auto" else 44})  # fmt: skip
    oracle = {("a", 0): 0.5, ("a", 1): 0.5, ("b", 0): 1.0, ("b", 1): 1.0}
    out = summarise(pd.DataFrame(rows), oracle, fixed_keep=60).set_index("task")
    assert out.loc["a", "auto_minus_fixed"] == pytest.approx(15.0)
    assert (out.loc["a", "wins"], out.loc["a", "losses"]) == (2, 0)
    assert out.loc["b", "auto_minus_fixed"] == pytest.approx(-15.0)
    assert (out.loc["b", "ties"], out.loc["b", "losses"]) == (1, 1)
    assert out.loc["pooled", "auto_minus_fixed"] == pytest.approx(0.0)
    assert out.loc["a", "auto_of_oracle"] == pytest.approx((12 / 30) / 0.5)
    assert out.loc["a", "auto_kept"] == "16" and out.loc["a", "auto_clean_kept"] == "16"
