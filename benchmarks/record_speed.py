"""Raw simulation (expert acting, no writing) against ``record_dataset``, side by side in one run.

    .venv/bin/python benchmarks/record_speed.py --episodes=20 [--tasks=door,window-open]

Reports steps per second of each and their ratio (record time / raw time).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from dataset_tools.record import record_dataset
from dataset_tools.tasks import get_task, run_episode


def raw_rate(name: str, episodes: int) -> tuple[float, int]:
    start, steps = time.perf_counter(), 0  # like record_dataset, the time includes making the env
    task = get_task(name)
    env = task.make_env()
    expert = task.make_expert(env)
    for seed in range(episodes):
        rows, _ = run_episode(env, expert.act, seed)
        steps += len(rows)
    env.close()
    return time.perf_counter() - start, steps


def record_rate(name: str, episodes: int) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = record_dataset(name, episodes, f"local/{name}", Path(tmp) / name, progress=False)
        return time.perf_counter() - start, summary.frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--tasks", default="door,window-open")
    args = parser.parse_args()
    import datasets

    datasets.disable_progress_bars()
    record_rate("pendulum", 1)  # warm-up: imports and first-use costs of LeRobot's writer
    rows = []
    for name in args.tasks.split(","):
        raw_s, raw_steps = raw_rate(name, args.episodes)
        rec_s, rec_steps = record_rate(name, args.episodes)
        rows.append(
            {
                "task": name,
                "episodes": args.episodes,
                "raw_steps_per_s": raw_steps / raw_s,
                "record_steps_per_s": rec_steps / rec_s,
                "ratio": (rec_s / rec_steps) / (raw_s / raw_steps),
            }
        )
    print("| task | episodes | raw steps/s | record steps/s | record cost / raw cost |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['task']} | {r['episodes']} | {r['raw_steps_per_s']:.0f} | {r['record_steps_per_s']:.0f} | "
            f"{r['ratio']:.2f}× |"
        )
    out = Path(__file__).parent / "results" / "record_speed.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
