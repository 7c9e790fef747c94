"""Episode results, their summary for metrics.json, the deterioration of Table 5, atomic JSON."""

from __future__ import annotations

import json
import os
import platform
import uuid
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from eval.errors import EvalInputError

PACKAGES = {
    "repadapt": "lerobot_policy_repadapt",
    "lerobot": "lerobot",
    "torch": "torch",
    "gymnasium": "gymnasium",
    "gymnasium-robotics": "gymnasium-robotics",
    "mujoco": "mujoco",
    "metaworld": "metaworld",
    "numpy": "numpy",
    "rerun-sdk": "rerun-sdk",
}


@dataclass
class EpisodeResult:
    """One evaluated episode: its env seed, return, success and number of steps."""

    seed: int
    episode_return: float
    success: bool
    length: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": int(self.seed),
            "return": float(self.episode_return),
            "success": bool(self.success),
            "length": int(self.length),
        }


def summarize(episodes: list[EpisodeResult]) -> dict[str, Any]:
    """Success rate (fraction and %), return mean and std, mean length, and the per-episode rows."""
    returns = np.array([e.episode_return for e in episodes], dtype=float)
    successes = np.array([e.success for e in episodes], dtype=bool)
    lengths = np.array([e.length for e in episodes], dtype=float)
    n = len(episodes)
    return {
        "num_episodes": n,
        "num_successes": int(successes.sum()),
        "success_rate": float(successes.mean()) if n else float("nan"),
        "pc_success": float(successes.mean() * 100) if n else float("nan"),
        "return_mean": float(returns.mean()) if n else float("nan"),
        "return_std": float(returns.std()) if n else float("nan"),
        "episode_length_mean": float(lengths.mean()) if n else float("nan"),
        "total_steps": int(lengths.sum()),
        "episodes": [e.to_dict() for e in episodes],
    }


def versions() -> dict[str, str | None]:
    """Installed versions of the packages that decide an evaluation's numbers, and Python's."""
    found: dict[str, str | None] = {"python": platform.python_version()}
    for key, dist in PACKAGES.items():
        try:
            found[key] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            found[key] = None
    return found


def summary_line(metrics: dict[str, Any]) -> str:
    """One line: ``door expert:door: success 93.0% (93/100), return 812.3 ± 41.0, length 200.0, ...``."""
    return (
        f"{metrics['task']} {metrics['policy']['name']}: success {metrics['pc_success']:.1f}% "
        f"({metrics['num_successes']}/{metrics['num_episodes']}), return {metrics['return_mean']:.1f} "
        f"± {metrics['return_std']:.1f}, length {metrics['episode_length_mean']:.1f}, "
        f"{metrics['num_episodes']} episodes in {metrics['wall_time_s']:.1f} s"
    )


def check_writable(path: str | Path, flag: str) -> Path:
    """Fail early (before any episode runs) if a file cannot be written at ``path``."""
    p = Path(path).expanduser()
    if p.is_dir():
        raise EvalInputError(f"{flag}={path} is a directory, not a file path")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        probe = p.parent / f".{p.name}.{uuid.uuid4().hex[:8]}.probe"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise EvalInputError(f"{flag}={path} is not writable: {err.strerror or err}") from None
    return p


def write_json_atomic(path: str | Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as JSON to a temporary file beside ``path``, then ``os.replace`` it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_metrics(path: str | Path, flag: str) -> dict[str, Any]:
    """A metrics.json written by repadapt-eval; a clear error naming ``flag`` otherwise."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise EvalInputError(f"{flag}={path} does not exist") from None
    except (OSError, json.JSONDecodeError) as err:
        raise EvalInputError(f"{flag}={path} is not a readable metrics.json: {err}") from None
    missing = [k for k in ("task", "success_rate", "return_mean") if k not in data]
    if missing:
        raise EvalInputError(f"{flag}={path} is not a repadapt-eval metrics.json (missing {missing})")
    return data


def deterioration(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    """The paper's deterioration (Table 5): before minus after, for success and return.

    ``success_points`` is in percentage points (e.g. 100% -> 80% is 20.0) and ``success_relative``
    the drop as a fraction of the success before (0.2 there); the same for the return, relative
    to ``|return before|``. Positive numbers mean the policy got worse. Relative values are None
    when the value before is 0.
    """
    s_before, s_after = 100 * before["success_rate"], 100 * after["success_rate"]
    r_before, r_after = before["return_mean"], after["return_mean"]
    s_drop, r_drop = s_before - s_after, r_before - r_after
    return {
        "task": before["task"],
        "success_before_pct": s_before,
        "success_after_pct": s_after,
        "success_points": s_drop,
        "success_relative": s_drop / s_before if s_before else None,
        "return_before": r_before,
        "return_after": r_after,
        "return_drop": r_drop,
        "return_relative": r_drop / abs(r_before) if r_before else None,
    }
