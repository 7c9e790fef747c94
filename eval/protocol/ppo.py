"""The paper's RL baseline, PPO + fine-tuning (Tables 3-5), with stable-baselines3.

One PPO agent (an MLP policy) sees every task through the same padded observation and the
same normalised action box [-1, 1] (rescaled to each task's own box), so that fine-tuning from
the source task to a target of another size is possible at all, as with our agent. PPO learns
from the environment's reward, not from demonstrations; its budget is ``steps`` environment
steps per task, stated in the report.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from dataset_tools.tasks import Task, get_task
from eval.policy_loading import EvalPolicy


class PaddedTaskEnv(gym.Wrapper):
    """A task's env with observations zero-padded to ``state_dim`` and actions in [-1, 1]."""

    def __init__(self, task: Task, state_dim: int, action_dim: int):
        env = task.make_env()
        super().__init__(env)
        self.task = task
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (state_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)
        self._low, self._high = env.action_space.low, env.action_space.high

    def _pad(self, obs: np.ndarray) -> np.ndarray:
        out = np.zeros(self.observation_space.shape, np.float32)
        out[: len(obs)] = obs
        return out

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._pad(obs), info

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64)[: self.task.action_dim], -1, 1)
        obs, reward, terminated, truncated, info = self.env.step(
            self._low + (a + 1) * (self._high - self._low) / 2
        )
        return self._pad(obs), reward, terminated, truncated, info


class PPOPolicy(EvalPolicy):
    """A trained SB3 PPO model as an evaluation policy (deterministic actions)."""

    kind = "ppo"

    def __init__(self, model, state_dim: int, action_dim: int, path: str | None = None):
        self.model, self.state_dim, self.action_dim = model, state_dim, action_dim
        self.name, self.path = "ppo", path

    def act(self, states: np.ndarray, task: str) -> np.ndarray:
        t = get_task(task)
        padded = np.zeros((len(states), self.state_dim), np.float32)
        padded[:, : states.shape[1]] = states
        a, _ = self.model.predict(padded, deterministic=True)
        a = np.clip(a[:, : t.action_dim], -1, 1)
        env = t.make_env()
        low, high = env.action_space.low, env.action_space.high
        env.close()
        return (low + (a + 1) * (high - low) / 2).astype(np.float32)


def padded_sizes(pair: tuple[str, str]) -> tuple[int, int]:
    tasks = [get_task(n) for n in pair]
    return max(t.state_dim for t in tasks), max(t.action_dim for t in tasks)


def train_ppo(
    task_name: str, pair: tuple[str, str], steps: int, seed: int, out: Path, init: Path | None = None
):
    """Train PPO on ``task_name`` for ``steps`` env steps, from scratch or continuing ``init``."""
    from stable_baselines3 import PPO

    state_dim, action_dim = padded_sizes(pair)
    env = PaddedTaskEnv(get_task(task_name), state_dim, action_dim)
    if init is None:
        model = PPO("MlpPolicy", env, seed=seed, verbose=0, device="cpu")
    else:
        model = PPO.load(init, env=env, device="cpu")
    model.learn(total_timesteps=steps, reset_num_timesteps=init is None)
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(out)
    env.close()
    return PPOPolicy(model, state_dim, action_dim, str(out))


def load_ppo(path: Path, state_dim: int, action_dim: int) -> PPOPolicy:
    from stable_baselines3 import PPO

    return PPOPolicy(PPO.load(path, device="cpu"), state_dim, action_dim, str(path))
