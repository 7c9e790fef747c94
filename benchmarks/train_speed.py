"""Training speed at batch 256, side by side in one run: lerobot-train and repadapt-train with the
repadapt policy, and lerobot-train with a small ACT on the same data.

    .venv/bin/python benchmarks/train_speed.py [--episodes=30] [--short=20] [--long=120]

Each trainer runs twice as a fresh subprocess (``--short`` and ``--long`` steps); the difference
of the two wall times over the difference of steps is the time per optimizer step, without
start-up. Every run is pinned to one thread (OMP_NUM_THREADS=1), which is fastest for all three
on this shared 2-core machine. Peak memory is the child's maximum resident set size.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
COMMON = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--wandb.enable=false",
    "--env_eval_freq=0",
    "--num_workers=0",
    "--batch_size=256",
    "--log_freq=1000000",
    "--save_checkpoint=false",
]


def run(cmd: list[str], out: Path) -> tuple[float, float]:
    """Wall seconds and peak resident memory (MiB, from GNU time) of one training subprocess."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    proc = subprocess.run(
        ["/usr/bin/time", "-f", "PEAK_RSS_KB %M", *cmd, f"--output_dir={out}"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed:\n{proc.stderr[-2000:]}")
    peak_kb = int(proc.stderr.rsplit("PEAK_RSS_KB", 1)[1].split()[0])
    return wall, peak_kb / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--short", type=int, default=20)
    parser.add_argument("--long", type=int, default=120)
    args = parser.parse_args()
    from dataset_tools.merge import merge_datasets
    from dataset_tools.record import record_dataset
    from eval.protocol.act import SMALL_ACT

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        pend = record_dataset("pendulum", args.episodes, "local/p", tmp / "p", progress=False).root
        cart = record_dataset("cartpole", 2, "local/c", tmp / "c", progress=False).root
        env_state = tmp / "pe"  # the same pendulum frames with observation.environment_state, for ACT
        merge_datasets(
            ["local/p", "local/c"],
            [pend, cart],
            "local/pe",
            env_state,
            progress=False,
            environment_state=True,
            min_action_dim=2,
        )
        trainers = {
            "lerobot-train, repadapt": [
                str(BIN / "lerobot-train"),
                "--policy.type=repadapt",
                "--dataset.repo_id=local/p",
                f"--dataset.root={pend}",
            ],
            "repadapt-train, repadapt": [
                str(BIN / "repadapt-train"),
                "--policy.type=repadapt",
                "--dataset.repo_id=local/p",
                f"--dataset.root={pend}",
            ],
            "lerobot-train, small ACT": [
                str(BIN / "lerobot-train"),
                *SMALL_ACT,
                "--dataset.repo_id=local/pe",
                f"--dataset.root={env_state}",
                f"--dataset.episodes={list(range(args.episodes))}",
            ],
        }
        for name, cmd in trainers.items():
            walls = {}
            peak = 0.0
            for steps in (args.short, args.long):
                wall, peak = run(
                    [*cmd, *COMMON, f"--steps={steps}"], tmp / f"{name}-{steps}".replace(" ", "")
                )
                walls[steps] = wall
            per_step = (walls[args.long] - walls[args.short]) / (args.long - args.short)
            rows.append(
                {
                    "trainer": name,
                    "steps_per_s": 1 / per_step,
                    "samples_per_s": 256 / per_step,
                    "startup_s": walls[args.short] - args.short * per_step,
                    "peak_rss_mib": peak,
                }
            )
            print(rows[-1], flush=True)
    base = rows[0]["steps_per_s"]
    print("\n| trainer | steps/s | samples/s | vs lerobot-train (repadapt) | start-up s | peak RSS MiB |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['trainer']} | {r['steps_per_s']:.1f} | {r['samples_per_s']:.0f} | "
            f"{r['steps_per_s'] / base:.1f}× | {r['startup_s']:.1f} | {r['peak_rss_mib']:.0f} |"
        )
    out = Path(__file__).parent / "results" / "train_speed.json"
    out.write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
