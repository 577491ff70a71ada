"""Task configs, seeds and bad input: every error is raised before any simulation runs."""

import json

import pytest

from lerobot_phasecure.testbed.config import TASKS_DIR, TaskConfigError, available_tasks, load_task, validate_task
from lerobot_phasecure.testbed.evaluate import wilson_interval
from lerobot_phasecure.testbed.generate import GenerateConfig, episode_plan, generate
from lerobot_phasecure.testbed.seeds import DEMO_SEED_RANGE, EVAL_SEED_RANGE, demo_seed, eval_seed

THREE_TASKS = ["libero_goal_8", "libero_object_0", "libero_spatial_0"]


def _raw(name="libero_object_0"):
    return json.loads((TASKS_DIR / f"{name}.json").read_text())


def test_the_three_tasks_load_and_differ():
    assert set(THREE_TASKS) <= set(available_tasks())
    tasks = [load_task(n) for n in THREE_TASKS]
    assert len({(t.suite, t.task_id) for t in tasks}) == 3
    assert all(t.language and t.bddl_file.endswith(".bddl") for t in tasks)


def test_a_fourth_task_needs_only_a_config(tmp_path):
    raw = _raw()
    raw.update(name="libero_object_5", task_id=5, object="tomato_sauce_1")
    path = tmp_path / "libero_object_5.json"
    path.write_text(json.dumps(raw))
    task = load_task(path)
    assert task.name == "libero_object_5" and "tomato sauce" in task.language


@pytest.mark.parametrize(
    "change, message",
    [
        ({"suite": "libero_nonexistent"}, "Unknown LIBERO suite"),
        ({"task_id": 99}, "has tasks 0..9"),
        ({"object": "teapot_1"}, "object='teapot_1' is not in"),
        ({"target": "sink_1"}, "target='sink_1' is not in"),
        ({"descend_steps": 0}, "descend_steps must be at least 2"),
        ({"grasp_offset": [0, 0]}, "grasp_offset must be a list of 3 numbers"),
        ({"colour": "red"}, "unknown field(s) colour"),
    ],
)
def test_bad_configs_are_rejected_with_a_clear_message(change, message):
    raw = {**_raw(), **change}
    with pytest.raises(TaskConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate_task(raw)


def test_a_missing_field_is_named():
    raw = _raw()
    del raw["lift_steps"]
    with pytest.raises(TaskConfigError, match="missing field.*lift_steps"):
        validate_task(raw)


def test_unknown_task_name_lists_the_available_ones():
    with pytest.raises(TaskConfigError, match="Available: .*libero_object_0"):
        load_task("libero_kitchen_3")


def test_generate_rejects_bad_counts_and_defects_before_simulating(tmp_path):
    with pytest.raises(ValueError, match="num_defective=81 must lie between 0 and num_episodes=80"):
        generate(GenerateConfig(num_defective=81, output_dir=str(tmp_path)))
    with pytest.raises(ValueError, match="Unknown defect 'wobble'"):
        generate(GenerateConfig(defect="wobble", output_dir=str(tmp_path)))
    with pytest.raises(TaskConfigError):
        generate(GenerateConfig(tasks=["no_such_task"], output_dir=str(tmp_path)))
    assert not any(tmp_path.iterdir())


def test_plan_is_shuffled_and_reproducible():
    plan = episode_plan(80, 64, seed=0)
    assert sum(plan) == 64 and plan == episode_plan(80, 64, seed=0)
    assert plan != sorted(plan, reverse=True) and plan != episode_plan(80, 64, seed=1)


def test_demo_and_eval_seeds_never_overlap():
    demo = {demo_seed(s, i, a) for s in (0, 1, 42) for i in range(100) for a in range(5)}
    evals = {eval_seed(s, i) for s in (0, 1, 42) for i in range(100)}
    assert not demo & evals and len(demo) == 3 * 100 * 5
    assert all(DEMO_SEED_RANGE[0] <= s < DEMO_SEED_RANGE[1] for s in demo)
    assert all(EVAL_SEED_RANGE[0] <= s < EVAL_SEED_RANGE[1] for s in evals)


def test_wilson_interval():
    lo, hi = wilson_interval(6, 10)
    assert lo == pytest.approx(0.3127, abs=1e-3) and hi == pytest.approx(0.8318, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
