"""Raw simulator step rate against repadapt-eval (expert and repadapt policy), in one run.

    .venv/bin/python benchmarks/eval_speed.py [--tasks=pendulum,window-open,door] [--batch_sizes=1,8]

For every task, without rendering:
* raw: the registry env stepped with zero actions in one process (one core);
* policy loop: one env, ``policy.act`` then ``env.step`` in a plain loop (the expert's and an
  untrained repadapt checkpoint's own compute, and the physics of the states they reach);
* eval: evaluate's batched rollout (``BatchedEpisodes`` + ``run_vector_episodes``) at each batch
  size, worker start-up timed apart. Its rate is divided by the cores it could use
  (min(workers + 1, cores) with worker processes, 1 in-process) and compared with both.
Each rate is the best of a few runs (the machine may be shared). ``Rerun µs/step`` is what
Rerun logging adds to a recorded step of the repadapt policy (the real recorder against a no-op
one). Prints a Markdown table and writes benchmarks/results/eval_speed.json.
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

RAW_SECONDS = 1.0
REPEATS = 3  # the machine may be shared: every rate is the best of REPEATS runs


def best_rate(run, repeats: int = REPEATS) -> float:
    """The highest of ``repeats`` rates, each ``run()`` -> (steps, seconds)."""
    return max(steps / seconds for steps, seconds in (run() for _ in range(repeats)))


def raw_rate(name: str, seconds: float = RAW_SECONDS) -> float:
    """Steps per second of the registry env with zero actions (resets not counted in the time)."""
    from dataset_tools.tasks import get_task

    task = get_task(name)
    env = task.make_env()
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    env.reset(seed=0)

    def run() -> tuple[int, float]:
        steps, busy = 0, 0.0
        while busy < seconds:
            start = time.perf_counter()
            for _ in range(50):
                _, _, terminated, truncated, _ = env.step(action)
                steps += 1
                if terminated or truncated:
                    busy += time.perf_counter() - start
                    env.reset()
                    start = time.perf_counter()
            busy += time.perf_counter() - start
        return steps, busy

    rate = best_rate(run)
    env.close()
    return rate


def policy_loop_rate(policy, name: str) -> float:
    """One env, a plain loop: ``policy.act`` then ``env.step`` (the floor for any evaluator)."""
    from dataset_tools.tasks import get_task, run_episode

    task = get_task(name)
    env = task.make_env()

    def run() -> tuple[int, float]:
        start = time.perf_counter()
        rows, _ = run_episode(env, lambda obs: policy.act(obs[None], name)[0], 1000)
        return len(rows), time.perf_counter() - start

    rate = best_rate(run)
    env.close()
    return rate


def eval_rate(policy, name: str, batch_size: int) -> tuple[float, float, int]:
    """(steps/s, worker start-up s, workers) of evaluate's batched rollout at this batch size."""
    from dataset_tools.tasks import get_task
    from eval.env_groups import BatchedEpisodes
    from eval.vector_rollout import run_vector_episodes

    task = get_task(name)
    start = time.perf_counter()
    envs = BatchedEpisodes(name, batch_size)
    env_start = time.perf_counter() - start
    seeds = list(range(1000, 1000 + batch_size))

    def run() -> tuple[int, float]:
        start = time.perf_counter()
        results = run_vector_episodes(envs, policy, name, seeds, task.episode_length)
        return sum(r.length for r in results), time.perf_counter() - start

    try:
        return best_rate(run, 2 if batch_size > 1 else REPEATS), env_start, envs.workers
    finally:
        envs.close()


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


def rerun_cost_us(policy, name: str, workdir: Path) -> float | None:
    """Microseconds Rerun logging adds per recorded step (one episode, no rendering, best of 2)."""
    try:
        from eval.rerun_log import RolloutRecorder
    except ImportError:
        return None
    from dataset_tools.tasks import get_task
    from eval.recorded_rollout import _record_one, task_mean_embeddings
    from eval.simulators import make_task_env

    task = get_task(name)
    means = task_mean_embeddings(policy, name)
    env = make_task_env(name)
    seconds_per_step = {}
    for label, recorder_class in (("null", _NullRecorder), ("rerun", RolloutRecorder)):
        times = []
        for _ in range(2):
            recorder = recorder_class(workdir / f"{name}.rrd", task, render=False)
            start = time.perf_counter()
            recorder.start_episode(0, 1000, policy.name, list(means or {}) or None)
            result = _record_one(env, task, policy, 1000, recorder, means, False)
            recorder.end_episode(result.to_dict())
            recorder.close()
            times.append((time.perf_counter() - start) / result.length)
        seconds_per_step[label] = min(times)
    env.close()
    return 1e6 * (seconds_per_step["rerun"] - seconds_per_step["null"])


def markdown(rows: list[dict]) -> str:
    head = (
        "| task | raw steps/s | policy | policy loop steps/s | batch | eval steps/s | cores "
        "| eval per core / raw | eval per core / policy loop | worker start s | Rerun µs/step |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        rerun = f"{r['rerun_us_per_step']:.0f}" if r.get("rerun_us_per_step") is not None else ""
        lines.append(
            f"| {r['task']} | {r['raw_steps_per_s']:.0f} | {r['policy']} "
            f"| {r['policy_loop_steps_per_s']:.0f} "
            f"| {r['batch_size']} | {r['eval_steps_per_s']:.0f} | {r['cores']} "
            f"| {100 * r['per_core_vs_raw']:.0f}% | {100 * r['per_core_vs_policy_loop']:.0f}% "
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
    import torch

    from eval.policy_loading import load_policy

    datasets.disable_progress_bars()
    torch.set_num_threads(1)  # as evaluate() does
    cores = os.cpu_count() or 1
    batch_sizes = [int(b) for b in args.batch_sizes.split(",")]
    rows: list[dict] = []
    started = time.perf_counter()
    print(f"load average at start: {[round(x, 1) for x in os.getloadavg()]} on {cores} cores")
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        for name in args.tasks.split(","):
            raw = raw_rate(name)
            policies = {
                "expert": load_policy(f"expert:{name}"),
                "repadapt": load_policy(str(repadapt_checkpoint(name, workdir))),
            }
            rerun_us = rerun_cost_us(policies["repadapt"], name, workdir)
            for label, policy in policies.items():
                loop = policy_loop_rate(policy, name)
                for batch in batch_sizes:
                    rate, env_start, workers = eval_rate(policy, name, batch)
                    used = 1 if workers == 0 else min(workers + 1, cores)
                    row = {
                        "task": name,
                        "raw_steps_per_s": raw,
                        "policy": label,
                        "policy_loop_steps_per_s": loop,
                        "batch_size": batch,
                        "workers": workers,
                        "eval_steps_per_s": rate,
                        "cores": used,
                        "per_core_vs_raw": rate / used / raw,
                        "per_core_vs_policy_loop": rate / used / loop,
                        "env_start_s": env_start,
                        "rerun_us_per_step": rerun_us if label == "repadapt" and batch == 1 else None,
                    }
                    rows.append(row)
                    print(
                        f"{name} {label} batch {batch}: {rate:.0f} steps/s, per core "
                        f"{row['per_core_vs_raw']:.0%} of raw, "
                        f"{row['per_core_vs_policy_loop']:.0%} of the loop"
                    )
    table = markdown(rows)
    load = [round(x, 1) for x in os.getloadavg()]
    print(f"\n{table}\n\ncores: {cores}, load average {load}, total {time.perf_counter() - started:.0f} s")
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cores": cores, "load_average": load, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
