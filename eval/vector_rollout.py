"""Run seeded episodes in batches of ``envs.batch_size`` (see :mod:`eval.env_groups`).

Each batch starts together (``policy.reset()`` once, so policies with action queues or
observation histories see aligned episodes) and runs until its last episode ends. Envs whose
episode has ended are not simulated any more; their rewards after the end are not counted. When
the last batch is short, the spare envs stay idle.

A policy with a worker stand-in (``EvalPolicy.worker_actor``) runs inside the vector env's
workers, each group of envs to its episodes' end (:meth:`eval.env_groups.EnvGroup.run_episodes`,
the same loop); any other policy acts here, one batched ``act`` per step.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from eval.env_groups import STEP_SLACK, BatchedEpisodes
from eval.metrics import EpisodeResult
from eval.policy_loading import EvalPolicy


def run_batch(
    envs: BatchedEpisodes, policy: EvalPolicy, task: str, seeds: list[int], max_steps: int
) -> list[EpisodeResult]:
    """One batch: ``len(seeds) <= envs.num_envs`` episodes started together and run to their end."""
    n = len(seeds)
    policy.reset()
    if envs.actor is not None:
        returns, lengths, success, running = envs.run(seeds, max_steps)
        if running.any():
            raise RuntimeError(f"episodes of seeds {np.asarray(seeds)[running[:n]]} did not end")
        return [EpisodeResult(seeds[i], returns[i], bool(success[i]), int(lengths[i])) for i in range(n)]
    obs = envs.start(seeds)
    running = np.zeros(envs.num_envs, dtype=bool)
    running[:n] = True
    returns = np.zeros(envs.num_envs)
    lengths = np.zeros(envs.num_envs, dtype=int)
    success = np.zeros(envs.num_envs, dtype=bool)
    for _ in range(max_steps + STEP_SLACK):
        if not running.any():
            break
        obs, rewards, dones, successes = envs.step(policy.act(obs, task))
        returns[running] += rewards[running]
        lengths[running] += 1
        success |= successes & running
        running &= ~dones
    else:
        if running.any():
            raise RuntimeError(f"episodes of seeds {np.asarray(seeds)[running[:n]]} did not end")
    return [EpisodeResult(seeds[i], returns[i], bool(success[i]), int(lengths[i])) for i in range(n)]


def run_vector_episodes(
    envs: BatchedEpisodes,
    policy: EvalPolicy,
    task: str,
    seeds: list[int],
    max_steps: int,
    on_batch: Callable[[list[EpisodeResult]], None] | None = None,
) -> list[EpisodeResult]:
    """All ``seeds``, ``envs.batch_size`` at a time; results in the order of ``seeds``."""
    envs.use_actor(policy.worker_actor(task))
    results: list[EpisodeResult] = []
    for start in range(0, len(seeds), envs.batch_size):
        batch = run_batch(envs, policy, task, seeds[start : start + envs.batch_size], max_steps)
        results.extend(batch)
        if on_batch is not None:
            on_batch(batch)
    return results
