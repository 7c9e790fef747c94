"""Raw simulator step rate against repadapt-eval (expert and repadapt policy), in one run.

    .venv/bin/python benchmarks/eval_speed.py [--tasks=pendulum,window-open,door] [--batch_sizes=1,8]

For every task: the registry env stepped with zero actions in one process (one core), then
``evaluate`` with the expert and with an (untrained) repadapt checkpoint at each batch size,
without rendering. The evaluation rate is the vectorised rollout's steady state (worker start-up
excluded) divided by the cores it could use, min(batch size + 1, cores) for worker processes and
1 in-process; ``per_core`` is that over the raw rate. ``rerun_us_per_step`` is what Rerun logging
adds to a recorded step of the repadapt policy (the real recorder against a no-op one). Prints a
Markdown table and writes benchmarks/results/eval_speed.json.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("REPADAPT_EXPERT_DIR", str(REPO.parent / "shared" / "experts"))

RAW_SECONDS = 2.0
EPISODES_PER_ENV = {1: 2, 8: 1}  # episodes per sub-env at each batch size


def raw_rate(name: str, seconds: float = RAW_SECONDS) -> float:
    """Steps per second of the registry env with zero actions (resets not counted in the time)."""
    from dataset_tools.tasks import get_task

    task = get_task(name)
    env = task.make_env()
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    env.reset(seed=0)
    steps, busy = 0, 0.0
    while busy < seconds:
        start = time.perf_counter()
        for _ in range(100):
            _, _, terminated, truncated, _ = env.step(action)
            steps += 1
            if terminated or truncated:
                busy += time.perf_counter() - start
                env.reset()
                start = time.perf_counter()
        busy += time.perf_counter() - start
    env.close()
    return steps / busy


def repadapt_checkpoint(name: str, workdir: Path) -> Path:
    """An untrained repadapt policy for ``name`` (one recorded expert episode gives its statistics)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from dataset_tools.record import record_dataset
    from policies.repadapt.configuration_repadapt import RepAdaptConfig

    root = workdir / f"data-{name}"
    record_dataset(name, 1, f"local/{name}", root, seed=0, progress=False)
    meta = LeRobotDatasetMetadata(f"local/{name}", root=root)
    config = RepAdaptConfig(device="cpu", push_to_hub=False)
    policy = make_policy(config, ds_meta=meta)
    out = workdir / f"ckpt-{name}" / "pretrained_model"
    policy.save_pretrained(out)
    for processor in make_pre_post_processors(config, dataset_stats=meta.stats):
        processor.save_pretrained(out)
    return out


def eval_rate(policy, name: str, batch_size: int) -> tuple[float, float]:
    """(steady-state steps/s, worker start-up s) of ``evaluate`` at this batch size."""
    from eval.evaluate import evaluate

    episodes = batch_size * EPISODES_PER_ENV.get(batch_size, 1)
    metrics = evaluate(policy, name, num_episodes=episodes, seed=1000, batch_size=batch_size, progress=False)
    return metrics["steps_per_s"], metrics["timing"]["env_start_s"]


class _NullRecorder:
    def __init__(self, *args, **kwargs):
        pass

    def start_episode(self, *args, **kwargs):
        pass

    def log_step(self, *args, **kwargs):
        pass

    def end_episode(self, *args, **kwargs):
        pass

    def close(self):
        pass


def rerun_cost_us(checkpoint: Path, name: str, workdir: Path) -> float | None:
    """Microseconds Rerun logging adds per recorded step (one episode, no rendering)."""
    try:
        from eval.rerun_log import RolloutRecorder
    except ImportError:
        return None
    from dataset_tools.tasks import get_task
    from eval.policy_loading import load_policy
    from eval.recorded_rollout import _record_one, task_mean_embeddings
    from eval.simulators import make_task_env

    task = get_task(name)
    policy = load_policy(str(checkpoint))
    means = task_mean_embeddings(policy, name)
    env = make_task_env(name)
    per_step = {}
    for label, recorder_class in (("null", _NullRecorder), ("rerun", RolloutRecorder)):
        recorder = recorder_class(workdir / f"{name}.rrd", task, render=False)
        start = time.perf_counter()
        recorder.start_episode(0, 1000, policy.name, list(means or {}) or None)
        result = _record_one(env, task, policy, 1000, recorder, means, False)
        recorder.end_episode(result.to_dict())
        recorder.close()
        per_step[label] = (time.perf_counter() - start) / result.length
    env.close()
    return 1e6 * (per_step["rerun"] - per_step["null"])


def markdown(rows: list[dict]) -> str:
    head = (
        "| task | raw steps/s (1 core) | policy | batch | eval steps/s | cores | per core vs raw "
        "| worker start s | Rerun µs/step |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        rerun = f"{r['rerun_us_per_step']:.0f}" if r.get("rerun_us_per_step") is not None else ""
        lines.append(
            f"| {r['task']} | {r['raw_steps_per_s']:.0f} | {r['policy']} | {r['batch_size']} "
            f"| {r['eval_steps_per_s']:.0f} | {r['cores']} | {100 * r['per_core']:.0f}% "
            f"| {r['env_start_s']:.1f} | {rerun} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="pendulum,window-open,door")
    parser.add_argument("--batch_sizes", default="1,8")
    parser.add_argument("--output", default=str(REPO / "benchmarks" / "results" / "eval_speed.json"))
    args = parser.parse_args()
    import datasets

    datasets.disable_progress_bars()
    cores = os.cpu_count() or 1
    batch_sizes = [int(b) for b in args.batch_sizes.split(",")]
    rows: list[dict] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        for name in args.tasks.split(","):
            raw = raw_rate(name)
            checkpoint = repadapt_checkpoint(name, workdir)
            rerun_us = rerun_cost_us(checkpoint, name, workdir)
            for label, policy in (("expert", f"expert:{name}"), ("repadapt", str(checkpoint))):
                for batch in batch_sizes:
                    rate, env_start = eval_rate(policy, name, batch)
                    used = 1 if batch == 1 else min(batch + 1, cores)
                    rows.append(
                        {
                            "task": name,
                            "raw_steps_per_s": raw,
                            "policy": label,
                            "batch_size": batch,
                            "eval_steps_per_s": rate,
                            "cores": used,
                            "per_core": rate / used / raw,
                            "env_start_s": env_start,
                            "rerun_us_per_step": rerun_us if label == "repadapt" and batch == 1 else None,
                        }
                    )
                    share = rate / used / raw
                    print(f"{name} {label} batch {batch}: {rate:.0f} steps/s ({share:.0%} of raw per core)")
    table = markdown(rows)
    print(f"\n{table}\n\ncores: {cores}, total {time.perf_counter() - started:.0f} s")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cores": cores, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
