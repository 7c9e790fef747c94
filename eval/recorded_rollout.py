"""Episodes recorded to Rerun: run one at a time in an in-process env, logged step by step.

The recorder (:class:`eval.rerun_log.RolloutRecorder`) gets the state, action, reward and success
of each step, the policy's task embedding z with the mean embedding of every task the policy
knows (repadapt policies), the camera frame (``render=True``) and the MuJoCo model and data for
a 3D replay. Frame and MuJoCo poses are those of the state the action was chosen in.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dataset_tools.tasks import Task, get_task, run_episode
from eval.errors import EvalInputError
from eval.metrics import EpisodeResult
from eval.policy_loading import EvalPolicy
from eval.simulators import make_task_env, mujoco_model_data

logger = logging.getLogger(__name__)

MEAN_EMBEDDING_STATES = 200


def expert_states(task: Task, seed: int, max_states: int = MEAN_EMBEDDING_STATES) -> np.ndarray:
    """Up to ``max_states`` states, evenly spaced, of one expert episode of ``task``."""
    env = task.make_env()
    try:
        expert = task.make_expert(env)
        rows, _ = run_episode(env, expert.act, seed)
    finally:
        env.close()
    states = np.stack([r["obs"] for r in rows]).astype(np.float32)
    keep = np.linspace(0, len(states) - 1, min(max_states, len(states))).round().astype(int)
    return states[keep]


def task_mean_embeddings(policy: EvalPolicy, fallback_task: str) -> dict[str, np.ndarray] | None:
    """Mean z of each task the policy knows, over states of an expert episode of that task.

    None when the policy has no embedding. A known task that is not in the registry, or whose
    expert is unavailable, is left out (with a warning).
    """
    names = policy.known_tasks or [fallback_task]
    means: dict[str, np.ndarray] = {}
    for name in names:
        try:
            task = get_task(name)
            demo = sorted(policy.demo_seeds(name))
            states = expert_states(task, demo[0] if demo else 0)
        except (ValueError, FileNotFoundError) as err:
            logger.warning(f"no mean embedding for task {name!r}: {err}")
            continue
        z = policy.embed(states, name)
        if z is None:
            return None
        means[name] = z.mean(axis=0)
    return means or None


def _load_recorder_class():
    try:
        from eval.rerun_log import RolloutRecorder
    except ImportError as err:
        raise EvalInputError(
            f"--rerun needs eval.rerun_log (Rerun logging), which failed to import: {err}"
        ) from err
    return RolloutRecorder


def run_recorded_episodes(
    task: Task,
    policy: EvalPolicy,
    seeds: list[int],
    rerun_path: str | Path,
    render: bool = False,
    on_episode: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """Run and record one episode per seed; the ``.rrd`` is written at ``rerun_path`` on close."""
    recorder_class = _load_recorder_class()
    task_means = task_mean_embeddings(policy, task.name)
    known = list(task_means) if task_means else policy.known_tasks
    env = make_task_env(task.name, render=render)
    recorder = recorder_class(rerun_path, task, render=render)
    results: list[EpisodeResult] = []
    try:
        for index, seed in enumerate(seeds):
            recorder.start_episode(index, seed, policy.name, known)
            result = _record_one(env, task, policy, seed, recorder, task_means, render)
            recorder.end_episode(result.to_dict())
            results.append(result)
            if on_episode is not None:
                on_episode(result)
    finally:
        recorder.close()
        env.close()
    return results


def _record_one(env, task: Task, policy: EvalPolicy, seed: int, recorder, task_means, render: bool):
    policy.reset()
    obs, _ = env.reset(seed=seed)
    handles = mujoco_model_data(env, task)
    episode_return, success, step = 0.0, False, 0
    while True:
        state = np.asarray(obs, dtype=np.float32)
        action = policy.act(state[None], task.name)[0]
        z = policy.embed(state[None], task.name)
        frame = env.render() if render else None
        pose = (handles[0], copy.copy(handles[1])) if handles else None  # the state acted in
        obs, reward, terminated, truncated, info = env.step(action)
        success = success or bool(info["is_success"])
        episode_return += float(reward)
        recorder.log_step(
            step,
            state=state,
            action=action,
            reward=float(reward),
            success=success,
            embedding=None if z is None else z[0],
            task_means=task_means,
            frame=frame,
            mj_model_data=pose,
        )
        step += 1
        if terminated or truncated:
            return EpisodeResult(seed, episode_return, success, step)
