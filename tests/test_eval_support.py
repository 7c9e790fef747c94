"""Helpers for the evaluation tests (no tests here): small real LeRobot checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

from policies.repadapt.task_spec import TaskSpec, read_task_specs


def save_repadapt_checkpoint(dataset_root: Path, out: Path, repo_id: str = "local/pendulum") -> Path:
    """An untrained repadapt policy for the dataset, saved as LeRobot saves a checkpoint.

    ``make_policy`` with the dataset's metadata, ``make_pre_post_processors`` with its stats, and
    ``save_pretrained`` of all three into ``out`` (the ``pretrained_model`` directory).
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from policies.repadapt.configuration_repadapt import RepAdaptConfig

    meta = LeRobotDatasetMetadata(repo_id, root=dataset_root)
    config = RepAdaptConfig(device="cpu", push_to_hub=False)
    policy = make_policy(config, ds_meta=meta)
    pre, post = make_pre_post_processors(config, dataset_stats=meta.stats)
    out.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


def rename_checkpoint_task(checkpoint: Path, out: Path, name: str, state_dim: int | None = None) -> Path:
    """A copy of ``checkpoint`` whose only task is renamed (and optionally given another state size)."""
    import shutil

    shutil.copytree(checkpoint, out)
    config = json.loads((out / "config.json").read_text())
    spec = TaskSpec.from_dict(config["tasks"][0])
    spec.name = name
    if state_dim is not None and state_dim != spec.state_dim:
        extra = state_dim - spec.state_dim
        spec.state_dim = state_dim
        spec.state_names = [*spec.state_names, *(f"extra_{i}" for i in range(extra))]
        spec.state_mean = [*spec.state_mean, *([0.0] * extra)]
        spec.state_std = [*spec.state_std, *([1.0] * extra)]
    config["tasks"] = [spec.to_dict()]
    (out / "config.json").write_text(json.dumps(config, indent=2))
    return out


def demo_seeds_of(dataset_root: Path, task: str) -> list[int]:
    return list(read_task_specs(dataset_root)[task].seeds)
