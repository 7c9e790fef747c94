"""The expert interface: a deterministic controller plus optional Gaussian action noise."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Expert(ABC):
    """Maps observations to actions; ``act`` takes one observation (D,) or a batch (N, D).

    Args:
        action_low, action_high: the environment's action box; actions are clipped to it.
        noise_std: standard deviation of Gaussian noise added to each action, as a fraction
            of the half-width of the action box (0 gives the deterministic expert).
        seed: seed of the noise generator.
    """

    def __init__(self, action_low, action_high, noise_std: float = 0.0, seed: int | None = None):
        if noise_std < 0:
            raise ValueError(f"--expert_noise must be >= 0, got {noise_std}")
        self.action_low = np.asarray(action_low, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        self.noise_std = float(noise_std)
        self.rng = np.random.default_rng(seed)

    @abstractmethod
    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        """The noise-free action for a batch of observations (N, D) -> (N, A)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        batch = obs.reshape(-1, obs.shape[-1])
        action = self.mean_action(batch)
        if self.noise_std > 0:
            half_width = (self.action_high - self.action_low) / 2
            action = action + self.rng.normal(0.0, self.noise_std, size=action.shape) * half_width
        # the same values as np.clip, cheaper per call (2.0 vs 2.7 µs, benchmarks/small_call_costs.py)
        action = np.minimum(np.maximum(action, self.action_low), self.action_high).astype(np.float32)
        return action if obs.ndim > 1 else action[0]

    def reset(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Called at the start of every episode; stateless experts ignore it."""
