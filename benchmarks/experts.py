"""Each registry expert over seeded episodes: success rate and return mean ± std.

    .venv/bin/python benchmarks/experts.py --episodes=100 --seed=10000 [--tasks=pendulum,door] [--noise=0]

Prints a Markdown table (for benchmarks/RESULTS.md) and writes benchmarks/results/experts.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from datetime import date
from pathlib import Path

import numpy as np

from dataset_tools.tasks import TASKS, get_task, run_episode


def measure(name: str, episodes: int, seed: int, noise: float) -> dict:
    task = get_task(name)
    env = task.make_env()
    expert = task.make_expert(env, noise_std=noise, seed=seed)
    returns, successes = [], []
    start = time.perf_counter()
    for s in range(seed, seed + episodes):
        expert.reset()
        rows, success = run_episode(env, expert.act, s)
        returns.append(sum(r["reward"] for r in rows))
        successes.append(success)
    env.close()
    return {
        "task": name,
        "episodes": episodes,
        "seeds": [seed, seed + episodes - 1],
        "noise": noise,
        "success_rate": float(np.mean(successes)),
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "wall_s": time.perf_counter() - start,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--noise", type=float, default=0.0)
    parser.add_argument("--tasks", default=",".join(TASKS))
    args = parser.parse_args()
    rows = [measure(n, args.episodes, args.seed, args.noise) for n in args.tasks.split(",")]
    out = Path(__file__).parent / "results" / "experts.json"
    out.parent.mkdir(exist_ok=True)
    meta = {"date": str(date.today()), "machine": platform.platform(), "processor": platform.processor()}
    out.write_text(json.dumps({"meta": meta, "args": vars(args), "rows": rows}, indent=2))
    print("| task | episodes (seeds) | expert noise | success | return mean ± std | wall s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['task']} | {r['episodes']} ({r['seeds'][0]}–{r['seeds'][1]}) | {r['noise']} | "
            f"{100 * r['success_rate']:.0f}% | {r['return_mean']:.1f} ± {r['return_std']:.1f} | "
            f"{r['wall_s']:.1f} |"
        )


if __name__ == "__main__":
    main()
