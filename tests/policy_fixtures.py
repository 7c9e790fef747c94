"""Tiny repadapt datasets for the policy tests, made on the fly with LeRobotDataset.create.

States come from simple deterministic functions (no simulator) and the expert action is a fixed
function of the state, so a policy can learn it. A "pendulum"-like task has 3 state dims and 1
action, a "cartpole"-like task 4 and 1; a merged dataset pads pendulum's states to 4 dims.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from lerobot.configs.default import DatasetConfig
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.train import TrainPipelineConfig
from lerobot.datasets import LeRobotDataset

from policies.repadapt.task_spec import TaskSpec, write_task_specs

FPS = 10


def fast_train_config(
    repo_id: str, root: Path, policy: PreTrainedConfig, output_dir: Path, steps: int, log_freq: int
) -> TrainPipelineConfig:
    """repadapt-train's configuration for a tiny test run: batch 32, one checkpoint at the end."""
    return TrainPipelineConfig(
        dataset=DatasetConfig(repo_id=repo_id, root=str(root)),
        policy=policy,
        output_dir=output_dir,
        steps=steps,
        batch_size=32,
        save_freq=steps,
        log_freq=log_freq,
        env_eval_freq=0,
        num_workers=0,
    )


def pendulum_episode(episode: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """States [cos th, sin th, th_dot] along a deterministic swing; action = -2 sin th - 0.5 th_dot."""
    t = np.arange(steps, dtype=np.float64)
    theta = (0.5 + 0.3 * episode) * np.cos(0.3 * t + episode)
    theta_dot = -(0.5 + 0.3 * episode) * 0.3 * np.sin(0.3 * t + episode)
    states = np.stack([np.cos(theta), np.sin(theta), theta_dot], axis=1)
    actions = (-2.0 * np.sin(theta) - 0.5 * theta_dot)[:, None]
    return states.astype(np.float32), actions.astype(np.float32)


def cartpole_episode(episode: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """States [x, x_dot, th, th_dot] along a deterministic wobble; action = th + 0.5 th_dot + 0.1 x."""
    t = np.arange(steps, dtype=np.float64)
    x = 0.2 * np.sin(0.2 * t + episode)
    x_dot = 0.04 * np.cos(0.2 * t + episode)
    theta = 0.1 * np.cos(0.4 * t + 2 * episode)
    theta_dot = -0.04 * np.sin(0.4 * t + 2 * episode)
    states = np.stack([x, x_dot, theta, theta_dot], axis=1)
    actions = (theta + 0.5 * theta_dot + 0.1 * x)[:, None]
    return states.astype(np.float32), actions.astype(np.float32)


def reacher_episode(episode: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """A third task with larger dims: 5 states [q1, q2, q1_dot, q2_dot, goal] and 2 actions."""
    t = np.arange(steps, dtype=np.float64)
    q1, q2 = np.sin(0.1 * t + episode), np.cos(0.15 * t - episode)
    q1_dot, q2_dot = 0.1 * np.cos(0.1 * t + episode), -0.15 * np.sin(0.15 * t - episode)
    goal = np.full_like(t, 0.3 * episode)
    states = np.stack([q1, q2, q1_dot, q2_dot, goal], axis=1)
    actions = np.stack([goal - q1, -0.5 * q2 - q2_dot], axis=1)
    return states.astype(np.float32), actions.astype(np.float32)


EPISODE_FUNCTIONS = {"pendulum": pendulum_episode, "cartpole": cartpole_episode, "reacher": reacher_episode}
STATE_NAMES = {
    "pendulum": ["cos_theta", "sin_theta", "theta_dot"],
    "cartpole": ["x", "x_dot", "theta", "theta_dot"],
    "reacher": ["q1", "q2", "q1_dot", "q2_dot", "goal"],
}
ACTION_NAMES = {"pendulum": ["torque"], "cartpole": ["force"], "reacher": ["tau1", "tau2"]}


def episodes_of(task: str, n_episodes: int, steps: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [EPISODE_FUNCTIONS[task](e, steps) for e in range(n_episodes)]


def spec_from_episodes(task: str, episodes: list[tuple[np.ndarray, np.ndarray]]) -> TaskSpec:
    states = np.concatenate([s for s, _ in episodes])
    actions = np.concatenate([a for _, a in episodes])
    return TaskSpec(
        name=task,
        state_dim=states.shape[1],
        action_dim=actions.shape[1],
        state_names=STATE_NAMES[task],
        action_names=ACTION_NAMES[task],
        state_mean=states.mean(0).tolist(),
        state_std=states.std(0).tolist(),
        action_mean=actions.mean(0).tolist(),
        action_std=actions.std(0).tolist(),
        action_low=[-2.0] * actions.shape[1],
        action_high=[2.0] * actions.shape[1],
        seeds=list(range(len(episodes))),
    )


def make_dataset(
    root: Path, repo_id: str, tasks: dict[str, int], steps: int = 40, state_dim: int | None = None
) -> tuple[Path, dict[str, TaskSpec]]:
    """Write a repadapt dataset at ``root`` with ``tasks[name]`` episodes of each task.

    States are zero padded to ``state_dim`` (default: the largest over the tasks), actions to the
    largest action dim; ``meta/repadapt_tasks.json`` carries each task's own spec.
    """
    all_episodes = {name: episodes_of(name, n, steps) for name, n in tasks.items()}
    specs = {name: spec_from_episodes(name, eps) for name, eps in all_episodes.items()}
    s_dim = state_dim or max(s.state_dim for s in specs.values())
    a_dim = max(s.action_dim for s in specs.values())
    features = {
        "observation.state": {
            "dtype": "float32",
            "shape": (s_dim,),
            "names": [f"s{i}" for i in range(s_dim)],
        },
        "action": {"dtype": "float32", "shape": (a_dim,), "names": [f"a{i}" for i in range(a_dim)]},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(repo_id=repo_id, fps=FPS, features=features, root=root, use_videos=False)
    for name, episodes in all_episodes.items():
        for states, actions in episodes:
            for t in range(len(states)):
                state = np.zeros(s_dim, dtype=np.float32)
                state[: states.shape[1]] = states[t]
                action = np.zeros(a_dim, dtype=np.float32)
                action[: actions.shape[1]] = actions[t]
                last = t == len(states) - 1
                ds.add_frame(
                    {
                        "observation.state": state,
                        "action": action,
                        "next.reward": np.array([-abs(float(action[0]))], dtype=np.float32),
                        "next.success": np.array([last], dtype=bool),
                        "next.done": np.array([last], dtype=bool),
                        "task": name,
                    }
                )
            ds.save_episode()
    ds.finalize()
    write_task_specs(root, specs)
    return root, specs


def make_pendulum_dataset(
    root: Path, n_episodes: int = 3, steps: int = 40
) -> tuple[Path, dict[str, TaskSpec]]:
    """A single-task 3-dim "pendulum"-like dataset."""
    return make_dataset(root, "local/pendulum", {"pendulum": n_episodes}, steps)


def make_merged_dataset(
    root: Path, n_pendulum: int = 3, n_cartpole: int = 2, steps: int = 40
) -> tuple[Path, dict[str, TaskSpec]]:
    """A 2-task dataset: pendulum (padded to 4 dims) and a 4-dim "cartpole"."""
    return make_dataset(root, "local/merged", {"pendulum": n_pendulum, "cartpole": n_cartpole}, steps)


def make_three_task_dataset(root: Path, steps: int = 40) -> tuple[Path, dict[str, TaskSpec]]:
    """pendulum, cartpole and a 5-state, 2-action "reacher": a third adaptation stage."""
    return make_dataset(root, "local/three", {"pendulum": 3, "cartpole": 2, "reacher": 2}, steps)
