"""Success rules, fed one step at a time, and the wrapper that reports them as ``info["is_success"]``.

``is_success`` turns true at the first step where the episode's rule is met and stays true, so
LeRobot's evaluation (which counts an episode as a success if ``is_success`` was ever true) and
ours agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np


class SuccessRule:
    """Decides an episode's success from its steps; ``update`` returns whether it is met so far."""

    def reset(self) -> None:
        self.steps = 0

    def update(self, obs: np.ndarray, info: dict, terminated: bool, horizon: int) -> bool:
        raise NotImplementedError


@dataclass
class UprightForLastSteps(SuccessRule):
    """Pendulum: cos(theta) >= ``min_cos`` on each of the last ``last_steps`` steps of the episode."""

    min_cos: float = 0.95
    last_steps: int = 50

    def reset(self) -> None:
        self.steps, self.upright_run = 0, 0

    def update(self, obs, info, terminated, horizon):
        self.steps += 1
        self.upright_run = self.upright_run + 1 if obs[0] >= self.min_cos else 0
        return self.steps >= horizon and self.upright_run >= self.last_steps


@dataclass
class SurvivesHorizon(SuccessRule):
    """CartPole: no termination for the whole episode."""

    def reset(self) -> None:
        self.steps, self.failed = 0, False

    def update(self, obs, info, terminated, horizon):
        self.steps += 1
        self.failed = self.failed or terminated
        return self.steps >= horizon and not self.failed


@dataclass
class AnyStepInfoSuccess(SuccessRule):
    """Meta-World: ``info["success"]`` on any step."""

    def reset(self) -> None:
        self.steps, self.met = 0, False

    def update(self, obs, info, terminated, horizon):
        self.steps += 1
        self.met = self.met or bool(info.get("success", False))
        return self.met


@dataclass
class InfoSuccessCount(SuccessRule):
    """Adroit (the D4RL rule): ``info["success"]`` on at least ``min_steps`` steps."""

    min_steps: int = 26

    def reset(self) -> None:
        self.steps, self.count = 0, 0

    def update(self, obs, info, terminated, horizon):
        self.steps += 1
        self.count += bool(info.get("success", False))
        return self.count >= self.min_steps


class SuccessTracker(gym.Wrapper):
    """Adds ``info["is_success"]`` (the task's rule, so far in the episode) to every step."""

    def __init__(self, env: gym.Env, rule: SuccessRule, horizon: int):
        super().__init__(env)
        self.rule = rule.__class__(**_fields(rule))  # a fresh copy: rules keep per-episode state
        self.horizon = horizon

    def reset(self, **kwargs):
        self.rule.reset()
        obs, info = self.env.reset(**kwargs)
        info["is_success"] = False
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["is_success"] = self.rule.update(obs, info, terminated, self.horizon)
        return obs, reward, terminated, truncated, info


def _fields(rule: SuccessRule) -> dict:
    return {k: getattr(rule, k) for k in getattr(rule, "__dataclass_fields__", {})}
