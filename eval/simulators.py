"""The registry's simulators as evaluation environments.

Kept free of torch and LeRobot imports: ``AsyncVectorEnv`` workers import this module to build
their environment, and a light import keeps worker start-up short.

* :class:`HoldAfterEpisodeEnd` freezes a finished sub-env of ``lerobot-eval``'s vector env, so a
  batch whose episodes end at different times spends no simulation on the ones already done,
  replays reward 0, and Gymnasium's autoreset cannot start an unseeded episode behind its back.
* :class:`CameraFrames` renders real camera frames: Meta-World upright and without shadows.
* :class:`LeRobotObservation` gives the raw state as LeRobot's ``agent_pos`` (and
  ``environment_state``) and carries the task string for ``lerobot-eval``.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import gymnasium as gym
import numpy as np

from dataset_tools.tasks import Task, get_task

# The reset option that starts a genuine new episode. Equal to lerobot.envs.utils.NEW_ROLLOUT_OPTION,
# which lerobot-eval passes at the start of every rollout (not imported: it pulls in torch).
NEW_EPISODE_OPTION = "lerobot_new_rollout"
MUJOCO_FAMILIES = ("metaworld", "adroit")


class HoldAfterEpisodeEnd(gym.Wrapper):
    """Replay the terminal transition once an episode has ended, until a reset marked as new.

    The replayed reward is 0, so summing rewards over a padded tail cannot inflate a return. A
    reset without ``options[NEW_EPISODE_OPTION]`` (Gymnasium's autoreset) returns the terminal
    observation instead of starting an episode; the option is removed before the inner reset.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._held: tuple | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = dict(options or {})
        new_episode = bool(options.pop(NEW_EPISODE_OPTION, False))
        if self._held is not None and not new_episode:
            obs, _, _, _, info = self._held
            return obs, info
        self._held = None
        return self.env.reset(seed=seed, options=options or None)

    def step(self, action):
        if self._held is not None:
            return self._held
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self._held = (obs, 0.0, terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    @property
    def is_held(self) -> bool:
        return self._held is not None


class CameraFrames(gym.Wrapper):
    """``render()`` gives an (H, W, 3) uint8 frame; Meta-World's is flipped upright, shadows off."""

    def __init__(self, env: gym.Env, task: Task):
        super().__init__(env)
        self.flip = task.family == "metaworld"
        if self.flip:
            env.unwrapped.model.light_castshadow[:] = 0  # 4-7x faster software rendering

    def render(self) -> np.ndarray:
        frame = np.asarray(self.env.render())
        return np.ascontiguousarray(frame[::-1] if self.flip else frame)


def make_task_env(task_name: str, render: bool = False) -> gym.Env:
    """The registry's time-limited env with ``info["is_success"]``; real frames when ``render``."""
    task = get_task(task_name)
    if not render:
        return task.make_env()
    os.environ.setdefault("MUJOCO_GL", "egl")
    return CameraFrames(task.make_env(render_mode="rgb_array"), task)


def mujoco_model_data(env: gym.Env, task: Task) -> tuple | None:
    """``(model, data)`` of a MuJoCo task's simulator (for 3D replay), else None."""
    if task.family not in MUJOCO_FAMILIES:
        return None
    return env.unwrapped.model, env.unwrapped.data


class LeRobotObservation(gym.ObservationWrapper):
    """LeRobot's observation keys and task string for a registry task.

    ``agent_pos`` becomes ``observation.state`` in ``lerobot-eval``; with
    ``environment_state=True`` the same state is also ``environment_state``
    (``observation.environment_state``), which LeRobot's ACT and Diffusion need when there is no
    camera. ``task`` and ``task_description`` are the registry name: ``lerobot-eval`` hands it to
    the policy as the batch's ``task``.
    """

    def __init__(self, env: gym.Env, task: Task, environment_state: bool = True):
        super().__init__(env)
        box = gym.spaces.Box(-np.inf, np.inf, shape=(task.state_dim,), dtype=np.float32)
        spaces = {"agent_pos": box}
        if environment_state:
            spaces["environment_state"] = box
        self.observation_space = gym.spaces.Dict(spaces)
        self.task = task.name
        self.task_description = task.name
        self.metadata = {**env.metadata, "render_fps": task.fps, "render_modes": ["rgb_array"]}

    def observation(self, observation) -> dict[str, np.ndarray]:
        state = np.asarray(observation, dtype=np.float32)
        return {key: state for key in self.observation_space.spaces}


def lerobot_env_factory(task_name: str, environment_state: bool = True) -> Callable[[], gym.Env]:
    """A factory of one ``lerobot-eval`` sub-env: LeRobot keys, real frames, held after its end."""

    def make() -> gym.Env:
        task = get_task(task_name)
        env = LeRobotObservation(make_task_env(task_name, render=True), task, environment_state)
        return HoldAfterEpisodeEnd(env)

    return make
