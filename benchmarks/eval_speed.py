"""Raw simulator step rate against repadapt-eval (expert and repadapt policy), in one run.

    .venv/bin/python benchmarks/eval_speed.py [--tasks=pendulum,window-open,door] [--batch_sizes=1,8]

For every task, without rendering:
* raw (zero actions): the registry env stepped with zero actions in one process, as issue 4
  first measured it. A still robot is cheap to simulate: Meta-World's arm touching the window
  costs more per step than an arm at rest.
* raw (replay): the registry env replaying, open loop, the actions the policy took in three
  episodes (seeds 1000-1002): the same trajectories, so the same physics, with no policy.
* policy loop: one env, ``policy.act`` then ``env.step`` in a plain loop (those three episodes);
* eval: evaluate's batched rollout (``BatchedEpisodes`` + ``run_vector_episodes``) at each batch
  size, worker start-up timed apart, for the expert, the repadapt policy (numpy inference, in
  the workers) and the same checkpoint through LeRobot's processors and ``select_action`` (the
  main process acting every step, as before issue 4's speed-up).

"Per core" is measured in CPU time: steps per CPU-second of every process of the evaluator
(the main process, ``time.process_time``, plus each worker's ``/proc/PID/schedstat``), over the
raw env's steps per CPU-second; a process waiting on a pipe uses no core. On a shared machine
each eval run is paired with a replay run just before it and the ratio is the median over the
pairs. Also given: the wall rate over the allocated cores (min(workers + 1, cores), 1
in-process) against the replay's wall rate, which other load on the machine lowers.
``Rerun µs/step`` is what Rerun logging adds to a recorded step of the repadapt policy (the
real recorder against a no-op one). Prints a Markdown table and writes
benchmarks/results/eval_speed.json.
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
EVAL_SECONDS = 0.8  # each timed evaluation run lasts about this long (whole batches)
REPEATS = 3  # the machine may be shared: every rate is the best of REPEATS runs
PAIRS = 5  # replay + eval pairs per row; the ratios are their medians


def worker_cpu_seconds(pids: list[int]) -> float:
    """CPU seconds the processes ``pids`` have run (``/proc/PID/schedstat``, nanoseconds)."""
    total = 0
    for pid in pids:
        with open(f"/proc/{pid}/schedstat") as f:
            total += int(f.read().split()[0])
    return total / 1e9


class Timed:
    """Wall and CPU seconds (this process plus ``pids``) of a ``with`` block."""

    def __init__(self, pids: list[int] = ()):
        self.pids = list(pids)

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time() + worker_cpu_seconds(self.pids)
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.wall
        self.cpu = time.process_time() + worker_cpu_seconds(self.pids) - self.cpu


def best_rates(run, repeats: int = REPEATS) -> tuple[float, float]:
    """(best steps per wall second, best steps per CPU second) over ``repeats`` runs of ``run()``
    -> (steps, wall s, CPU s)."""
    runs = [run() for _ in range(repeats)]
    return max(n / wall for n, wall, _ in runs), max(n / cpu for n, _, cpu in runs)


def raw_rate(name: str, seconds: float = RAW_SECONDS) -> tuple[float, float]:
    """Steps per wall and per CPU second of the registry env with zero actions (no resets timed)."""
    from dataset_tools.tasks import get_task

    task = get_task(name)
    env = task.make_env()
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    env.reset(seed=0)

    def run() -> tuple[int, float, float]:
        steps, wall, cpu = 0, 0.0, 0.0
        while wall < seconds:
            with Timed() as t:
                ended = False
                for _ in range(50):
                    _, _, terminated, truncated, _ = env.step(action)
                    steps += 1
                    if terminated or truncated:
                        ended = True
                        break
            wall, cpu = wall + t.wall, cpu + t.cpu
            if ended:
                env.reset()
        return steps, wall, cpu

    rates = best_rates(run)
    env.close()
    return rates


def policy_loop(policy, name: str, seeds=(1000, 1001, 1002)):
    """One env, a plain loop: ``policy.act`` then ``env.step``: (wall rate, CPU rate, a replay).

    The replay is a ``run()`` -> (steps, wall s, CPU s) stepping the env through the same
    episodes with the recorded actions, timing the steps only.
    """
    from dataset_tools.tasks import get_task, run_episode

    task = get_task(name)
    env = task.make_env()
    episodes: dict[int, list[np.ndarray]] = {}

    def run() -> tuple[int, float, float]:
        steps = 0
        with Timed() as t:
            for seed in seeds:
                rows, _ = run_episode(env, lambda obs: policy.act(obs[None], name)[0], seed)
                episodes[seed] = [row["action"] for row in rows]
                steps += len(rows)
        return steps, t.wall, t.cpu

    rates = best_rates(run)
    replay_env = task.make_env()

    def replay() -> tuple[int, float, float]:
        steps, wall, cpu = 0, 0.0, 0.0
        for seed, actions in episodes.items():
            replay_env.reset(seed=seed)
            with Timed() as t:
                for action in actions:
                    replay_env.step(action)
            steps, wall, cpu = steps + len(actions), wall + t.wall, cpu + t.cpu
        return steps, wall, cpu

    env.close()
    return (*rates, replay)


def eval_rate(policy, name: str, batch_size: int, replay) -> dict:
    """evaluate's batched rollout, each run paired with a ``replay()`` run just before it.

    Rates are the best runs'; the ratios to the replay are the medians over the pairs.
    """
    from dataset_tools.tasks import get_task
    from eval.env_groups import BatchedEpisodes
    from eval.vector_rollout import run_vector_episodes

    task = get_task(name)
    start = time.perf_counter()
    envs = BatchedEpisodes(name, batch_size)
    env_start = time.perf_counter() - start
    pids = [p.pid for p in getattr(envs.vec, "processes", [])]
    allocated = 1 if envs.workers == 0 else min(envs.workers + 1, os.cpu_count() or 1)
    next_seed = iter(range(1000, 10**6))

    def run(batches: int) -> tuple[int, float, float]:
        seeds = [next(next_seed) for _ in range(batches * batch_size)]
        with Timed(pids) as t:
            results = run_vector_episodes(envs, policy, name, seeds, task.episode_length)
        return sum(r.length for r in results), t.wall, t.cpu

    try:
        _, wall, _ = run(1)  # warm-up, and the time of one batch
        batches = max(1, round(EVAL_SECONDS / wall))
        pairs = [(replay(), run(batches)) for _ in range(PAIRS)]
    finally:
        envs.close()
    runs = [ev for _, ev in pairs]
    cpu_ratios = [(n / c) / (rn / rc) for (rn, _, rc), (n, _, c) in pairs]
    wall_ratios = [(n / w / allocated) / (rn / rw) for (rn, rw, _), (n, w, _) in pairs]
    return {
        "eval_steps_per_s": max(n / w for n, w, _ in runs),
        "eval_steps_per_cpu_s": max(n / c for n, _, c in runs),
        "cores_busy": float(np.median([c / w for _, w, c in runs])),
        "replay_steps_per_cpu_s": max(rn / rc for (rn, _, rc), _ in pairs),
        "per_core_vs_replay": float(np.median(cpu_ratios)),
        "per_core_vs_replay_runs": cpu_ratios,
        "wall_per_allocated_core_vs_replay": float(np.median(wall_ratios)),
        "allocated_cores": allocated,
        "env_start_s": env_start,
        "workers": envs.workers,
        "episodes_per_run": batches * batch_size,
    }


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
    """Microseconds Rerun logging adds per recorded step (one episode, no rendering).

    The real and the no-op recorder alternate, 4 runs each; the best of each (wall time: the
    recorder's own threads and the file merge included) are compared.
    """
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
    times: dict[str, list[float]] = {"null": [], "rerun": []}
    for _ in range(4):
        for label, recorder_class in (("null", _NullRecorder), ("rerun", RolloutRecorder)):
            recorder = recorder_class(workdir / f"{name}.rrd", task, render=False)
            start = time.perf_counter()
            recorder.start_episode(0, 1000, policy.name, list(means or {}) or None)
            result = _record_one(env, task, policy, 1000, recorder, means, False)
            recorder.end_episode(result.to_dict())
            recorder.close()
            times[label].append((time.perf_counter() - start) / result.length)
    env.close()
    return 1e6 * (min(times["rerun"]) - min(times["null"]))


def markdown(rows: list[dict]) -> str:
    head = (
        "| task | policy | batch | workers | raw steps/s (zero actions / replay) | eval steps/s "
        "| cores busy | **eval per core / replay** | eval per core / zero actions "
        "| eval / allocated cores / replay (wall) | policy loop / replay | worker start s "
        "| Rerun µs/step |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        rerun = f"{r['rerun_us_per_step']:.0f}" if r.get("rerun_us_per_step") is not None else ""
        lines.append(
            f"| {r['task']} | {r['policy']} | {r['batch_size']} | {r['workers']} "
            f"| {r['raw_steps_per_cpu_s']:.0f} / {r['replay_steps_per_cpu_s']:.0f} "
            f"| {r['eval_steps_per_s']:.0f} | {r['cores_busy']:.2f} "
            f"| **{100 * r['per_core_vs_replay']:.0f}%** | {100 * r['per_core_vs_raw']:.0f}% "
            f"| {100 * r['wall_per_allocated_core_vs_replay']:.0f}% "
            f"| {100 * r['policy_loop_vs_replay']:.0f}% | {r['env_start_s']:.1f} | {rerun} |"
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
    load_start = [round(x, 1) for x in os.getloadavg()]
    print(f"load average at start: {load_start} on {cores} cores")
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        for name in args.tasks.split(","):
            raw_wall, raw_cpu = raw_rate(name)
            checkpoint = str(repadapt_checkpoint(name, workdir))
            lerobot_path = load_policy(checkpoint)
            lerobot_path.inference = None  # LeRobot's processors and select_action, in this process
            policies = {
                "expert": load_policy(f"expert:{name}"),
                "repadapt": load_policy(checkpoint),
                "repadapt via select_action": lerobot_path,
            }
            rerun_us = rerun_cost_us(policies["repadapt"], name, workdir)
            for label, policy in policies.items():
                loop_wall, loop_cpu, replay = policy_loop(policy, name)
                for batch in batch_sizes:
                    ev = eval_rate(policy, name, batch, replay)
                    row = {
                        "task": name,
                        "policy": label,
                        "batch_size": batch,
                        "raw_steps_per_s": raw_wall,
                        "raw_steps_per_cpu_s": raw_cpu,
                        "policy_loop_steps_per_s": loop_wall,
                        "policy_loop_steps_per_cpu_s": loop_cpu,
                        **ev,
                        "per_core_vs_raw": ev["eval_steps_per_cpu_s"] / raw_cpu,
                        "policy_loop_vs_replay": loop_cpu / ev["replay_steps_per_cpu_s"],
                        "rerun_us_per_step": rerun_us if label == "repadapt" and batch == 1 else None,
                    }
                    rows.append(row)
                    print(
                        f"{name} {label} batch {batch}: {ev['eval_steps_per_s']:.0f} steps/s on "
                        f"{ev['cores_busy']:.2f} cores, per core {row['per_core_vs_replay']:.0%} of the "
                        f"replay, {row['per_core_vs_raw']:.0%} of zero actions (load "
                        f"{os.getloadavg()[0]:.1f})",
                        flush=True,
                    )
    table = markdown(rows)
    load = [round(x, 1) for x in os.getloadavg()]
    print(
        f"\n{table}\n\ncores: {cores}, load average {load_start} at start, {load} at the end, "
        f"total {time.perf_counter() - started:.0f} s"
    )
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    record = {"cores": cores, "load_average_start": load_start, "load_average_end": load, "rows": rows}
    out.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
