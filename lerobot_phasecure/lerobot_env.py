"""The LIBERO testbed as a LeRobot environment type: `lerobot-eval --env.type=phasecure_libero`.

    lerobot-eval --policy.path=CKPT --env.type=phasecure_libero --env.task=libero_object_0 \
        --eval.n_episodes=10 --eval.batch_size=1 --policy.device=cpu --seed=1073741824

lerobot-eval resets rollout i with seed `--seed + i`; a seed from 2**30 = 1073741824 on keeps
the rollouts inside the testbed's evaluation range (`testbed.seeds`), disjoint from every
demonstration's placement. (lerobot-eval's default, 1000, lies in the demonstration range.)

Each sub-environment wraps `testbed.env.LiberoPickPlaceEnv` with the testbed's online
`PhaseTracker`, and builds the policy's frame with `testbed.env.policy_observation`, exactly
as the testbed's own evaluator (`testbed.rollout.run_episode`) does: what a policy sees under
lerobot-eval is what it sees under `phasecure eval`.

LeRobot's `preprocess_observation` keeps only a fixed set of gym keys, so the frame travels
as `agent_pos` (-> `observation.state`) and `robot_state.phase` (-> `observation.robot_state`);
the environment's preprocessor (`PhaseObservationProcessorStep`) moves the phase to
`observation.phase`. An episode ends at LIBERO's success (reported as `is_success`) or at the
task's horizon.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.processor import ObservationProcessorStep, PolicyProcessorPipeline, ProcessorStepRegistry
from lerobot.utils.constants import ACTION, OBS_STATE

PHASE_KEY = "observation.phase"
ROBOT_STATE_KEY = "observation.robot_state"


class TestbedGymEnv(gym.Env):
    """One testbed task as a gymnasium environment with the online phase tracker inside.

    Args:
        task: a testbed task config name (`configs/tasks/NAME.json`) or path.
        episode_length: step limit; None means the task's horizon.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    # Side of the top-down sketch `render` draws (the simulation is state-only: no camera).
    render_size = 96

    def __init__(self, task: str, episode_length: int | None = None):
        from lerobot_phasecure.testbed.config import load_task
        from lerobot_phasecure.testbed.env import ACTION_NAMES, STATE_NAMES, LiberoPickPlaceEnv
        from lerobot_phasecure.testbed.tracker import PhaseTracker

        self.task_config = load_task(task)
        self._env = LiberoPickPlaceEnv(self.task_config)
        self._tracker = PhaseTracker(self.task_config)
        self._max_episode_steps = int(episode_length or self.task_config.horizon)
        self.task = self.task_config.name
        self.task_description = self._env.language
        self.observation_space = spaces.Dict(
            {
                "agent_pos": spaces.Box(-np.inf, np.inf, (len(STATE_NAMES),), np.float32),
                "robot_state": spaces.Dict({"phase": spaces.Box(0, 3, (1,), np.int64)}),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (len(ACTION_NAMES),), np.float32)
        self._steps = 0
        self._raw = None

    def _observe(self, raw) -> dict[str, Any]:
        from lerobot_phasecure.testbed.env import policy_observation

        self._raw = raw
        # The tracker reads the state (its phase_progress entry is ignored), then the frame
        # is rebuilt with the tracked phase and progress, as in testbed.rollout.run_episode.
        phase, progress = self._tracker.update(policy_observation(raw, 0, 0.0)["observation.state"])
        frame = policy_observation(raw, int(phase), progress)
        return {"agent_pos": frame["observation.state"], "robot_state": {"phase": frame["observation.phase"]}}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        self._tracker.reset()
        self._steps = 0
        return self._observe(self._env.reset(int(seed))), {"is_success": False}

    def step(self, action: np.ndarray):
        raw, success = self._env.step(np.asarray(action, dtype=np.float32).reshape(-1))
        self._steps += 1
        success = bool(success)
        truncated = not success and self._steps >= self._max_episode_steps
        return self._observe(raw), float(success), success, truncated, {"is_success": success}

    def render(self) -> np.ndarray:
        """A top-down sketch (uint8 HxWx3) for lerobot-eval's videos: target (blue), object
        (green), end effector (red; yellow when the fingers are under 2 cm apart).

        The environment is built without a camera, so this is drawn from positions only.
        """
        size = self.render_size
        image = np.full((size, size, 3), 255, dtype=np.uint8)
        raw = self._raw
        if raw is None:
            return image
        points = np.stack([raw.target_pos, raw.object_pos, raw.eef_pos])[:, :2]
        centre = points.mean(axis=0)
        scale = (size - 16) / max(0.3, 2 * float(np.abs(points - centre).max()))
        closed = raw.gripper_opening < 0.02
        colours = [(40, 80, 220), (40, 170, 60), (230, 200, 30) if closed else (220, 40, 40)]
        for (x, y), colour in zip(points, colours):
            col = int(round(size / 2 + (x - centre[0]) * scale))
            row = int(round(size / 2 - (y - centre[1]) * scale))
            image[max(0, row - 3) : row + 4, max(0, col - 3) : col + 4] = colour
        return image

    def close(self) -> None:
        self._env.close()


@ProcessorStepRegistry.register(name="phasecure_phase_observation")
@dataclass
class PhaseObservationProcessorStep(ObservationProcessorStep):
    """Moves the tracked phase from `observation.robot_state["phase"]` to `observation.phase` (int64, (B, 1))."""

    def observation(self, observation: dict) -> dict:
        import torch

        observation = dict(observation)
        robot_state = observation.pop(ROBOT_STATE_KEY, None)
        if robot_state is not None:
            observation[PHASE_KEY] = torch.as_tensor(robot_state["phase"]).long().reshape(-1, 1)
        return observation

    def transform_features(self, features):
        return features


@EnvConfig.register_subclass("phasecure_libero")
@dataclass
class PhasecureLiberoEnvConfig(EnvConfig):
    """A testbed task (LIBERO pick-and-place, state-only) for `lerobot-eval`.

    Args:
        task: testbed task config name, e.g. "libero_object_0" (see configs/tasks/).
        fps: control frequency of the simulation (LIBERO's default, 20 Hz).
        episode_length: step limit per rollout; None means the task's horizon.
    """

    task: str | None = "libero_object_0"
    fps: int = 20
    episode_length: int | None = None
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            "phase": PolicyFeature(type=FeatureType.STATE, shape=(1,)),
        }
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "phase": PHASE_KEY}
    )

    @property
    def package_name(self) -> str:
        return "lerobot_phasecure"

    @property
    def gym_kwargs(self) -> dict:
        return {"task": self.task, "episode_length": self.episode_length}

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        if self.task is None:
            raise ValueError("--env.task must name a testbed task, e.g. libero_object_0.")
        env_cls = gym.vector.AsyncVectorEnv if (use_async_envs and n_envs > 1) else gym.vector.SyncVectorEnv
        kwargs = self.gym_kwargs

        def make_one():
            return TestbedGymEnv(**kwargs)

        extra: dict = {"context": "forkserver"} if env_cls is gym.vector.AsyncVectorEnv else {}
        from gymnasium.vector import AutoresetMode

        vec = env_cls([make_one for _ in range(n_envs)], autoreset_mode=AutoresetMode.SAME_STEP, **extra)
        return {self.type: {0: vec}}

    def get_env_processors(self):
        return PolicyProcessorPipeline(steps=[PhaseObservationProcessorStep()]), PolicyProcessorPipeline(steps=[])
