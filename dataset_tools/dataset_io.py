"""Read a LeRobot dataset's frames as arrays, refusing a damaged one (naming the file, episode and frame)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from policies.repadapt.dataset_checks import check_dataset, check_task_specs_fit
from policies.repadapt.task_spec import TaskSpec, read_task_specs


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
    features: dict = field(default_factory=dict)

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


def load_frames(repo_id: str, root: str | os.PathLike) -> DatasetFrames:
    """Check the dataset (:func:`check_dataset`), then load it through LeRobot's own reader as arrays."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    features = check_dataset(root)["features"]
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
        features=features,
    )


def task_specs_of(frames: DatasetFrames) -> dict[str, TaskSpec]:
    """``meta/repadapt_tasks.json`` of the dataset, checked against its tasks and stored widths."""
    specs = read_task_specs(frames.root)
    check_task_specs_fit(frames.root, specs, frames.features, sorted(set(frames.task)))
    return specs
