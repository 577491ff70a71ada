"""Expert gates on every task in real LIBERO (helpers in test_testbed_gates_common.py)."""

import pytest
from gates_helpers import check_defective_fail, check_phases, clean_success_rate, run_batch

pytestmark = [pytest.mark.libero, pytest.mark.slow]
TASKS = ["libero_object_0", "libero_spatial_0", "libero_goal_8"]


@pytest.fixture(scope="module", params=TASKS)
def task_outcomes(request):
    return request.param, run_batch(request.param)


def test_clean_expert_succeeds_at_least_95_percent(task_outcomes):
    task, outcomes = task_outcomes
    rate = clean_success_rate(outcomes)
    assert rate >= 0.95, f"{task}: clean expert success {rate:.0%}"


def test_defective_episodes_drop_the_object_and_fail(task_outcomes):
    check_defective_fail(task_outcomes[1])


def test_phases_are_sequential_fixed_length_and_tracked(task_outcomes):
    task, outcomes = task_outcomes
    check_phases(task, outcomes)
