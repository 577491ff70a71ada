"""The LIBERO testbed as a LeRobot environment type: `lerobot-eval --env.type=phasecure_libero`.

    lerobot-eval --policy.path=CKPT --env.type=phasecure_libero --env.task=libero_object_0 \
        --eval.n_episodes=10 --eval.batch_size=1 --policy.device=cpu --seed=1073741824

lerobot-eval resets rollout i with seed `--seed + i`; a seed from 2**30 = 1073741824 on keeps
the rollouts inside the testbed's evaluation range (`testbed.seeds`), disjoint from every
demonstration's placement. (lerobot-eval's default, 1000, lies in the demonstration range.)

LeRobot 0.7 builds every environment from its config's `sim_settings()` (`lerobot.sim`):
this config names LeRobot's `gym` integration and the Gymnasium id `GYM_ID`, which this
module registers on import (the integration imports the package named before the slash, the
plugin shim `lerobot_policy_phasecure`, when the id is unknown, so a worker process finds it
too). Each environment wraps
`testbed.env.LiberoPickPlaceEnv` with the testbed's online `PhaseTracker`, and builds the
policy's frame with `testbed.env.policy_observation`, exactly as the testbed's own evaluator
(`testbed.rollout.run_episode`) does: what a policy sees under lerobot-eval is what it sees
under `phasecure eval`.

LeRobot maps the gym observation to its keys (`canonical_observation`): `agent_pos` ->
`observation.state`, `phase` -> `observation.phase` (as float32), `pixels` ->
`observation.image` (a top-down sketch for lerobot-eval's videos; the simulation is
state-only and the policy does not read it). The environment's preprocessor
(`PhaseObservationProcessorStep`) turns the phase back into an int64 index. An episode ends
at LIBERO's success (reported as `is_success`) or at the task's horizon.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.processor import ObservationProcessorStep, PolicyProcessorPipeline, ProcessorStepRegistry
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_phasecure.engine.phases import PHASE_KEY
from lerobot_phasecure.testbed.config import load_task
from lerobot_phasecure.testbed.env import ACTION_NAMES, STATE_NAMES, LiberoPickPlaceEnv, policy_observation
from lerobot_phasecure.testbed.tracker import PhaseTracker

# `<package>/<name>`: LeRobot's gym integration imports the package before the slash when the
# id is not registered yet (an env worker process); importing the plugin shim imports this
# module, which registers the id (below).
GYM_ID = "lerobot_policy_phasecure/TestbedPickPlace-v0"


class TestbedGymEnv(gym.Env):
    """One testbed task as a gymnasium environment with the online phase tracker inside.

    Args:
        task: a testbed task config name (`lerobot_phasecure/configs/tasks/NAME.json`) or path.
        episode_length: step limit; None means the task's horizon.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    # Side of the top-down sketch `render` draws (the simulation is state-only: no camera).
    render_size = 96

    def __init__(self, task: str, episode_length: int | None = None):
        self.task_config = load_task(task)
        self._env = LiberoPickPlaceEnv(self.task_config)
        self._tracker = PhaseTracker(self.task_config)
        self._max_episode_steps = int(episode_length or self.task_config.horizon)
        self.task = self.task_config.name
        self.task_description = self._env.language
        self.observation_space = spaces.Dict(
            {
                "agent_pos": spaces.Box(-np.inf, np.inf, (len(STATE_NAMES),), np.float32),
                "phase": spaces.Box(0, 3, (1,), np.int64),
                "pixels": spaces.Box(0, 255, (self.render_size, self.render_size, 3), np.uint8),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (len(ACTION_NAMES),), np.float32)
        self._steps = 0
        self._raw = None

    def _observe(self, raw) -> dict[str, Any]:
        self._raw = raw
        # The tracker reads the state (its phase_progress entry is ignored), then the frame
        # is rebuilt with the tracked phase and progress, as in testbed.rollout.run_episode.
        phase, progress = self._tracker.update(policy_observation(raw, 0, 0.0)["observation.state"])
        frame = policy_observation(raw, int(phase), progress)
        return {"agent_pos": frame["observation.state"], "phase": frame[PHASE_KEY], "pixels": self.render()}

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
        (green), end effector (red; yellow when the fingers are under 2 cm apart). It is
        also the observation's `pixels` (LeRobot 0.7 renders videos from the observation).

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
    """Turns the tracked phase `observation.phase` back into an int64 index, (B, 1) (LeRobot's
    simulation layer hands every non-image observation over as float32)."""

    def observation(self, observation: dict) -> dict:
        observation = dict(observation)
        if PHASE_KEY in observation:
            phase = torch.as_tensor(observation[PHASE_KEY])
            observation[PHASE_KEY] = phase.round().long().reshape(-1, 1)
        return observation

    def transform_features(self, features):
        return features


@EnvConfig.register_subclass("phasecure_libero")
@dataclass
class PhasecureLiberoEnvConfig(EnvConfig):
    """A testbed task (LIBERO pick-and-place, state-only) for `lerobot-eval`.

    Args:
        task: testbed task config name, e.g. "libero_object_0" (see lerobot_phasecure/configs/tasks/).
        fps: control frequency of the simulation (LIBERO's default, 20 Hz).
        episode_length: step limit per rollout; None means the task's horizon.
    """

    task: str | None = "libero_object_0"
    fps: int = 20
    episode_length: int | None = None
    # The policy-side features (lerobot-eval replaces them with what the built env describes).
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
            OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(14,)),
            PHASE_KEY: PolicyFeature(type=FeatureType.STATE, shape=(1,)),
        }
    )

    @property
    def package_name(self) -> str:
        return GYM_ID.split("/")[0]

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {"task": self.task, "episode_length": self.episode_length}

    def sim_settings(self) -> dict:
        """LeRobot's `gym` integration building `TestbedGymEnv` (delta end-effector actions)."""
        if self.task is None:
            raise ValueError("--env.task must name a testbed task, e.g. libero_object_0.")
        if "," in self.task:
            raise ValueError(f"--env.task names one testbed task, e.g. libero_object_0; got {self.task!r}.")
        return {
            "type": "gym",
            "task": self.task,
            "fps": self.fps,
            "control_mode": "delta",
            "semantics": "phasecure-libero-delta-v1",
            "state_names": tuple(STATE_NAMES),
            "action_names": tuple(ACTION_NAMES),
            "kwargs": {"gym_id": self.gym_id, "gym_kwargs": self.gym_kwargs, "disable_env_checker": True},
        }

    def get_env_processors(self):
        return PolicyProcessorPipeline(steps=[PhaseObservationProcessorStep()]), PolicyProcessorPipeline(steps=[])


if GYM_ID not in gym.registry:
    # order_enforce=False: gym.make returns the env itself, whose attributes (task_description,
    # _max_episode_steps) LeRobot reads.
    gym.register(GYM_ID, entry_point=TestbedGymEnv, order_enforce=False, disable_env_checker=True)
