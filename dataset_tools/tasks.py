"""The task registry: the single place that knows each task.

For every task: its simulator id, state and action sizes with names, episode length, fps,
success rule and expert. No other module hard-codes any of these. Besides the six tasks of the
paper (Table 1), any Meta-World v3 environment name with a scripted policy is a task too
(for example ``button-press-v3``), with the Meta-World success rule.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np

from dataset_tools.envs import CARTPOLE_ID, SeededMetaWorldReset, register_envs
from dataset_tools.experts.base import Expert
from dataset_tools.success import (
    AnyStepInfoSuccess,
    InfoSuccessCount,
    SuccessRule,
    SuccessTracker,
    SurvivesHorizon,
    UprightForLastSteps,
)

_METAWORLD_STATE_NAMES = (
    [f"hand_{a}" for a in "xyz"]
    + ["gripper_distance"]
    + [f"obj1_pos_{a}" for a in "xyz"]
    + [f"obj1_quat_{a}" for a in "wxyz"]
    + [f"obj2_pos_{a}" for a in "xyz"]
    + [f"obj2_quat_{a}" for a in "wxyz"]
)
METAWORLD_STATE_NAMES = tuple(
    _METAWORLD_STATE_NAMES + [f"prev_{n}" for n in _METAWORLD_STATE_NAMES] + [f"goal_{a}" for a in "xyz"]
)
METAWORLD_ACTION_NAMES = ("delta_x", "delta_y", "delta_z", "gripper_effort")
_HAND = [f"A_{f}J{j}" for f, js in (("FF", "3210"), ("MF", "3210"), ("RF", "3210")) for j in js]
_HAND += [f"A_LFJ{j}" for j in "43210"] + [f"A_THJ{j}" for j in "43210"]
DOOR_ACTION_NAMES = tuple(["A_ARTz", "A_ARRx", "A_ARRy", "A_ARRz", "A_WRJ1", "A_WRJ0"] + _HAND)
HAMMER_ACTION_NAMES = tuple(["A_ARRx", "A_ARRy", "A_WRJ1", "A_WRJ0"] + _HAND)


def _indexed(prefix: str, n: int) -> tuple[str, ...]:
    return tuple(f"{prefix}_{i:02d}" for i in range(n))


@dataclass(frozen=True)
class Task:
    """One task of the registry.

    Attributes:
        name: the registry name, also the dataset's per-frame ``task`` string.
        env_id: the gymnasium id of its simulator.
        episode_length: steps per episode (the time limit).
        fps: simulated steps per second (1 / the environment's dt).
        state_names, action_names: names of the state and action features, in order.
        success: the episode's success rule, fed step by step.
        expert: ``pendulum``, ``cartpole``, ``metaworld`` or ``dapg``.
        expert_file: for DAPG experts, the hand_dapg file name.
        env_kwargs: extra arguments for ``gym.make``.
    """

    name: str
    env_id: str
    episode_length: int
    fps: int
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    success: SuccessRule
    expert: str
    expert_file: str | None = None
    env_kwargs: dict = field(default_factory=dict)

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def family(self) -> str:
        return {"pendulum": "classic", "cartpole": "classic", "metaworld": "metaworld"}.get(
            self.expert, "adroit"
        )

    def make_env(self, render_mode: str | None = None, **kwargs) -> gym.Env:
        """The simulator, time-limited, with ``info["is_success"]`` following the success rule."""
        _register_simulators(self)
        env = gym.make(
            self.env_id,
            max_episode_steps=self.episode_length,
            render_mode=render_mode,
            **self.env_kwargs,
            **kwargs,
        )
        if self.expert == "metaworld":
            env = SeededMetaWorldReset(env)
        return SuccessTracker(env, self.success, self.episode_length)

    def make_expert(
        self,
        env: gym.Env,
        expert_path: str | os.PathLike | None = None,
        noise_std: float = 0.0,
        seed: int | None = None,
    ) -> Expert:
        """The task's expert for ``env``'s action box; DAPG weights come from ``expert_path``."""
        low, high = env.action_space.low, env.action_space.high
        if self.expert == "pendulum":
            from dataset_tools.experts.classic import PendulumExpert

            return PendulumExpert(low, high, noise_std, seed)
        if self.expert == "cartpole":
            from dataset_tools.experts.classic import CartPoleExpert

            return CartPoleExpert(low, high, noise_std, seed)
        if self.expert == "metaworld":
            from dataset_tools.experts.metaworld_expert import MetaWorldExpert

            return MetaWorldExpert(self.env_id_name, low, high, noise_std, seed)
        from dataset_tools.experts.dapg import DapgExpert, load_dapg_weights

        return DapgExpert(
            load_dapg_weights(self.resolve_expert_path(expert_path)), low, high, noise_std, seed
        )

    @property
    def env_id_name(self) -> str:
        return self.env_kwargs.get("env_name", self.name)

    def resolve_expert_path(self, expert_path: str | os.PathLike | None) -> Path:
        """``--expert_path`` if given (a file, or a directory holding the file), else $REPADAPT_EXPERT_DIR."""
        from dataset_tools.experts.dapg import EXPERT_DIR_ENV, SOURCE_HINT

        assert self.expert_file is not None
        hint = SOURCE_HINT.format(file=self.expert_file)
        if expert_path is None:
            directory = os.environ.get(EXPERT_DIR_ENV)
            if not directory:
                raise FileNotFoundError(
                    f"task {self.name!r} needs the expert file {self.expert_file}: {hint}"
                )
            expert_path = Path(directory) / self.expert_file
        path = Path(expert_path)
        if path.is_dir():
            path = path / self.expert_file
        if not path.is_file():
            raise FileNotFoundError(f"expert file {path} does not exist; {hint}")
        return path


def _register_simulators(task: Task) -> None:
    if task.family == "classic":
        register_envs()
    elif task.family == "metaworld":
        import metaworld  # noqa: F401  (registers Meta-World/MT1)
    else:
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)


def _metaworld_task(name: str, env_name: str) -> Task:
    return Task(
        name=name,
        env_id="Meta-World/MT1",
        episode_length=500,
        fps=80,  # frame_skip 5 x timestep 0.0025 s
        state_names=METAWORLD_STATE_NAMES,
        action_names=METAWORLD_ACTION_NAMES,
        success=AnyStepInfoSuccess(),
        expert="metaworld",
        env_kwargs={"env_name": env_name, "seed": 0},
    )


TASKS: dict[str, Task] = {
    "pendulum": Task(
        name="pendulum",
        env_id="Pendulum-v1",
        episode_length=200,
        fps=20,
        state_names=("cos_theta", "sin_theta", "theta_dot"),
        action_names=("torque",),
        success=UprightForLastSteps(min_cos=0.95, last_steps=50),
        expert="pendulum",
    ),
    "cartpole": Task(
        name="cartpole",
        env_id=CARTPOLE_ID,
        episode_length=500,
        fps=50,
        state_names=("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"),
        action_names=("force",),
        success=SurvivesHorizon(),
        expert="cartpole",
    ),
    "window-open": _metaworld_task("window-open", "window-open-v3"),
    "window-close": _metaworld_task("window-close", "window-close-v3"),
    "door": Task(
        name="door",
        env_id="AdroitHandDoor-v1",
        episode_length=200,
        fps=100,
        state_names=_indexed("door_obs", 39),
        action_names=DOOR_ACTION_NAMES,
        success=InfoSuccessCount(min_steps=26),
        expert="dapg",
        expert_file="door-v0.pickle",
    ),
    "hammer": Task(
        name="hammer",
        env_id="AdroitHandHammer-v1",
        episode_length=200,
        fps=100,
        state_names=_indexed("hammer_obs", 46),
        action_names=HAMMER_ACTION_NAMES,
        success=InfoSuccessCount(min_steps=26),
        expert="dapg",
        expert_file="hammer-v0.pickle",
    ),
}

PAIRS: dict[str, tuple[str, str]] = {
    "pendulum-cartpole": ("pendulum", "cartpole"),
    "window": ("window-open", "window-close"),
    "door-hammer": ("door", "hammer"),
}


def metaworld_env_names() -> list[str]:
    from metaworld.policies import ENV_POLICY_MAP

    return sorted(ENV_POLICY_MAP)


def get_task(name: str) -> Task:
    """The registry's task of this name, or a Meta-World v3 environment with a scripted policy."""
    if name in TASKS:
        return TASKS[name]
    if name.endswith("-v3") and name in metaworld_env_names():
        return _metaworld_task(name, name)
    raise ValueError(
        f"unknown task {name!r}; valid names: {', '.join(TASKS)}, "
        "or any Meta-World v3 environment with a scripted policy (e.g. button-press-v3)"
    )


def run_episode(
    env: gym.Env, policy: Callable[[np.ndarray], np.ndarray], seed: int
) -> tuple[list[dict], bool]:
    """Roll out one episode; returns per-step rows (obs, action, reward, success, done) and success."""
    obs, _ = env.reset(seed=seed)
    rows, success = [], False
    while True:
        action = policy(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        success = success or bool(info["is_success"])
        done = terminated or truncated
        rows.append({"obs": obs, "action": action, "reward": float(reward), "success": success, "done": done})
        obs = next_obs
        if done:
            return rows, success
