"""Per-call costs behind the Pendulum rows of the evaluation-speed benchmark (issue 4).

    .venv/bin/python benchmarks/small_call_costs.py

Times, best of 5 windows of many calls, in one process: the Pendulum expert's ``act`` at batch
1 and 8, the numpy form of its torque (the one before the row-by-row controller), ``np.clip``
against ``np.minimum``/``np.maximum`` on one action, and one 256x256 float32 layer at batch 1
and 8 (the repadapt network's widest). Prints microseconds per call.
"""

from __future__ import annotations

import time

import numpy as np

from dataset_tools.experts.classic import PendulumExpert


def per_call_us(fn, calls: int = 5000, windows: int = 5) -> float:
    for _ in range(calls // 10):
        fn()
    best = float("inf")
    for _ in range(windows):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


def numpy_torque(expert: PendulumExpert, obs: np.ndarray) -> np.ndarray:
    """The vectorised controller the row-by-row one replaced (same rule, numpy calls)."""
    cos_th, sin_th, thdot = obs[:, 0], obs[:, 1], obs[:, 2]
    theta = np.arctan2(sin_th, cos_th)
    energy = 0.5 * thdot**2 + expert.w2 * (cos_th - 1.0)
    pump = np.where(np.abs(thdot) < 1e-3, expert.max_torque, 2.0 * thdot * (-energy))
    balance = -(expert.gain @ np.stack([theta, thdot]))[0]
    torque = np.where(cos_th > expert.balance_cos, balance, pump)
    return np.clip(torque, -expert.max_torque, expert.max_torque)[:, None]


def main() -> None:
    expert = PendulumExpert([-2.0], [2.0])
    one = np.array([[0.3, 0.95, 1.0]], np.float32)
    eight = np.repeat(one, 8, axis=0)
    one64 = one.astype(np.float64)
    action, low, high = np.array([[0.5]]), np.array([-2.0]), np.array([2.0])
    rng = np.random.default_rng(0)
    weight = rng.standard_normal((256, 256)).astype(np.float32)
    x1, x8 = (rng.standard_normal((n, 256)).astype(np.float32) for n in (1, 8))
    rows = {
        "Pendulum expert act, batch 1": lambda: expert.act(one),
        "Pendulum expert act, batch 8": lambda: expert.act(eight),
        "row-by-row torque, batch 1": lambda: expert.mean_action(one64),
        "numpy torque (the old form), batch 1": lambda: numpy_torque(expert, one64),
        "np.clip of one action": lambda: np.clip(action, low, high),
        "np.minimum(np.maximum(...)) of one action": lambda: np.minimum(np.maximum(action, low), high),
        "one 256x256 float32 layer, batch 1": lambda: x1 @ weight,
        "one 256x256 float32 layer, batch 8": lambda: x8 @ weight,
    }
    for name, fn in rows.items():
        print(f"{name}: {per_call_us(fn):.1f} µs")


if __name__ == "__main__":
    main()
