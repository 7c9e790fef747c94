"""Meta-World's own scripted policies (``metaworld.policies``) as experts."""

from __future__ import annotations

import numpy as np
from metaworld.policies import ENV_POLICY_MAP

from dataset_tools.experts.base import Expert


class MetaWorldExpert(Expert):
    """The scripted policy of a Meta-World v3 environment, e.g. ``window-open-v3``."""

    def __init__(self, env_name: str, action_low, action_high, noise_std: float = 0.0, seed=None):
        super().__init__(action_low, action_high, noise_std, seed)
        self.policy = ENV_POLICY_MAP[env_name]()

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        return np.stack([self.policy.get_action(o) for o in obs])
