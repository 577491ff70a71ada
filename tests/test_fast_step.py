"""The fast LIBERO step is robosuite's step: same states, observations and successes."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_phasecure.testbed.config import load_task
from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv
from lerobot_phasecure.testbed.expert import ScriptedExpert
from lerobot_phasecure.testbed.rollout import run_episode

pytestmark = pytest.mark.libero

TASKS = ["libero_object_0", "libero_spatial_0", "libero_goal_8"]
STEPS = 400


def _sim_state(env: LiberoPickPlaceEnv) -> np.ndarray:
    d = env._env.env.sim.data._data
    return np.concatenate([d.qpos, d.qvel, d.act, d.ctrl, d.qacc_warmstart, [d.time]])


@pytest.fixture(scope="module", params=TASKS)
def env_pair(request):
    task = load_task(request.param)
    stock, fast = LiberoPickPlaceEnv(task, fast_step=False), LiberoPickPlaceEnv(task, fast_step=True)
    yield stock, fast
    stock.close()
    fast.close()


def test_random_actions_give_the_same_states(env_pair):
    stock, fast = env_pair
    assert stock._stepper is None
    stock.reset(11), fast.reset(11)
    assert fast._stepper is not None
    rng = np.random.default_rng(0)
    worst, successes = 0.0, []
    for t in range(STEPS):
        # Random xyz, the gripper toggling every 50 steps (closing on nothing and on objects).
        action = np.concatenate([rng.uniform(-1, 1, 3), [1.0 if (t // 50) % 2 else -1.0]])
        raw_a, ok_a = stock.step(action)
        raw_b, ok_b = fast.step(action)
        worst = max(worst, float(np.abs(_sim_state(stock) - _sim_state(fast)).max()))
        for field in ("eef_pos", "object_pos", "target_pos", "gripper_opening"):
            np.testing.assert_array_equal(getattr(raw_a, field), getattr(raw_b, field), err_msg=f"{field} at {t}")
        successes.append((ok_a, ok_b))
    assert worst <= 1e-9, f"state differs by {worst:.3g} after {STEPS} steps"
    assert all(a == b for a, b in successes)


def test_expert_rollouts_are_identical(env_pair):
    stock, fast = env_pair
    expert = ScriptedExpert(stock.task)
    seed = 7
    a = run_episode(stock, expert, seed, horizon=STEPS, stop_on_success=False)
    b = run_episode(fast, expert, seed, horizon=STEPS, stop_on_success=False)
    assert len(a) == len(b) == STEPS
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.object_pos, b.object_pos)
    assert float(np.abs(_sim_state(stock) - _sim_state(fast)).max()) <= 1e-9
    assert a.success == b.success and a.success_at_end == b.success_at_end
    # The expert succeeds on these seeds: the comparison covers a grasp, carry and release.
    assert a.success
