"""The closed-loop evaluator in real LIBERO: the expert replayed through it gives the same
outcomes as rolling it out directly, and any object with reset/act can be evaluated."""

import numpy as np
import pytest

from lerobot_phasecure.testbed.config import load_task
from lerobot_phasecure.testbed.env import LiberoPickPlaceEnv
from lerobot_phasecure.testbed.evaluate import EvalConfig, evaluate, expert_factory, run
from lerobot_phasecure.testbed.expert import ScriptedExpert
from lerobot_phasecure.testbed.rollout import run_episode
from lerobot_phasecure.testbed.seeds import eval_seed

pytestmark = [pytest.mark.libero, pytest.mark.slow]
TASK = "libero_spatial_0"


class StandStill:
    """A policy that never moves: it must fail, and it may be a plain class."""

    def reset(self):
        self.keys = None

    def act(self, obs):
        self.keys = sorted(obs)
        return np.zeros(4, dtype=np.float32)


@pytest.fixture(scope="module")
def env():
    e = LiberoPickPlaceEnv(load_task(TASK))
    yield e
    e.close()


def test_expert_through_the_parallel_evaluator_matches_direct_rollouts(env):
    task = load_task(TASK)
    result = evaluate(task, expert_factory(task), num_rollouts=4, seed=3, num_workers=2)
    direct = [run_episode(env, ScriptedExpert(task), eval_seed(3, i), record=False).success for i in range(4)]
    assert result.success == direct
    assert result.successes == 4 and result.rate == 1.0
    assert result.ci_low > 0.45 and result.ci_high == pytest.approx(1.0)
    assert result.seeds == [eval_seed(3, i) for i in range(4)]


def test_a_policy_that_does_nothing_fails_to_the_horizon_and_sees_only_its_observation(env):
    policy = StandStill()
    ep = run_episode(env, policy, eval_seed(0, 0), horizon=25)
    assert not ep.success and len(ep) == 25
    assert policy.keys == ["observation.phase", "observation.state", "task"]
    result = evaluate(TASK, StandStill, num_rollouts=2, num_workers=1, horizon=25)
    assert result.successes == 0 and result.lengths == [25, 25] and result.steps == 50


def test_eval_command_needs_an_existing_checkpoint(tmp_path):
    with pytest.raises(SystemExit, match="--checkpoint=PATH is required"):
        run(EvalConfig(task=TASK))
    with pytest.raises(SystemExit, match="does not exist"):
        run(EvalConfig(task=TASK, checkpoint=str(tmp_path / "none")))
    with pytest.raises(SystemExit, match="unknown --policy"):
        run(EvalConfig(task=TASK, policy="oracle"))


def test_a_toppled_placement_is_redrawn_reproducibly(env):
    from lerobot_phasecure.testbed.seeds import demo_seed

    seed = demo_seed(0, 31)  # LIBERO drops the bowl onto a neighbour on this seed
    first = env.reset(seed)
    assert env.reset_redraws >= 1 and first.object_init_pos[2] < 0.91
    again = env.reset(seed)
    np.testing.assert_array_equal(first.object_init_pos, again.object_init_pos)
