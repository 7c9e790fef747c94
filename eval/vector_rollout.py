"""Run seeded episodes in a vector env, a batch of ``num_envs`` episodes at a time.

Each batch starts together (``policy.reset()`` once, so policies with action queues or
observation histories see aligned episodes) and runs until its last episode ends. A finished
sub-env is held (:class:`eval.simulators.HoldAfterEpisodeEnd`): it costs no simulation, its
padded steps are masked out, and its episode's success is read from the step's
``info["final_info"]`` (``AutoresetMode.SAME_STEP``). When the last batch is short, the spare
sub-envs are not reset (``reset_mask``) and stay held.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from eval.metrics import EpisodeResult
from eval.policy_loading import EvalPolicy
from eval.simulators import NEW_EPISODE_OPTION

STEP_SLACK = 5  # steps past the time limit after which a batch that has not ended is a bug


def _step_success(info: dict, done: np.ndarray) -> np.ndarray:
    """Per sub-env ``is_success`` of this step: the finished episodes' from ``final_info``."""
    n = len(done)
    success = np.zeros(n, dtype=bool)
    if "is_success" in info:
        success |= np.asarray(info["is_success"], dtype=bool) & np.asarray(
            info.get("_is_success", np.ones(n, dtype=bool)), dtype=bool
        )
    final = info.get("final_info")
    if isinstance(final, dict) and "is_success" in final:
        has = np.asarray(final.get("_is_success", np.ones(n, dtype=bool)), dtype=bool) & done
        success[has] = np.asarray(final["is_success"], dtype=bool)[has]
    return success


def run_batch(
    vec: gym.vector.VectorEnv, policy: EvalPolicy, task: str, seeds: list[int], max_steps: int
) -> list[EpisodeResult]:
    """One batch: ``len(seeds) <= vec.num_envs`` episodes started together and run to their end."""
    n = vec.num_envs
    active = np.zeros(n, dtype=bool)
    active[: len(seeds)] = True
    options: dict = {NEW_EPISODE_OPTION: True}
    if not active.all():
        options["reset_mask"] = active
    obs, _ = vec.reset(seed=[*seeds, *([None] * (n - len(seeds)))], options=options)
    policy.reset()
    running = active.copy()
    returns = np.zeros(n)
    lengths = np.zeros(n, dtype=int)
    success = np.zeros(n, dtype=bool)
    for _ in range(max_steps + STEP_SLACK):
        if not running.any():
            break
        actions = policy.act(obs, task)
        obs, reward, terminated, truncated, info = vec.step(actions)
        done = np.asarray(terminated) | np.asarray(truncated)
        returns[running] += np.asarray(reward, dtype=float)[running]
        lengths[running] += 1
        success[running] |= _step_success(info, done)[running]
        running &= ~done
    else:
        if running.any():
            raise RuntimeError(f"episodes of seeds {np.asarray(seeds)[running[: len(seeds)]]} did not end")
    return [EpisodeResult(seeds[i], returns[i], bool(success[i]), int(lengths[i])) for i in range(len(seeds))]


def run_vector_episodes(
    vec: gym.vector.VectorEnv,
    policy: EvalPolicy,
    task: str,
    seeds: list[int],
    max_steps: int,
    on_batch: Callable[[list[EpisodeResult]], None] | None = None,
) -> list[EpisodeResult]:
    """All ``seeds``, ``vec.num_envs`` at a time; results in the order of ``seeds``."""
    results: list[EpisodeResult] = []
    for start in range(0, len(seeds), vec.num_envs):
        batch = run_batch(vec, policy, task, seeds[start : start + vec.num_envs], max_steps)
        results.extend(batch)
        if on_batch is not None:
            on_batch(batch)
    return results
