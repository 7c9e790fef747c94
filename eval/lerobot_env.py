"""The registry's tasks as a LeRobot env plugin: ``lerobot-eval --env.type=repadapt --env.task=door``.

Importing this module registers :class:`RepAdaptEnvConfig` under the env type ``repadapt``. The
env gives the raw state as ``observation.state`` (and, by default, as
``observation.environment_state`` too, for LeRobot policies such as ACT trained on state copied
there), ``info["is_success"]`` follows the registry's success rule, and ``task`` is the registry
name, which ``lerobot-eval`` passes to the policy. ``lerobot-eval`` always renders up to 10
episodes to video, so ``render()`` gives real camera frames (Meta-World upright, shadows off).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from dataset_tools.tasks import get_task
from eval.simulators import lerobot_env_factory

ENV_TYPE = "repadapt"


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class RepAdaptEnvConfig(EnvConfig):
    """A registry task (``--env.task``: pendulum, cartpole, window-open, ..., or a Meta-World v3 name).

    Attributes:
        task: the registry name.
        environment_state: also give the state as ``observation.environment_state``.
        fps, episode_length: taken from the registry (any value given is replaced).
    """

    task: str = "pendulum"
    environment_state: bool = True
    episode_length: int = 0
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        task = get_task(self.task)
        self.fps = task.fps
        self.episode_length = task.episode_length
        state = PolicyFeature(type=FeatureType.STATE, shape=(task.state_dim,))
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(task.action_dim,)),
            "agent_pos": state,
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        if self.environment_state:
            self.features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(task.state_dim,))
            self.features_map["environment_state"] = OBS_ENV_STATE

    @property
    def gym_kwargs(self) -> dict:
        return {}

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """``{task: {0: VectorEnv}}``: worker processes when ``use_async_envs`` and ``n_envs > 1``."""
        fns = [lerobot_env_factory(self.task, self.environment_state) for _ in range(n_envs)]
        mode = gym.vector.AutoresetMode.SAME_STEP
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv(fns, autoreset_mode=mode, context="forkserver")
        else:
            vec = gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
        return {self.task: {0: vec}}
