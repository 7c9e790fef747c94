"""Controllers for the classic-control tasks: Pendulum swing-up and CartPole balance.

The paper's experts are PPO agents (section 5.1.1); for these two low-dimensional tasks a
model-based controller is exact, deterministic and instant, so we write them here:

* Pendulum: energy-pumping swing-up (Astrom & Furuta 2000) switched to an LQR balance near
  the top, on gymnasium's ``Pendulum-v1`` model.
* CartPole: discrete-time LQR on the linearised CartPole physics of gymnasium.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_are

from dataset_tools.experts.base import Expert


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Discrete-time infinite-horizon LQR gain K for u = -K x."""
    p = solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


class PendulumExpert(Expert):
    """Swing-up by energy pumping, balance by LQR, for gymnasium ``Pendulum-v1`` (g=10, m=l=1).

    The model: thdot' = thdot + dt (3g/2l sin th + 3/(m l^2) u), th' = th + dt thdot', dt=0.05,
    torque in [-2, 2], th = 0 upright. E = thdot^2/2 + 3g/2l (cos th - 1) is 0 upright at rest and
    dE/dt = 3 u thdot, so u = k thdot (-E) pumps energy toward the upright orbit.
    """

    gravity, dt, max_torque = 10.0, 0.05, 2.0
    balance_cos = 0.85  # switch to LQR once the pole is within ~32 degrees of upright

    def __init__(self, action_low, action_high, noise_std: float = 0.0, seed: int | None = None):
        super().__init__(action_low, action_high, noise_std, seed)
        w2 = 3 * self.gravity / 2  # 3g/2l with l = 1
        dt = self.dt
        a = np.array([[1 + w2 * dt**2, dt], [w2 * dt, 1.0]])
        b = np.array([[3 * dt**2], [3 * dt]])
        self.gain = lqr_gain(a, b, np.diag([10.0, 1.0]), np.array([[0.1]]))
        self.w2 = w2

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        """Row by row in Python floats: evaluation calls it for 1-8 states a step, where a dozen
        numpy calls on 3 numbers cost 15 µs against Pendulum's 14 µs step (this costs 2 µs;
        benchmarks/small_call_costs.py)."""
        k_theta, k_thdot = float(self.gain[0, 0]), float(self.gain[0, 1])
        w2, max_torque, balance_cos = self.w2, self.max_torque, self.balance_cos
        torques = []
        for cos_th, sin_th, thdot in obs[:, :3].tolist():
            if cos_th > balance_cos:
                torque = -(k_theta * math.atan2(sin_th, cos_th) + k_thdot * thdot)
            elif abs(thdot) < 1e-3:
                torque = max_torque
            else:
                torque = 2.0 * thdot * -(0.5 * thdot * thdot + w2 * (cos_th - 1.0))
            torques.append(min(max(torque, -max_torque), max_torque))
        return np.array(torques, dtype=np.float64).reshape(-1, 1)


class CartPoleExpert(Expert):
    """LQR on gymnasium's CartPole physics (Euler, tau=0.02) for a force u * 10 N, u in [-1, 1]."""

    def __init__(self, action_low, action_high, noise_std: float = 0.0, seed: int | None = None):
        super().__init__(action_low, action_high, noise_std, seed)
        g, mc, mp, half_len, tau, force = 9.8, 1.0, 0.1, 0.5, 0.02, 10.0
        total = mc + mp
        # Linearised about the upright rest state: thetaacc and xacc as affine maps of (theta, F).
        denom = half_len * (4.0 / 3.0 - mp / total)
        th_th, th_f = g / denom, -1.0 / (total * denom)
        x_th, x_f = -mp * half_len * th_th / total, 1.0 / total - mp * half_len * th_f / total
        a = np.eye(4)
        a[0, 1] = a[2, 3] = tau
        a[1, 2], a[3, 2] = tau * x_th, tau * th_th
        b = np.array([[0.0], [tau * x_f * force], [0.0], [tau * th_f * force]])
        self.gain = lqr_gain(a, b, np.diag([1.0, 1.0, 10.0, 1.0]), np.array([[1.0]]))

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(-(obs[:, :4] @ self.gain.T), -1.0, 1.0)
