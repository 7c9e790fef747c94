"""Kill campaign for issue 7: repadapt-train SIGKILLed at many random moments, resumed each time.

    .venv/bin/python benchmarks/faults.py [--kills=15] [--seed=0] [--steps=1500] [--save_freq=10]

Records small Pendulum and CartPole datasets, trains a source policy, then runs the adaptation
(Algorithm 2, λ = 0.5, so review draws, noise copies and the sampler all matter) once without
interruption and once SIGKILLed ``--kills`` times, each kill a seeded random delay after the run
has written its first checkpoint (so kills land in steps and in checkpoint writes alike) and
each restart the user's ``--resume=true --config_path=OUT/checkpoints/last/...`` command. After
each kill it records whether the kill landed inside a checkpoint write (a ``.partial-PID`` or
``.last.tmp-PID`` left by the killed process) and whether ``last`` names a complete checkpoint;
at the end, whether the weights and optimizer state equal the uninterrupted run's bit for bit.
Prints one JSON summary.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from safetensors.torch import load_file

BIN = Path(sys.executable).parent
COMMON = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--wandb.enable=false",
    "--env_eval_freq=0",
    "--num_workers=0",
    "--log_freq=0",
]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def last_step(out: Path) -> int:
    try:
        return int(os.readlink(out / "checkpoints" / "last"))
    except (FileNotFoundError, ValueError):
        return 0


def complete(checkpoint: Path) -> bool:
    try:
        step = json.loads((checkpoint / "training_state" / "training_step.json").read_text())["step"]
        load_file(checkpoint / "pretrained_model" / "model.safetensors")
        load_file(checkpoint / "training_state" / "optimizer_state.safetensors")
    except (OSError, ValueError, KeyError):
        return False
    return step == int(checkpoint.resolve().name)


def same(a: Path, b: Path) -> bool:
    for part in ("pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors"):
        x, y = load_file(a / "checkpoints/last" / part), load_file(b / "checkpoints/last" / part)
        if x.keys() != y.keys() or not all(torch.equal(x[k], y[k]) for k in x):
            return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--kills", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--save_freq", type=int, default=10)
    args = parser.parse_args()

    from dataset_tools.merge import merge_datasets
    from dataset_tools.record import record_dataset

    work = Path(tempfile.mkdtemp(prefix="repadapt-faults-"))
    pendulum = record_dataset("pendulum", 2, "local/pendulum", work / "pendulum", seed=0, progress=False).root
    cartpole = record_dataset(
        "cartpole", 1, "local/cartpole", work / "cartpole", seed=50, progress=False
    ).root
    merged = merge_datasets(
        ["local/pendulum", "local/cartpole"],
        [pendulum, cartpole],
        "local/merged",
        work / "merged",
        progress=False,
    )
    exe = str(BIN / "repadapt-train")

    def train(flags: list[str]) -> None:
        subprocess.run([exe, *COMMON, *flags], check=True, capture_output=True, env=ENV)

    train(
        [
            "--policy.type=repadapt",
            "--dataset.repo_id=local/pendulum",
            f"--dataset.root={pendulum}",
            f"--output_dir={work / 'source'}",
            "--steps=50",
            "--batch_size=32",
        ]
    )
    flags = [
        f"--policy.path={work / 'source/checkpoints/last/pretrained_model'}",
        "--policy.review_prob=0.5",
        "--dataset.repo_id=local/merged",
        f"--dataset.root={merged}",
        f"--steps={args.steps}",
        "--batch_size=16",
        f"--save_freq={args.save_freq}",
        f"--seed={args.seed}",
    ]
    train([*flags, f"--output_dir={work / 'whole'}"])

    out, rng = work / "killed", random.Random(args.seed)
    resume = ["--resume=true", f"--config_path={out}/checkpoints/last/pretrained_model/train_config.json"]
    kills: list[dict] = []
    while len(kills) < args.kills:
        start = last_step(out)
        proc = subprocess.Popen(
            [exe, *COMMON, *(resume if start else [*flags, f"--output_dir={out}"])],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=ENV,
        )
        while last_step(out) <= start and proc.poll() is None:
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.4))
        if proc.poll() is not None:
            break  # finished before this kill: the campaign asked for more kills than the run has room
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        left = [p.name for p in (out / "checkpoints").iterdir() if p.name.endswith(f"-{proc.pid}")]
        kills.append(
            {
                "resumed_from": start,
                "last_after_kill": last_step(out),
                "in_checkpoint_write": bool(left),
                "last_complete": complete(out / "checkpoints" / "last"),
            }
        )
    final = subprocess.run([exe, *COMMON, *resume], capture_output=True, text=True, env=ENV)
    leftovers = [p.name for p in (out / "checkpoints").iterdir() if p.name.startswith(".")]
    print(
        json.dumps(
            {
                "kills": len(kills),
                "kills_in_checkpoint_write": sum(k["in_checkpoint_write"] for k in kills),
                "last_complete_after_every_kill": all(k["last_complete"] for k in kills),
                "final_exit": final.returncode,
                "final_step": last_step(out),
                "bit_exact_weights_and_optimizer": same(work / "whole", out),
                "leftovers": leftovers,
                "per_kill": kills,
                "work": str(work),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
