"""Training runs of the protocol, through the same command lines a user types.

``repadapt-train`` (the in-memory trainer with lerobot-train's flags and checkpoints) runs in
this process; ``lerobot-train`` (for LeRobot's ACT) runs as a subprocess, exactly as a user
would run it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

COMMON_FLAGS = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--wandb.enable=false",
    "--env_eval_freq=0",
    "--num_workers=0",
]


@contextlib.contextmanager
def _argv(argv: list[str]):
    saved = sys.argv
    sys.argv = argv
    try:
        yield
    finally:
        sys.argv = saved


@contextlib.contextmanager
def torch_threads(n: int):
    """Small networks train fastest on one thread; more threads on 2 shared cores slowed a step 7x."""
    import torch

    saved = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(saved)


def repadapt_train(flags: list[str]) -> tuple[Path, float]:
    """Run ``repadapt-train FLAGS`` in this process; return (last pretrained_model dir, seconds)."""
    from policies.repadapt import train_fast

    start = time.perf_counter()
    logging.getLogger().setLevel(logging.WARNING)
    with _argv(["repadapt-train", *COMMON_FLAGS, *flags]), torch_threads(1):
        path = train_fast._train_cli()
    return Path(path), time.perf_counter() - start


def lerobot_train(flags: list[str], log_file: Path) -> tuple[Path, float]:
    """Run the real ``lerobot-train FLAGS`` as a subprocess; return (pretrained_model dir, seconds)."""
    exe = Path(sys.executable).parent / "lerobot-train"
    start = time.perf_counter()
    with log_file.open("w") as log:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # see torch_threads
        result = subprocess.run(
            [str(exe), *COMMON_FLAGS, *flags], stdout=log, stderr=subprocess.STDOUT, env=env
        )
    if result.returncode != 0:
        raise RuntimeError(f"lerobot-train failed (exit {result.returncode}); see {log_file}")
    output_dir = next(f.split("=", 1)[1] for f in flags if f.startswith("--output_dir="))
    return Path(output_dir) / "checkpoints" / "last" / "pretrained_model", time.perf_counter() - start


def checkpoints(output_dir: Path) -> list[tuple[int, Path]]:
    """(step, pretrained_model dir) of every checkpoint a training run saved, in step order."""
    found = []
    for path in (Path(output_dir) / "checkpoints").iterdir():
        if path.name.isdigit():
            found.append((int(path.name), path / "pretrained_model"))
    return sorted(found)
