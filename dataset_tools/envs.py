"""Simulators of the registry's tasks, as plain gymnasium environments.

Two small pieces that the libraries do not give us:

* :class:`ContinuousCartPoleEnv`: gymnasium's CartPole physics with a continuous force in
  [-1, 1] scaled to +/-10 N (the paper's CartPole has a continuous action, Table 1).
* :class:`SeededMetaWorldReset`: Meta-World ignores ``reset(seed=...)``; this wrapper makes
  each seed draw its own object and goal positions from the task's reset space (the space
  the MT1 benchmark samples its tasks from), so the same seed gives the same episode.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

CARTPOLE_ID = "repadapt/ContinuousCartPole-v0"
CARTPOLE_FORCE_N = 10.0


class ContinuousCartPoleEnv(CartPoleEnv):
    """CartPole-v1's dynamics, termination and +1 reward, driven by a force a * 10 N, a in [-1, 1]."""

    def __init__(self, render_mode: str | None = None):
        super().__init__(render_mode=render_mode)
        self._push_space = self.action_space  # Discrete(2): the direction CartPoleEnv.step expects
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def step(self, action):
        force = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        # CartPoleEnv.step pushes with +/-force_mag by a discrete direction and checks it against
        # its action space: set the magnitude and hand it the direction, so that gymnasium's own
        # integrator, termination and reward are used unchanged.
        self.force_mag = abs(force) * CARTPOLE_FORCE_N
        continuous_space, self.action_space = self.action_space, self._push_space
        try:
            return super().step(1 if force >= 0 else 0)
        finally:
            self.action_space = continuous_space


def register_envs() -> None:
    """Register our gymnasium ids (idempotent)."""
    if CARTPOLE_ID not in gym.registry:
        gym.register(id=CARTPOLE_ID, entry_point=ContinuousCartPoleEnv, max_episode_steps=500)


class SeededMetaWorldReset(gym.Wrapper):
    """Make ``reset(seed=s)`` on an MT1 environment deterministic and different for each seed."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        env.get_wrapper_attr("toggle_sample_tasks_on_reset")(False)
        self._mw = env.unwrapped
        self._mw.set_task(env.get_wrapper_attr("tasks")[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._mw._freeze_rand_vec = False
        self._mw.seeded_rand_vec = True
        self._mw.seed(int(seed))
        return self.env.reset(options=options)
