"""Expert gates on libero_object_0 in real LIBERO (see test_testbed_gates_common.py)."""

import pytest
from test_testbed_gates_common import check_defective_fail, check_phases, clean_success_rate, run_batch

pytestmark = [pytest.mark.libero, pytest.mark.slow]
TASK = "libero_object_0"


@pytest.fixture(scope="module")
def outcomes():
    return run_batch(TASK)


def test_clean_expert_succeeds_at_least_95_percent(outcomes):
    rate = clean_success_rate(outcomes)
    assert rate >= 0.95, f"{TASK}: clean expert success {rate:.0%}"


def test_defective_episodes_drop_the_object_and_fail(outcomes):
    check_defective_fail(outcomes)


def test_phases_are_sequential_fixed_length_and_tracked(outcomes):
    check_phases(TASK, outcomes)
