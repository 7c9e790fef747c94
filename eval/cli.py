"""``repadapt-eval``: evaluate a policy on a registry task; ``repadapt-eval compare``: deterioration.

    repadapt-eval --policy.path=DIR --task=door --num_episodes=100 --seed=1000 --batch_size=10 \\
        --output=metrics.json [--rerun=rollouts.rrd --rerun_episodes=3 --render=true]
    repadapt-eval --policy.path=expert:door --task=door
    repadapt-eval compare --before=metrics_before.json --after=metrics_after.json [--output=FILE]
    repadapt-eval compare --before=CKPT_A --after=CKPT_B --task=door [--num_episodes=...]

``compare`` takes two metrics.json files, or two checkpoints that it evaluates with the same
seeds (``--task`` needed then). It reports the paper's deterioration (Table 5): success before
minus after in points and relative to before, and the same for the return.

Flags follow LeRobot's style (``--key=value``), parsed by draccus from the dataclasses below.
Bad input (a missing checkpoint, an unknown task, a policy that does not know the task, an
unwritable output) prints ``repadapt-eval: error: ...`` and exits with 2.
"""

from __future__ import annotations

import logging
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import draccus

from eval.errors import EvalInputError
from policies.repadapt.cli_errors import parse_flags, run_cli

os.environ.setdefault("MUJOCO_GL", "egl")

EXIT_BAD_INPUT = 2


@dataclass
class PolicyArgs:
    """``--policy.path``: a LeRobot checkpoint (pretrained_model dir) or ``expert:<task>``."""

    # A LeRobot checkpoint's pretrained_model dir (or a training run's output dir), or expert:<task>
    path: str = ""
    # Torch device of the policy
    device: str = "cpu"


@dataclass
class EvalArgs:
    """Evaluate one policy on one task.

    Attributes:
        task: the registry task (pendulum, cartpole, window-open, window-close, door, hammer, ...).
        num_episodes, seed, batch_size: episodes, first seed, episodes run at once.
        output: where metrics.json is written (atomically).
        rerun, rerun_episodes, render: log the first episodes to a Rerun .rrd, with camera frames.
        dataset_root, demo_seeds: more demonstration seeds to keep out of the evaluation.
        workers: at most this many worker processes (default: one per core).
        progress: show a progress bar.
    """

    policy: PolicyArgs = field(default_factory=PolicyArgs)
    # Registry task: pendulum, cartpole, window-open, window-close, door, hammer, or a Meta-World v3 name
    task: str = ""
    # Episodes to evaluate
    num_episodes: int = 100
    # First env seed; seeds of the policy's demonstrations are skipped
    seed: int = 1000
    # Episodes run at once (worker processes when > 1)
    batch_size: int = 10
    # metrics.json path (written atomically)
    output: str = "metrics.json"
    # Rerun .rrd file for the first --rerun_episodes episodes
    rerun: str | None = None
    rerun_episodes: int = 3
    # Camera frames in the Rerun log
    render: bool = False
    # A repadapt dataset whose meta/repadapt_tasks.json seeds are skipped too
    dataset_root: str | None = None
    # More demonstration seeds to skip, e.g. "[0,1,2]"
    demo_seeds: list[int] = field(default_factory=list)
    # At most this many worker processes (default: one per core)
    workers: int | None = None
    progress: bool = True


@dataclass
class CompareArgs:
    """Deterioration from ``before`` to ``after`` (metrics.json files, or checkpoints with ``--task``)."""

    before: str = ""
    after: str = ""
    task: str | None = None
    output: str | None = None
    num_episodes: int = 100
    seed: int = 1000
    batch_size: int = 10
    device: str = "cpu"
    progress: bool = True


def run_eval(args: EvalArgs) -> dict[str, Any]:
    from eval.evaluate import evaluate
    from eval.metrics import summary_line

    if not args.task:
        raise EvalInputError("--task is required (e.g. --task=door)")
    if not args.policy.path:
        raise EvalInputError("--policy.path is required (a checkpoint directory or expert:<task>)")
    if args.seed < 0:
        raise EvalInputError(f"--seed must be >= 0 (simulators take seeds from 0), got {args.seed}")
    metrics = evaluate(
        args.policy.path,
        args.task,
        num_episodes=args.num_episodes,
        seed=args.seed,
        batch_size=args.batch_size,
        rerun_path=args.rerun,
        rerun_episodes=args.rerun_episodes,
        render=args.render,
        progress=args.progress,
        output=args.output,
        device=args.policy.device,
        dataset_root=args.dataset_root,
        demo_seeds=args.demo_seeds,
        workers=args.workers,
    )
    print(f"{summary_line(metrics)} -> {metrics['output']}")
    return metrics


def _metrics_of(path: str, flag: str, args: CompareArgs) -> dict[str, Any]:
    from eval.evaluate import evaluate
    from eval.metrics import read_metrics

    if Path(path).is_file():
        return read_metrics(path, flag)
    if not Path(path).exists() and not path.startswith("expert:"):
        raise EvalInputError(f"{flag}={path} does not exist (a metrics.json or a checkpoint directory)")
    if not args.task:
        raise EvalInputError(f"{flag}={path} is a checkpoint: --task is needed to evaluate it")
    return evaluate(
        path,
        args.task,
        num_episodes=args.num_episodes,
        seed=args.seed,
        batch_size=args.batch_size,
        progress=args.progress,
        device=args.device,
    )


def run_compare(args: CompareArgs) -> dict[str, Any]:
    from eval.metrics import check_writable, deterioration, write_json_atomic

    if not args.before or not args.after:
        raise EvalInputError("compare needs --before and --after (metrics.json files or checkpoints)")
    if args.seed < 0:
        raise EvalInputError(f"--seed must be >= 0 (simulators take seeds from 0), got {args.seed}")
    if args.output is not None:
        check_writable(args.output, "--output")
    before = _metrics_of(args.before, "--before", args)
    after = _metrics_of(args.after, "--after", args)
    if before["task"] != after["task"]:
        raise EvalInputError(
            f"--before is task {before['task']!r} but --after is task {after['task']!r}: compare one task"
        )
    result = {
        **deterioration(before, after),
        "before": {k: before.get(k) for k in ("policy", "num_episodes", "seeds", "output")},
        "after": {k: after.get(k) for k in ("policy", "num_episodes", "seeds", "output")},
    }
    rel = result["success_relative"]
    print(
        f"{result['task']}: success {result['success_before_pct']:.1f}% -> "
        f"{result['success_after_pct']:.1f}% "
        f"(deterioration {result['success_points']:.1f} points"
        + (f", {100 * rel:.1f}% relative" if rel is not None else "")
        + f"); return {result['return_before']:.1f} -> {result['return_after']:.1f} "
        f"(drop {result['return_drop']:.1f})"
    )
    if args.output is not None:
        write_json_atomic(args.output, result)
    return result


def main(argv: list[str] | None = None) -> int:
    """Console entry point; returns the exit status (0, or 2 for bad input)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    def body() -> None:
        if argv and argv[0] == "compare":
            run_compare(
                parse_flags(lambda: draccus.parse(CompareArgs, args=argv[1:], prog="repadapt-eval compare"))
            )
        else:
            run_eval(parse_flags(lambda: draccus.parse(EvalArgs, args=argv, prog="repadapt-eval")))

    return run_cli("repadapt-eval", body, errors=(EvalInputError,), code=EXIT_BAD_INPUT)


if __name__ == "__main__":
    sys.exit(main())
