"""``evaluate``: a policy on a registry task, over seeded episodes, to a metrics dict (and file).

Seeds run consecutively from ``seed``, skipping every seed the policy's demonstrations were
recorded with (a repadapt policy's ``config.tasks[...].seeds``, plus ``dataset_root``'s
``meta/repadapt_tasks.json`` and ``demo_seeds`` when given). The first ``rerun_episodes``
episodes run in-process and are logged to Rerun; the rest run ``batch_size`` at a time in a
vector env (``AsyncVectorEnv`` workers, at most one per core, when ``batch_size > 1``).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dataset_tools.tasks import Task, get_task
from eval.env_groups import BatchedEpisodes
from eval.errors import EvalInputError
from eval.metrics import EpisodeResult, check_writable, summarize, versions, write_json_atomic
from eval.policy_loading import EvalPolicy, load_policy
from eval.recorded_rollout import run_recorded_episodes
from eval.seeds import SeedPlan, plan_seeds
from eval.vector_rollout import run_vector_episodes


def resolve_task(name: str) -> Task:
    try:
        return get_task(name)
    except ValueError as err:
        raise EvalInputError(f"--task={name}: {err}") from None


def demo_seed_plan(
    policy: EvalPolicy,
    task: Task,
    num_episodes: int,
    seed: int,
    dataset_root: str | Path | None,
    demo_seeds: Iterable[int],
) -> SeedPlan:
    """Evaluation seeds that avoid the policy's, the dataset's and the given demonstration seeds."""
    known: set[int] = set(policy.demo_seeds(task.name))
    sources = ["policy config"] if known else []
    if dataset_root is not None:
        from policies.repadapt.task_spec import read_task_specs

        try:
            specs = read_task_specs(dataset_root)
        except (FileNotFoundError, ValueError) as err:
            raise EvalInputError(f"--dataset_root={dataset_root}: {err}") from None
        if task.name in specs:
            known |= set(specs[task.name].seeds)
            sources.append(f"dataset {dataset_root}")
    given = {int(s) for s in demo_seeds}
    if given:
        known |= given
        sources.append("--demo_seeds")
    return plan_seeds(seed, num_episodes, known, sources)


@contextlib.contextmanager
def single_torch_thread() -> Iterator[None]:
    """Small per-step policy batches run fastest on one thread; restore the count afterwards."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _check_args(num_episodes: int, batch_size: int, rerun_path, rerun_episodes: int) -> None:
    if num_episodes < 1:
        raise EvalInputError(f"--num_episodes must be >= 1, got {num_episodes}")
    if batch_size < 1:
        raise EvalInputError(f"--batch_size must be >= 1, got {batch_size}")
    if rerun_episodes < 0:
        raise EvalInputError(f"--rerun_episodes must be >= 0, got {rerun_episodes}")
    if rerun_path is not None:
        check_writable(rerun_path, "--rerun")


def evaluate(
    policy: Any,
    task: str,
    num_episodes: int = 100,
    seed: int = 1000,
    batch_size: int = 10,
    rerun_path: str | Path | None = None,
    rerun_episodes: int = 0,
    render: bool = False,
    progress: bool = True,
    output: str | Path | None = None,
    device: str = "cpu",
    dataset_root: str | Path | None = None,
    demo_seeds: Iterable[int] = (),
    processors: tuple | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Evaluate ``policy`` on ``task``; return the metrics dict (also written to ``output`` if given).

    Args:
        policy: a LeRobot checkpoint dir, ``"expert:<task>"``, a ``PreTrainedPolicy`` (with
            ``processors=(pre, post)``, or those of its ``config.pretrained_path``) or an
            :class:`~eval.policy_loading.EvalPolicy`.
        task: a registry task name.
        rerun_path, rerun_episodes: log the first ``rerun_episodes`` episodes to this ``.rrd``.
        render: camera frames in the Rerun log.
        dataset_root, demo_seeds: more demonstration seeds to keep out of the evaluation.
        workers: at most this many worker processes (default: the number of cores); the
            ``batch_size`` envs are spread over them.

    With ``batch_size > 1`` the episodes run in worker processes started by ``forkserver``: a
    script that calls ``evaluate`` at import time must guard it with ``if __name__ == "__main__"``.

    Raises:
        EvalInputError: bad input (unknown task, unloadable policy, a policy that does not fit
            the task, an unwritable output), before any episode runs.
    """
    started = time.perf_counter()
    task_obj = resolve_task(task)
    _check_args(num_episodes, batch_size, rerun_path, rerun_episodes)
    output_path = check_writable(output, "--output") if output is not None else None
    eval_policy = load_policy(policy, device=device, processors=processors)
    eval_policy.check_task(task_obj)
    plan = demo_seed_plan(eval_policy, task_obj, num_episodes, seed, dataset_root, demo_seeds)
    n_recorded = min(rerun_episodes, num_episodes) if rerun_path is not None else 0

    bar = tqdm(total=num_episodes, desc=f"eval {task_obj.name}", unit="ep", disable=not progress)
    done: list[EpisodeResult] = []

    def advance(results: list[EpisodeResult]) -> None:
        done.extend(results)
        bar.update(len(results))
        bar.set_postfix(success=f"{sum(r.success for r in done)}/{len(done)}")

    timing = {"setup_s": time.perf_counter() - started, "recorded_s": 0.0, "env_start_s": 0.0}
    timing["vector_s"] = 0.0
    recorded: list[EpisodeResult] = []
    batched: list[EpisodeResult] = []
    n_workers = 0
    try:
        with single_torch_thread():
            if n_recorded:
                t0 = time.perf_counter()
                recorded = run_recorded_episodes(
                    task_obj,
                    eval_policy,
                    plan.seeds[:n_recorded],
                    rerun_path,
                    render=render,
                    on_episode=lambda r: advance([r]),
                )
                timing["recorded_s"] = time.perf_counter() - t0
            rest = plan.seeds[n_recorded:]
            if rest:
                t0 = time.perf_counter()
                envs = BatchedEpisodes(task_obj.name, min(batch_size, len(rest)), workers)
                timing["env_start_s"] = time.perf_counter() - t0
                n_workers = envs.workers
                try:
                    t0 = time.perf_counter()
                    batched = run_vector_episodes(
                        envs, eval_policy, task_obj.name, rest, task_obj.episode_length, on_batch=advance
                    )
                    timing["vector_s"] = time.perf_counter() - t0
                finally:
                    envs.close()
    finally:
        bar.close()
    vector_steps = sum(r.length for r in batched)

    metrics: dict[str, Any] = {
        "task": task_obj.name,
        "policy": eval_policy.describe(),
        "seed": seed,
        "batch_size": batch_size,
        "workers": n_workers,
        "seeds": plan.to_dict(),
        **summarize(recorded + batched),
        "rerun": {"path": str(rerun_path), "episodes": n_recorded, "render": render} if n_recorded else None,
        "versions": versions(),
        "timing": timing,
        "steps_per_s": vector_steps / timing["vector_s"] if timing["vector_s"] > 0 else None,
        "wall_time_s": time.perf_counter() - started,
        "finished_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    if output_path is not None:
        metrics["output"] = str(output_path)
        write_json_atomic(output_path, metrics)
    return metrics
