"""What a repadapt policy knows about one task, and where a dataset says it.

A LeRobot dataset recorded or merged by ``repadapt-data`` carries ``meta/repadapt_tasks.json``:
for every task its true state and action dimensions and names, its own normalisation
statistics and the seeds its episodes were recorded with. A merged dataset pads every
task's features to the largest dimensions, so this file is the only place a task's own
size and statistics survive. The policy reads it (``policies`` imports nothing from
``dataset_tools``); the data tools write it with :func:`write_task_specs`.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

TASK_SPECS_FILE = "meta/repadapt_tasks.json"
FORMAT_VERSION = 1


@dataclass
class TaskSpec:
    """One task as a policy sees it: sizes, feature names and normalisation statistics.

    ``state_mean``/``state_std`` and ``action_mean``/``action_std`` are over the task's own
    (unpadded) features. ``seeds`` are the environment seeds of the recorded episodes, kept so
    that evaluation can avoid them.
    """

    name: str
    state_dim: int
    action_dim: int
    state_names: list[str]
    action_names: list[str]
    state_mean: list[float]
    state_std: list[float]
    action_mean: list[float]
    action_std: list[float]
    action_low: list[float] = field(default_factory=list)
    action_high: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        checks = {
            "state_names": (self.state_names, self.state_dim),
            "state_mean": (self.state_mean, self.state_dim),
            "state_std": (self.state_std, self.state_dim),
            "action_names": (self.action_names, self.action_dim),
            "action_mean": (self.action_mean, self.action_dim),
            "action_std": (self.action_std, self.action_dim),
        }
        for key, (values, dim) in checks.items():
            if len(values) != dim:
                raise ValueError(f"task {self.name!r}: {key} has {len(values)} entries, expected {dim}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TaskSpec:
        return cls(**data)


def read_task_specs(root: str | Path) -> dict[str, TaskSpec]:
    """Read ``meta/repadapt_tasks.json`` of the dataset at ``root``; name the file on any failure."""
    path = Path(root) / TASK_SPECS_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing: this dataset was not written by repadapt-data (record or merge), "
            "so the tasks' own dimensions and statistics are unknown"
        )
    try:
        data = json.loads(path.read_text())
        return {name: TaskSpec.from_dict(spec) for name, spec in data["tasks"].items()}
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path} is not a valid repadapt task file: {err}") from err


def write_task_specs(root: str | Path, specs: dict[str, TaskSpec]) -> Path:
    """Write the task file atomically (a temporary file, then a rename)."""
    path = Path(root) / TASK_SPECS_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    payload = {"format_version": FORMAT_VERSION, "tasks": {n: s.to_dict() for n, s in specs.items()}}
    tmp.write_text(json.dumps(payload, indent=2))
    os.replace(tmp, path)
    return path
