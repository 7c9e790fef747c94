"""Merge datasets of different tasks, even of different state and action sizes, into one.

``lerobot-edit-dataset merge`` needs equal features; the paper's pairs differ (Pendulum 3 states,
CartPole 4; Door 39/28, Hammer 46/26). Every frame is zero-padded to the largest sizes and keeps
its own ``task``; each task's true sizes, names and statistics go to ``meta/repadapt_tasks.json``,
so nothing about a task is lost.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dataset_tools.atomic import atomic_directory
from dataset_tools.dataset_io import load_frames, task_specs_of
from dataset_tools.fast_writer import skip_needless_image_embedding
from dataset_tools.record import ACTION, STATE
from policies.repadapt.task_spec import TaskSpec, write_task_specs

ENV_STATE = "observation.environment_state"


def merged_features(state_dim: int, action_dim: int, environment_state: bool = False) -> dict:
    features = {
        STATE: {
            "dtype": "float32",
            "shape": (state_dim,),
            "names": [f"state_{i:02d}" for i in range(state_dim)],
        },
        ACTION: {
            "dtype": "float32",
            "shape": (action_dim,),
            "names": [f"action_{i:02d}" for i in range(action_dim)],
        },
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }
    if environment_state:  # for LeRobot policies that need it (ACT): the same padded state
        features[ENV_STATE] = {**features[STATE], "names": list(features[STATE]["names"])}
    return features


def _union_specs(sources: list[tuple[str, dict[str, TaskSpec]]]) -> dict[str, TaskSpec]:
    specs: dict[str, TaskSpec] = {}
    for root, task_specs in sources:
        for name, spec in task_specs.items():
            if name in specs and (specs[name].state_dim, specs[name].action_dim) != (
                spec.state_dim,
                spec.action_dim,
            ):
                raise ValueError(
                    f"task {name!r} has state/action sizes {spec.state_dim}/{spec.action_dim} in {root} "
                    f"but {specs[name].state_dim}/{specs[name].action_dim} in an earlier dataset"
                )
            if name in specs:
                raise ValueError(f"task {name!r} appears in more than one input dataset (again in {root})")
            specs[name] = spec
    return specs


def merge_datasets(
    repo_ids: list[str],
    roots: list[str | os.PathLike],
    repo_id: str,
    root: str | os.PathLike,
    overwrite: bool = False,
    progress: bool = True,
    environment_state: bool = False,
    min_action_dim: int = 1,
) -> Path:
    """Write one dataset holding every episode of the inputs, padded to the largest sizes.

    ``environment_state`` also stores the padded state as ``observation.environment_state``, which
    LeRobot's ACT needs when there is no image. ``min_action_dim`` pads actions to at least that
    many dimensions: LeRobot 0.6.1 stores a (1,)-shaped feature as a scalar, and ACT's action
    chunks of such a feature come out (B, T) instead of (B, T, 1) and break its loss.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    if len(repo_ids) != len(roots):
        raise ValueError(f"--repo_ids has {len(repo_ids)} entries but --roots has {len(roots)}")
    if len(repo_ids) < 2:
        raise ValueError("--repo_ids needs at least two datasets to merge")
    inputs = [load_frames(r, p) for r, p in zip(repo_ids, roots, strict=True)]
    specs = _union_specs([(str(f.root), task_specs_of(f)) for f in inputs])
    state_dim = max(s.state_dim for s in specs.values())
    action_dim = max(min_action_dim, *(s.action_dim for s in specs.values()))
    fps = {f.fps for f in inputs}
    if len(fps) > 1:
        # Each task keeps its own timing in the registry; the merged dataset's fps is nominal.
        fps = {max(fps)}
    with atomic_directory(Path(root), overwrite) as staging, skip_needless_image_embedding():
        out = LeRobotDataset.create(
            repo_id,
            fps=fps.pop(),
            features=merged_features(state_dim, action_dim, environment_state),
            root=staging.path,
            robot_type="repadapt-merged",
            use_videos=False,
        )
        staging.close_on_abort(out.finalize)
        total = sum(f.num_episodes for f in inputs)
        bar = tqdm(total=total, desc="merge", unit="ep", disable=not progress)
        for frames in inputs:
            for episode in frames.episodes():
                for i in range(len(episode["state"])):
                    frame = {
                        STATE: _pad(episode["state"][i], state_dim),
                        ACTION: _pad(episode["action"][i], action_dim),
                        "next.reward": np.array([episode["reward"][i]], dtype=np.float32),
                        "next.success": np.array([episode["success"][i]], dtype=bool),
                        "next.done": np.array([episode["done"][i]], dtype=bool),
                        "task": episode["task"][i],
                    }
                    if environment_state:
                        frame[ENV_STATE] = frame[STATE].copy()
                    out.add_frame(frame)
                out.save_episode()
                bar.update(1)
        bar.close()
        out.finalize()
        write_task_specs(staging.path, specs)
    return Path(root)


def _pad(values: np.ndarray, size: int) -> np.ndarray:
    out = np.zeros(size, dtype=np.float32)
    out[: len(values)] = values
    return out
