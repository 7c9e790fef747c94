"""Shared test set-up: the DAPG experts from ../shared/experts, off-screen rendering, small datasets."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXPERT_DIR = Path(os.environ.get("REPADAPT_EXPERT_DIR", REPO.parent / "shared" / "experts"))
os.environ["REPADAPT_EXPERT_DIR"] = str(EXPERT_DIR)
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """Record (once per session) small real datasets: ``recorded("pendulum", 3)`` -> root."""
    from dataset_tools.record import record_dataset

    cache: dict[tuple[str, int, int], Path] = {}
    base = tmp_path_factory.mktemp("recorded")

    def get(task: str, episodes: int = 2, seed: int = 0) -> Path:
        key = (task, episodes, seed)
        if key not in cache:
            root = base / f"{task}-{episodes}-{seed}"
            record_dataset(task, episodes, f"local/{task}", root, seed=seed, progress=False)
            cache[key] = root
        return cache[key]

    return get


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small networks on a shared 2-core machine: one thread is faster and far steadier under load."""
    from eval.protocol.training import torch_threads

    with torch_threads(1):
        yield
