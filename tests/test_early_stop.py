"""Rollouts that stop when decided: a failure ends once the object is released and at rest,
and the frames up to that point are the frames of the rollout run to the horizon."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_phasecure.testbed.config import load_task
from lerobot_phasecure.testbed.defects import make_defect
from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv
from lerobot_phasecure.testbed.expert import ScriptedExpert
from lerobot_phasecure.testbed.generate import DefectivePolicy
from lerobot_phasecure.testbed.rollout import run_episode

pytestmark = pytest.mark.libero


@pytest.fixture(scope="module")
def env():
    env = LiberoPickPlaceEnv(load_task("libero_object_0"))
    yield env
    env.close()


def _dropping(task):
    return DefectivePolicy(ScriptedExpert(task), make_defect("early_release", task), np.random.default_rng(3))


def test_a_dropped_object_stops_the_rollout_early(env):
    full = run_episode(env, _dropping(env.task), 5, record=True, stop_when_decided=False)
    stopped = run_episode(env, _dropping(env.task), 5, record=True, stop_when_decided=True)
    assert not full.success and not stopped.success
    assert len(full) == env.task.horizon
    assert full.decided_step is not None and stopped.decided_step == full.decided_step
    assert len(stopped) == stopped.decided_step + 1 < env.task.horizon
    # Stopping only truncates: the frames before it are the full rollout's.
    np.testing.assert_array_equal(stopped.state, full.state[: len(stopped)])
    np.testing.assert_array_equal(stopped.action, full.action[: len(stopped)])


def test_a_success_is_never_decided(env):
    ep = run_episode(env, ScriptedExpert(env.task), 5, record=False, stop_when_decided=True)
    assert ep.success and ep.decided_step is None and ep.success_step is not None
