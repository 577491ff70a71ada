"""Experiment configurations: the shipped ones load, bad ones stop before any work."""

import json

import pytest

from lerobot_phasecure.experiments.cells import Cell, cell_key, cell_payload
from lerobot_phasecure.experiments.config import EXPERIMENTS_DIR, ExperimentConfigError, load_experiment


@pytest.mark.parametrize("name", sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.json")))
def test_shipped_configs_load(name):
    cfg = load_experiment(name)
    assert cfg.keep <= cfg.num_episodes and cfg.seeds


@pytest.mark.parametrize("draw", [0, 1, 2, 3])
def test_replication_draws_are_the_paper_on_their_own_dataset_seed(draw):
    paper, cfg = load_experiment("paper"), load_experiment(f"replication_draw{draw}")
    same = {k: v for k, v in paper.to_dict().items() if k not in ("name", "notes", "conditions", "dataset_seed")}
    assert {k: cfg.to_dict()[k] for k in same} == same
    assert cfg.dataset_seed == draw and cfg.name == f"replication_draw{draw}"
    need = {"oracle", "contaminated", "uniform", "global_swept", "phase_gated", "phase_gated_threshold"}
    assert need | {"sweep_free", "labels"} <= set(cfg.conditions)


def test_paper_config_is_the_papers_protocol():
    cfg = load_experiment("paper")
    assert (cfg.num_episodes, cfg.num_clean, cfg.keep, cfg.rollouts, cfg.threshold) == (80, 16, 60, 30, 0.6)
    assert cfg.seeds == [42, 0, 7, 1, 2] and len(cfg.tasks) == 3
    assert cfg.global_metric.reason and cfg.uniform_metric.reason


@pytest.mark.parametrize(
    "edit, message",
    [
        ({"tasks": ["libero_object_99"]}, "task 'libero_object_99'"),
        ({"candidates": ["gripper_timing", "vibes"]}, "unknown metric 'vibes'"),
        ({"conditions": ["oracle", "best_guess"]}, "unknown condition 'best_guess'"),
        ({"seeds": []}, "seeds is empty"),
        ({"keep": 81}, "keep=81 must be in 1..num_episodes=80"),
        ({"num_clean": 0}, "num_clean=0"),
        ({"colour": "blue"}, "unknown field"),
        ({"threshold": 60}, "threshold=60 is a success rate"),
        ({"labels": {"good": 4, "bad": 4}}, "labels=.* must be"),
        ({"labels": {"good": 17, "bad": 4, "seed": 0}, "conditions": ["labels"]}, "labels asks for 17 clean"),
    ],
)
def test_bad_configs_are_refused(tmp_path, edit, message):
    raw = {**json.loads((EXPERIMENTS_DIR / "paper.json").read_text()), **edit}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(ExperimentConfigError, match=message):
        load_experiment(path)


def test_cell_keys_change_only_with_their_inputs():
    cfg = load_experiment("smoke")
    oracle, uniform = Cell(cfg.tasks[0], "oracle", 42), Cell(cfg.tasks[0], "uniform", 42)
    before = {c: cell_key(cell_payload(c, cfg, None)) for c in (oracle, uniform)}
    cfg.uniform_metric.metric = "smoothness"  # touches the uniform cells only
    after = {c: cell_key(cell_payload(c, cfg, None)) for c in (oracle, uniform)}
    assert before[oracle] == after[oracle] and before[uniform] != after[uniform]
    cfg.rollouts += 1  # touches every cell
    assert cell_key(cell_payload(oracle, cfg, None)) != before[oracle]


def test_a_part_of_the_run_names_only_the_experiments_tasks_and_conditions():
    from lerobot_phasecure.experiments.runner import restrict

    cfg = load_experiment("paper")
    part = restrict(cfg, ["libero_goal_8"], ["oracle", "contaminated"])
    assert part.tasks == ["libero_goal_8"] and part.conditions == ["oracle", "contaminated"]
    assert cfg.tasks != part.tasks  # the configuration itself is untouched
    with pytest.raises(ExperimentConfigError, match=r"only_tasks: \['libero_goal_9'\] not in experiment 'paper'"):
        restrict(cfg, ["libero_goal_9"], None)
    with pytest.raises(ExperimentConfigError, match="only_conditions: \\['sweep_free'\\] not in experiment 'demo'"):
        restrict(load_experiment("demo"), None, ["sweep_free"])
