"""Record expert demonstrations of a registry task as a LeRobot v3.0 dataset."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dataset_tools.atomic import atomic_directory
from dataset_tools.fast_writer import skip_needless_image_embedding
from dataset_tools.tasks import Task, get_task, run_episode
from policies.repadapt.task_spec import TaskSpec, write_task_specs

STATE, ACTION = "observation.state", "action"


def dataset_features(task: Task, camera_shape: tuple[int, int, int] | None = None) -> dict:
    """The LeRobot features of a task's dataset (state, action, reward, success, done, camera)."""
    features = {
        STATE: {"dtype": "float32", "shape": (task.state_dim,), "names": list(task.state_names)},
        ACTION: {"dtype": "float32", "shape": (task.action_dim,), "names": list(task.action_names)},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }
    if camera_shape is not None:
        features[camera_key(task)] = {
            "dtype": "video",
            "shape": camera_shape,
            "names": ["height", "width", "channels"],
        }
    return features


def camera_key(task: Task) -> str:
    return f"observation.images.{'corner' if task.family == 'metaworld' else 'main'}"


def task_spec(task: Task, states: np.ndarray, actions: np.ndarray, seeds: list[int], env) -> TaskSpec:
    """The task's sizes, names and statistics over its recorded frames."""
    return TaskSpec(
        name=task.name,
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        state_names=list(task.state_names),
        action_names=list(task.action_names),
        state_mean=states.mean(0).tolist(),
        state_std=states.std(0).tolist(),
        action_mean=actions.mean(0).tolist(),
        action_std=actions.std(0).tolist(),
        action_low=np.asarray(env.action_space.low, dtype=float).tolist(),
        action_high=np.asarray(env.action_space.high, dtype=float).tolist(),
        seeds=seeds,
    )


@dataclass
class RecordSummary:
    root: Path
    episodes: int
    frames: int
    attempted: int
    successes: int
    seeds: list[int]


class Renderer:
    """Camera frames off-screen: Meta-World upright and without shadows (4-7x faster)."""

    def __init__(self, task: Task, env):
        self.flip = task.family == "metaworld"
        if self.flip:
            env.unwrapped.model.light_castshadow[:] = 0
        self.env = env

    def __call__(self) -> np.ndarray:
        frame = np.asarray(self.env.render())
        return np.ascontiguousarray(frame[::-1] if self.flip else frame)


def record_dataset(
    task_name: str,
    num_episodes: int,
    repo_id: str,
    root: str | os.PathLike,
    seed: int = 0,
    expert_path: str | None = None,
    expert_noise: float = 0.0,
    keep_failures: bool = False,
    render: bool = False,
    overwrite: bool = False,
    max_attempts: int | None = None,
    progress: bool = True,
) -> RecordSummary:
    """Roll out the task's expert from seeds ``seed, seed+1, ...`` and write the kept episodes.

    Failed episodes are dropped unless ``keep_failures``; at most ``max_attempts`` seeds are tried
    (default ``3 * num_episodes + 10``). The dataset is written beside ``root`` and moved into place
    when complete, so an interrupted recording leaves no dataset at ``root``.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if num_episodes < 1:
        raise ValueError(f"--num_episodes must be >= 1, got {num_episodes}")
    task = get_task(task_name)
    if render:
        os.environ.setdefault("MUJOCO_GL", "egl")
    env = task.make_env(render_mode="rgb_array" if render else None)
    expert = task.make_expert(env, expert_path=expert_path, noise_std=expert_noise, seed=seed)
    renderer = Renderer(task, env) if render else None
    max_attempts = max_attempts or 3 * num_episodes + 10
    root = Path(root)
    with atomic_directory(root, overwrite) as staging, skip_needless_image_embedding():
        dataset = None
        kept_seeds: list[int] = []
        states, actions = [], []
        attempted = successes = frames = 0
        bar = tqdm(total=num_episodes, desc=f"record {task.name}", unit="ep", disable=not progress)
        for episode_seed in range(seed, seed + max_attempts):
            if len(kept_seeds) == num_episodes:
                break
            expert.reset()
            images: list[np.ndarray] = []

            def act(obs, _images=images):
                if renderer is not None:
                    _images.append(renderer())
                return expert.act(obs)

            rows, success = run_episode(env, act, episode_seed)
            attempted += 1
            successes += success
            bar.set_postfix(success=f"{successes}/{attempted}")
            if not (success or keep_failures):
                continue
            if dataset is None:
                shape = images[0].shape if images else None
                dataset = LeRobotDataset.create(
                    repo_id,
                    fps=task.fps,
                    features=dataset_features(task, shape),
                    root=staging.path,
                    robot_type=task.family,
                    use_videos=True,
                )
                staging.close_on_abort(dataset.finalize)
            for i, row in enumerate(rows):
                frame = {
                    STATE: np.asarray(row["obs"], dtype=np.float32),
                    ACTION: np.asarray(row["action"], dtype=np.float32).reshape(task.action_dim),
                    "next.reward": np.array([row["reward"]], dtype=np.float32),
                    "next.success": np.array([row["success"]], dtype=bool),
                    "next.done": np.array([row["done"]], dtype=bool),
                    "task": task.name,
                }
                if images:
                    frame[camera_key(task)] = images[i]
                dataset.add_frame(frame)
                states.append(frame[STATE])
                actions.append(frame[ACTION])
            dataset.save_episode()
            frames += len(rows)
            kept_seeds.append(episode_seed)
            bar.update(1)
        bar.close()
        env.close()
        if len(kept_seeds) < num_episodes:
            raise RuntimeError(
                f"the {task.name} expert succeeded in {successes} of {attempted} episodes; "
                f"{len(kept_seeds)} of the {num_episodes} asked for were kept "
                "(pass --keep_failures=true to keep failed episodes too)"
            )
        dataset.finalize()
        spec = task_spec(task, np.stack(states), np.stack(actions), kept_seeds, env)
        write_task_specs(staging.path, {task.name: spec})
    return RecordSummary(root, len(kept_seeds), frames, attempted, successes, kept_seeds)
