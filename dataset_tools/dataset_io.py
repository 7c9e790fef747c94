"""Read a LeRobot dataset's frames as arrays, naming the file when something is missing or corrupt."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REQUIRED_META = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")


@dataclass
class DatasetFrames:
    """All frames of a dataset as numpy columns, with episode boundaries and task strings."""

    root: Path
    fps: int
    state: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    success: np.ndarray
    done: np.ndarray
    episode_index: np.ndarray
    task: list[str]

    @property
    def num_episodes(self) -> int:
        return len(np.unique(self.episode_index))

    def episodes(self):
        """Yield each episode as a dict of arrays (``state``, ``action``, ``reward``, ...)."""
        bounds = np.flatnonzero(np.diff(self.episode_index)) + 1
        for start, stop in zip(np.r_[0, bounds], np.r_[bounds, len(self.episode_index)], strict=True):
            yield {
                "episode_index": int(self.episode_index[start]),
                "state": self.state[start:stop],
                "action": self.action[start:stop],
                "reward": self.reward[start:stop],
                "success": self.success[start:stop],
                "done": self.done[start:stop],
                "task": self.task[start:stop],
            }


def check_dataset_files(root: str | os.PathLike) -> Path:
    """Raise FileNotFoundError naming the first missing metadata file of the dataset at ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset root {root} does not exist")
    for rel in REQUIRED_META:
        if not (root / rel).is_file():
            raise FileNotFoundError(f"{root / rel} is missing: {root} is not a complete LeRobot dataset")
    if not list((root / "data").glob("*/*.parquet")):
        raise FileNotFoundError(f"{root / 'data'} holds no parquet files: {root} has no frames")
    return root


def load_frames(repo_id: str, root: str | os.PathLike) -> DatasetFrames:
    """Load a dataset through LeRobot's own reader and return its frames as arrays."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = check_dataset_files(root)
    try:
        dataset = LeRobotDataset(repo_id, root=root)
        table = dataset.hf_dataset.with_format(None).data.table
    except Exception as err:  # pyarrow, json and datasets errors: name the dataset
        raise ValueError(f"cannot read the LeRobot dataset at {root}: {err}") from err
    tasks = dataset.meta.tasks
    index_to_task = {int(i): str(t) for t, i in zip(tasks.index, tasks["task_index"], strict=True)}

    def column(name: str) -> np.ndarray:
        if name not in table.column_names:
            raise ValueError(f"the LeRobot dataset at {root} has no {name!r} feature")
        # Features of shape (1,) are stored as scalars: always return (frames, size).
        return np.stack(table.column(name).to_numpy(zero_copy_only=False)).reshape(table.num_rows, -1)

    task_index = table.column("task_index").to_numpy()
    return DatasetFrames(
        root=root,
        fps=int(dataset.meta.fps),
        state=column("observation.state").astype(np.float32),
        action=column("action").astype(np.float32),
        reward=column("next.reward").reshape(-1).astype(np.float32),
        success=column("next.success").reshape(-1).astype(bool),
        done=column("next.done").reshape(-1).astype(bool),
        episode_index=table.column("episode_index").to_numpy(),
        task=[index_to_task[int(i)] for i in task_index],
    )
