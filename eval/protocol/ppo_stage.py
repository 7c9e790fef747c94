"""The PPO + fine-tuning baseline inside the protocol (Pendulum -> CartPole)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from eval.protocol.ppo import load_ppo, padded_sizes, train_ppo
from eval.protocol.training import torch_threads


def run_ppo(run, method) -> dict[str, Any]:
    cfg, pair = run.cfg, (run.source, run.target)
    dims = padded_sizes(pair)

    def source(work: Path) -> dict[str, Any]:
        import time

        start = time.perf_counter()
        with torch_threads(1):
            train_ppo(run.source, pair, cfg.ppo_steps, run.seed, work / "ppo_source.zip")
        return {
            "model": str(work / "ppo_source.zip"),
            "train_s": time.perf_counter() - start,
            "env_steps": cfg.ppo_steps,
        }

    def finetune(work: Path) -> dict[str, Any]:
        import time

        start = time.perf_counter()
        with torch_threads(1):
            train_ppo(
                run.target, pair, cfg.ppo_steps, run.seed, work / "ppo_target.zip", init=Path(src["model"])
            )
        return {
            "model": str(work / "ppo_target.zip"),
            "train_s": time.perf_counter() - start,
            "env_steps": cfg.ppo_steps,
        }

    src = run.stage("train/ppo", source)
    before = run.evaluate("ppo-source", load_ppo(Path(src["model"]), *dims), run.source)
    tuned = run.stage("adapt/ppo_finetune", finetune)
    policy = load_ppo(Path(tuned["model"]), *dims)
    return {
        "source_train_s": src["train_s"],
        "adapt": {"train_s": tuned["train_s"], "env_steps": cfg.ppo_steps},
        "source_before": before,
        "target_after": run.evaluate("ppo_finetune", policy, run.target),
        "source_after": run.evaluate("ppo_finetune", policy, run.source),
    }
