"""``repadapt-data info``: what a dataset holds, per task."""

from __future__ import annotations

import os

import numpy as np

from dataset_tools.dataset_io import load_frames, task_specs_of


def dataset_summary(repo_id: str, root: str | os.PathLike) -> dict:
    """Episodes, frames, tasks with their true sizes, and per-task return and success."""
    frames = load_frames(repo_id, root)
    specs = task_specs_of(frames)
    per_task: dict[str, dict] = {}
    for episode in frames.episodes():
        row = per_task.setdefault(episode["task"][0], {"returns": [], "successes": []})
        row["returns"].append(float(episode["reward"].sum()))
        row["successes"].append(bool(episode["success"][-1]))
    tasks = {}
    for name, row in per_task.items():
        spec = specs.get(name)
        returns = np.array(row["returns"])
        tasks[name] = {
            "episodes": len(returns),
            "state_dim": spec.state_dim if spec else None,
            "action_dim": spec.action_dim if spec else None,
            "return_mean": float(returns.mean()),
            "return_std": float(returns.std()),
            "success_rate": float(np.mean(row["successes"])),
            "seeds": spec.seeds if spec else [],
        }
    return {
        "root": str(frames.root),
        "episodes": frames.num_episodes,
        "frames": len(frames.episode_index),
        "fps": frames.fps,
        "state_dim": frames.state.shape[1],
        "action_dim": frames.action.shape[1],
        "tasks": tasks,
    }


def format_summary(summary: dict) -> str:
    lines = [
        f"dataset {summary['root']}",
        f"  episodes {summary['episodes']}, frames {summary['frames']}, fps {summary['fps']}, "
        f"stored state/action {summary['state_dim']}/{summary['action_dim']}",
    ]
    for name, t in summary["tasks"].items():
        lines.append(
            f"  task {name}: {t['episodes']} episodes, state/action {t['state_dim']}/{t['action_dim']}, "
            f"return {t['return_mean']:.2f} ± {t['return_std']:.2f}, success {100 * t['success_rate']:.0f}%"
        )
    return "\n".join(lines)
