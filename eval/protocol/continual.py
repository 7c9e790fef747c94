"""``repadapt-continual``: a sequence of tasks learned one after another (issue 6, "beyond two tasks").

The paper's future work (section 6) is an agent that keeps adapting. Task 1 is learned by
Algorithm 1; each next task ``i`` by Algorithm 2 from the previous checkpoint, on the merged
dataset of tasks 1..i (the tasks the checkpoint knows are reviewed with probability λ, task ``i``
is the target). Methods:

- ``repadapt``: λ = ``review_prob`` (paper: 0.1), shared by all earlier tasks
  (``--policy.review_schedule=shared``: each of the i - 1 known tasks gets about λ / (i - 1) of
  the iterations);
- ``repadapt_per_task``: the same λ per earlier task (``--policy.review_schedule=per_task``, the
  policy's default: each known task weighs λ against the new task's 1 - λ, so the review
  probability grows with i);
- ``finetune``: λ = 0 on the same merged dataset. Nothing is reviewed: G, D and E get gradients
  from the new task's samples only; the earlier tasks' states enter only as stop-gradient
  negatives of the contrastive term (Algorithm 2, line 17), their actions never
  (``tests/test_continual.py`` checks this);
- ``joint``: one policy trained by Algorithm 1 on all tasks at once, for the sum of the
  sequence's steps (``first_steps + (N - 1) * adapt_steps``) unless ``joint_steps`` is given.

After learning task ``i`` it is evaluated ("right after"), and with ``track_episodes`` every
earlier task is evaluated too (the plot's curves); at the end every task is evaluated with
``eval_episodes``. Metrics are Continual World's (Wołczyk et al., "Continual World: A Robotic
Benchmark For Continual Reinforcement Learning", NeurIPS 2021, section 4.1): average
performance = mean final success over the tasks; forgetting of task ``i`` = its success right
after it was learned minus its final success, averaged here over the first N - 1 tasks (the last
task's is zero by construction).

Seeds follow the two-task protocol (``runner.data_seeds``/``runner.eval_seed``): demonstrations
of task ``i`` start at ``data_seeds(seed)[0] + 1000 * i``, every evaluation uses the seeds from
``eval_seed(seed)`` (so right-after, tracking and final evaluation of a task start from the same
initial conditions), and the evaluator refuses any seed a checkpoint was trained on.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dataset_tools.tasks import get_task
from eval.protocol import training
from eval.protocol.flag_checks import require_at_least, require_probability
from eval.protocol.stages import StageStore, write_json_atomic

logger = logging.getLogger(__name__)

METAWORLD_TEN = [
    "window-open",
    "window-close",
    "drawer-open-v3",
    "drawer-close-v3",
    "button-press-v3",
    "button-press-topdown-v3",
    "door-open-v3",
    "door-close-v3",
    "faucet-open-v3",
    "faucet-close-v3",
]
CONTINUAL_METHODS = {
    "repadapt": "Agent + repetition adaptation (review λ shared by the known tasks)",
    "repadapt_per_task": "Agent + repetition adaptation (review λ per known task, the default)",
    "finetune": "Agent + fine-tuning (λ = 0)",
    "joint": "Agent, joint training on all tasks",
}
SEEDS_PER_TASK = 1000  # demonstration seeds of task i: data_seeds(seed)[0] + 1000 * i + [0, 1000)
MAX_TASKS = 50  # 50 * 1000 seeds stay inside the protocol's source block of one seed


@dataclass
class ContinualConfig:
    """``repadapt-continual``: tasks learned one after another, each reviewed ever after.

    Args:
        tasks: the sequence, registry names (``window-open``, ``button-press-v3``, ``pendulum`` ...).
        output_dir: where everything goes; running the same command again resumes.
        seed: the seed of data, training and evaluation.
        demos: demonstrations per task.
        first_steps: Algorithm 1 steps on the first task.
        adapt_steps: Algorithm 2 steps for each later task.
        joint_steps: steps of joint training (0: ``first_steps + (N - 1) * adapt_steps``).
        batch_size: training batch.
        review_prob: λ of Algorithm 2 for ``repadapt``.
        eval_episodes: final evaluation episodes per task.
        after_episodes: episodes of the right-after evaluation (0: ``eval_episodes``).
        track_episodes: after each task, evaluate every earlier task on this many episodes (0: off).
        eval_batch_size: parallel simulators per evaluation.
        expert_noise: action noise of the experts when recording.
        methods: which of ``repadapt``, ``repadapt_per_task``, ``finetune``, ``joint`` to run.
        jobs: methods run at the same time, each in its own single-threaded process.
    """

    tasks: list[str] = field(default_factory=lambda: list(METAWORLD_TEN))
    output_dir: str = "outputs/continual-metaworld"
    seed: int = 0
    demos: int = 15
    first_steps: int = 3000
    adapt_steps: int = 3000
    joint_steps: int = 0
    batch_size: int = 256
    review_prob: float = 0.1
    eval_episodes: int = 100
    after_episodes: int = 0
    track_episodes: int = 0
    eval_batch_size: int = 10
    expert_noise: float = 0.1
    methods: list[str] = field(default_factory=lambda: list(CONTINUAL_METHODS))
    jobs: int = 3

    def __post_init__(self) -> None:
        if len(self.tasks) < 2:
            raise ValueError(f"--tasks must name at least 2 tasks, got {self.tasks}")
        if len(self.tasks) > MAX_TASKS:
            raise ValueError(f"--tasks: at most {MAX_TASKS} tasks, got {len(self.tasks)}")
        for name in self.tasks:
            try:
                get_task(name)
            except (KeyError, ValueError) as err:
                msg = err.args[0] if err.args else str(err)
                raise ValueError(f"--tasks: {msg}") from None
        names = [get_task(t).name for t in self.tasks]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"--tasks: each task may appear once, {repeated} repeat")
        self.tasks = names
        unknown = [m for m in self.methods if m not in CONTINUAL_METHODS]
        if unknown or not self.methods:
            raise ValueError(
                f"--methods: unknown {unknown or 'none given'}; choose from {', '.join(CONTINUAL_METHODS)}"
            )
        require_probability("review_prob", self.review_prob)
        at_least_one = (
            "demos",
            "first_steps",
            "adapt_steps",
            "batch_size",
            "eval_episodes",
            "eval_batch_size",
            "jobs",
        )
        require_at_least(self, at_least_one, 1)
        require_at_least(self, ("joint_steps", "after_episodes", "track_episodes", "seed"), 0)

    @property
    def total_joint_steps(self) -> int:
        return self.joint_steps or self.first_steps + (len(self.tasks) - 1) * self.adapt_steps


# --- the metrics -----------------------------------------------------------------------------------


def continual_metrics(after: list[float], final: list[float]) -> dict[str, Any]:
    """Continual World's metrics (Wołczyk et al. 2021, section 4.1) from success rates in [0, 1].

    ``after[i]``: task i's success right after it was learned; ``final[i]``: at the end of the
    sequence. Average performance = mean(final); forgetting_i = after[i] - final[i]; average
    forgetting over the first N - 1 tasks (the last one's is zero by construction).
    """
    if len(after) != len(final) or len(final) < 1:
        raise ValueError(f"need as many right-after as final rates, got {len(after)} and {len(final)}")
    forgetting = [a - f for a, f in zip(after, final, strict=True)]
    head = forgetting[:-1] or [0.0]
    return {
        "average_final_success": sum(final) / len(final),
        "average_after_success": sum(after) / len(after),
        "forgetting": forgetting,
        "average_forgetting": sum(head) / len(head),
    }


# --- the run ---------------------------------------------------------------------------------------


def _log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


class Sequence:
    """The stages of one continual run: data, first task, and each method's chain of tasks."""

    def __init__(self, cfg: ContinualConfig, store: StageStore):
        self.cfg, self.store = cfg, store

    def stage(self, name: str, fn):
        if not self.store.done(name):
            _log(f"{name} ...")
        return self.store.run(name, fn)

    def data(self) -> dict[str, Any]:
        """Record every task's demonstrations, and the merged datasets of tasks 1..i."""
        from dataset_tools.merge import merge_datasets
        from dataset_tools.record import record_dataset
        from eval.protocol.runner import data_seeds

        tasks = self.cfg.tasks
        singles = []
        for i, task in enumerate(tasks):

            def record(work: Path, i: int = i, task: str = task) -> dict[str, Any]:
                rec = record_dataset(
                    task,
                    self.cfg.demos,
                    f"local/{task}",
                    work / task,
                    seed=data_seeds(self.cfg.seed)[0] + SEEDS_PER_TASK * i,
                    expert_noise=self.cfg.expert_noise,
                    max_attempts=SEEDS_PER_TASK,
                    progress=False,
                )
                return {
                    "root": str(rec.root),
                    "frames": rec.frames,
                    "seeds": rec.seeds,
                    "expert_success": rec.successes / rec.attempted,
                }

            singles.append(self.stage(f"data/{i:02d}-{task}", record))
        merged = [singles[0]["root"]]
        for i in range(1, len(tasks)):

            def merge(work: Path, i: int = i) -> dict[str, Any]:
                root = work / "merged"
                merge_datasets(
                    [f"local/{t}" for t in tasks[: i + 1]],
                    [s["root"] for s in singles[: i + 1]],
                    "local/merged",
                    root,
                    progress=False,
                )
                return {"root": str(root)}

            merged.append(self.stage(f"data/merged-{i:02d}", merge)["root"])
        return {"tasks": singles, "merged_roots": merged}

    def train(self, name: str, flags: list[str], steps: int) -> dict[str, Any]:
        def run(work: Path) -> dict[str, Any]:
            ckpt, wall = training.repadapt_train(
                [
                    *flags,
                    f"--output_dir={work / 'train'}",
                    f"--steps={steps}",
                    f"--batch_size={self.cfg.batch_size}",
                    f"--seed={self.cfg.seed}",
                    f"--save_freq={steps}",
                    "--log_freq=0",
                ]
            )
            return {"checkpoint": str(ckpt), "train_s": wall}

        return self.stage(name, run)

    def evaluate(self, name: str, checkpoint: str, task: str, episodes: int) -> dict[str, Any]:
        from eval.evaluate import evaluate
        from eval.protocol.runner import eval_seed, summary

        def run(work: Path) -> dict[str, Any]:
            metrics = evaluate(
                checkpoint,
                task,
                num_episodes=episodes,
                seed=eval_seed(self.cfg.seed),
                batch_size=self.cfg.eval_batch_size,
                progress=False,
                output=work / "metrics.json",
            )
            return {**summary(metrics), "task": task, "wall_s": metrics.get("wall_time_s")}

        return self.stage(f"{name}/{task}", run)

    def first(self, data: dict[str, Any]) -> dict[str, Any]:
        """Algorithm 1 on the first task: shared by ``repadapt`` and ``finetune``."""
        first = data["tasks"][0]
        trained = self.train(
            "first/train",
            [
                "--policy.type=repadapt",
                f"--dataset.repo_id=local/{self.cfg.tasks[0]}",
                f"--dataset.root={first['root']}",
            ],
            self.cfg.first_steps,
        )
        after = self.evaluate("first/eval-after", trained["checkpoint"], self.cfg.tasks[0], self._after_n)
        return {**trained, "after": after}

    @property
    def _after_n(self) -> int:
        return self.cfg.after_episodes or self.cfg.eval_episodes

    def chain(self, method: str, data: dict[str, Any], first: dict[str, Any]) -> dict[str, Any]:
        """Tasks 2..N by Algorithm 2, each from the previous checkpoint (``repadapt``/``finetune``)."""
        cfg, tasks = self.cfg, self.cfg.tasks
        review = cfg.review_prob if method.startswith("repadapt") else 0.0
        schedule = "per_task" if method == "repadapt_per_task" else "shared"
        checkpoint, steps = first["checkpoint"], [{"task": tasks[0], "train_s": first["train_s"]}]
        after = [first["after"]]
        track: list[dict[str, Any]] = [{}]  # track[j][task]: success of an earlier task after task j
        last = len(tasks) - 1
        for i in range(1, len(tasks)):
            adapted = self.train(
                f"{method}/adapt/{i:02d}-{tasks[i]}",
                [
                    f"--policy.path={checkpoint}",
                    f"--policy.review_prob={review}",
                    f"--policy.review_schedule={schedule}",
                    "--dataset.repo_id=local/merged",
                    f"--dataset.root={data['merged_roots'][i]}",
                ],
                cfg.adapt_steps,
            )
            checkpoint = adapted["checkpoint"]
            steps.append({"task": tasks[i], "train_s": adapted["train_s"]})
            if i < last:
                after.append(self.evaluate(f"{method}/eval-after", checkpoint, tasks[i], self._after_n))
            row = {}
            if cfg.track_episodes and i < last:
                for t in tasks[:i]:
                    m = self.evaluate(f"{method}/track/{i:02d}", checkpoint, t, cfg.track_episodes)
                    row[t] = m["success_rate"]
            track.append(row)
        final = [self.evaluate(f"{method}/eval-final", checkpoint, t, cfg.eval_episodes) for t in tasks]
        after.append(final[-1])  # the last task's "right after" is the end of the sequence
        result = self._result(method, after, final, steps, track, review)
        result["review_schedule"] = schedule
        return result

    def joint(self, data: dict[str, Any]) -> dict[str, Any]:
        tasks = self.cfg.tasks
        trained = self.train(
            "joint/train",
            [
                "--policy.type=repadapt",
                "--dataset.repo_id=local/merged",
                f"--dataset.root={data['merged_roots'][-1]}",
            ],
            self.cfg.total_joint_steps,
        )
        final = [
            self.evaluate("joint/eval-final", trained["checkpoint"], t, self.cfg.eval_episodes) for t in tasks
        ]
        result = self._result(
            "joint", None, final, [{"task": "all", "train_s": trained["train_s"]}], None, 0.0
        )
        result["steps"] = self.cfg.total_joint_steps
        return result

    def _result(self, method, after, final, steps, track, review) -> dict[str, Any]:
        tasks = self.cfg.tasks
        rows = []
        for i, task in enumerate(tasks):
            row = {"task": task, "final": final[i]["success_rate"], "final_return": final[i]["return_mean"]}
            if after is not None:
                row["after"] = after[i]["success_rate"]
                row["after_episodes"] = after[i]["num_episodes"]
            rows.append(row)
        result: dict[str, Any] = {"review_prob": review, "tasks": rows, "training": steps}
        result["train_s"] = sum(s["train_s"] for s in steps)
        if after is not None:
            result.update(continual_metrics([r["after"] for r in rows], [r["final"] for r in rows]))
            result["track"] = track
        else:
            result["average_final_success"] = sum(r["final"] for r in rows) / len(rows)
        return result

    def run_method(self, method: str, data: dict[str, Any], first: dict[str, Any] | None) -> dict[str, Any]:
        if method == "joint":
            return self.joint(data)
        return self.chain(method, data, first)


def _method_worker(cfg: ContinualConfig, method: str, data, first, parent: int) -> dict[str, Any]:
    """One method in a worker process (single-threaded torch, its own stage records)."""
    import datasets

    from eval.protocol.runner import _exit_when_orphaned

    _exit_when_orphaned(parent)
    datasets.disable_progress_bars()
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    store = StageStore(Path(cfg.output_dir))
    result = Sequence(cfg, store).run_method(method, data, first)
    result["stages_run"] = store.ran
    return result


def run_continual(cfg: ContinualConfig) -> dict[str, Any]:
    """Run (or resume) the sequence for every method; write results.json, report.md and the plot."""
    from eval.metrics import versions
    from eval.protocol.lock import output_lock
    from eval.protocol.runner import check_same_settings

    out = Path(cfg.output_dir)
    start = time.perf_counter()
    with output_lock(out):
        check_same_settings(cfg, out)
        store = StageStore(out)
        seq = Sequence(cfg, store)
        data = seq.data()
        chains = [m for m in cfg.methods if m != "joint"]
        first = seq.first(data) if chains else None
        methods: dict[str, Any] = {}
        if cfg.jobs <= 1 or len(cfg.methods) == 1:
            for m in cfg.methods:
                methods[m] = seq.run_method(m, data, first)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(cfg.jobs, len(cfg.methods)), mp_context=ctx) as pool:
                futures = {
                    m: pool.submit(_method_worker, cfg, m, data, first, os.getpid()) for m in cfg.methods
                }
                for m, future in futures.items():
                    methods[m] = future.result()
                    store.ran.extend(methods[m].pop("stages_run"))
        recorded = [p.stem.replace("__", "/") for p in store.records.glob("*.json")]
        results = {
            "config": {**vars(cfg), "joint_steps_used": cfg.total_joint_steps},
            "data": {"tasks": [{k: v for k, v in t.items() if k != "seeds"} for t in data["tasks"]]},
            "methods": methods,
            "this_run": {
                "wall_s": time.perf_counter() - start,
                "stages_run": store.ran,
                "stages_skipped": len(recorded) - len(store.ran),
            },
            "versions": versions(),
        }
        write_json_atomic(out / "results.json", results)
        plot_sequence(results, out / "continual.png")
        write_report(results, out / "report.md")
    return results


# --- the report ------------------------------------------------------------------------------------

AIM_SUCCESS, AIM_FORGETTING = 0.95, 0.02
CITATION = (
    "Wołczyk, Zając, Pascanu, Kuciński and Miłoś, *Continual World: A Robotic Benchmark For Continual "
    "Reinforcement Learning*, NeurIPS 2021, section 4.1"
)


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.0f}%"


def _label(name: str, result: dict[str, Any]) -> str:
    return CONTINUAL_METHODS[name].replace("review λ", f"review λ = {result['review_prob']}")


def write_report(results: dict[str, Any], path: Path) -> None:
    cfg, methods = results["config"], results["methods"]
    tasks = cfg["tasks"]
    lines = [
        "# Tasks in sequence (issue 6, beyond two tasks)",
        "",
        f"{len(tasks)} tasks, seed {cfg['seed']}, {cfg['demos']} demonstrations each (expert noise "
        f"{cfg['expert_noise']}); task 1 by Algorithm 1 ({cfg['first_steps']} steps), each next task by "
        f"Algorithm 2 from the previous checkpoint on the merged dataset of all tasks so far "
        f"({cfg['adapt_steps']} steps, batch {cfg['batch_size']}); joint training on all tasks at once for "
        f"{cfg['joint_steps_used']} steps. Right after learning a task it is evaluated on "
        f"{cfg['after_episodes'] or cfg['eval_episodes']} episodes, at the end every task on "
        f"{cfg['eval_episodes']} (the same seeds from the first; none of them a demonstration seed).",
        "",
        f"Metrics of {CITATION}: average performance = mean final success over the tasks; forgetting "
        "of task i = success right after learning it minus final success, averaged over the first "
        f"N − 1 tasks (the last one's is 0 by construction). Aims (issue 6): average final success ≥ "
        f"{AIM_SUCCESS:.0%}, average forgetting ≤ {100 * AIM_FORGETTING:.0f} points.",
        "",
        "| method | average final success | average right after | average forgetting (points) "
        "| training s | aims met |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in methods.items():
        forgetting = r.get("average_forgetting")
        met = r["average_final_success"] >= AIM_SUCCESS and (
            forgetting is None or forgetting <= AIM_FORGETTING
        )
        lines.append(
            f"| {_label(name, r)} | {_pct(r['average_final_success'])} | "
            f"{_pct(r.get('average_after_success'))} | "
            f"{'–' if forgetting is None else f'{100 * forgetting:.1f}'} | {r['train_s']:.0f} | "
            f"{'yes' if met else 'no'} |"
        )
    lines += ["", "## Per task", ""]
    header = "| # | task |"
    for name in methods:
        header += (
            f" {name}: right after | {name}: final | {name}: forgetting |"
            if name != "joint"
            else (" joint: final |")
        )
    lines.append(header)
    lines.append("| --- " * (header.count("|") - 1) + "|")
    for i, task in enumerate(tasks):
        row = f"| {i + 1} | {task} |"
        for name, r in methods.items():
            t = r["tasks"][i]
            if name == "joint":
                row += f" {_pct(t['final'])} |"
            else:
                row += f" {_pct(t['after'])} | {_pct(t['final'])} | {100 * r['forgetting'][i]:+.0f} |"
        lines.append(row)
    lines += [
        "",
        "![success of each task over the sequence](continual.png)",
        "",
        "Each task's success from right after it was learned to the end; a dotted line joins two "
        "measurements with none in between (`--track_episodes=0`).",
        "",
        "Expert success when recording: "
        + ", ".join(
            f"{t}: {_pct(d['expert_success'])}" for t, d in zip(tasks, results["data"]["tasks"], strict=True)
        )
        + ".",
        "",
        f'Command: `repadapt-continual --tasks="[{",".join(tasks)}]" --output_dir={cfg["output_dir"]} '
        f"--seed={cfg['seed']} --demos={cfg['demos']} --first_steps={cfg['first_steps']} "
        f"--adapt_steps={cfg['adapt_steps']} --eval_episodes={cfg['eval_episodes']} "
        f"--after_episodes={cfg['after_episodes']} --track_episodes={cfg['track_episodes']} "
        f'--methods="[{",".join(methods)}]"`; this run: {results["this_run"]["wall_s"]:.0f} s, '
        f"{len(results['this_run']['stages_run'])} stages run, {results['this_run']['stages_skipped']} "
        "resumed.",
        "",
    ]
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)


def plot_sequence(results: dict[str, Any], path: Path) -> None:
    """One panel per sequential method: each task's success from when it was learned to the end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from eval.protocol.report import _save_figure

    tasks = results["config"]["tasks"]
    n = len(tasks)
    methods = results["methods"]
    panels = [m for m in methods if m != "joint"] or list(methods)
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False, sharey=True)
    colors = plt.get_cmap("tab10" if n <= 10 else "tab20")
    for ax, name in zip(axes[0], panels, strict=True):
        r = methods[name]
        for i, task in enumerate(tasks):
            row = r["tasks"][i]
            if "after" not in row:
                continue
            xs, ys = [i + 1], [row["after"]]
            for j in range(i + 1, n - 1):
                if task in r["track"][j]:
                    xs.append(j + 1)
                    ys.append(r["track"][j][task])
            xs.append(n)
            ys.append(row["final"])
            style = "-" if len(xs) > 2 or i >= n - 2 else ":"  # dotted: nothing measured in between
            color = colors(i % colors.N)
            ax.plot(xs, [100 * y for y in ys], style, marker="o", ms=3, color=color, label=task)
        if "joint" in methods:
            ax.axhline(
                100 * methods["joint"]["average_final_success"], ls="--", c="gray", label="joint (mean)"
            )
        ax.set_title(_label(name, r))
        ax.set_xlabel("tasks learned")
        ax.set_xticks(range(1, n + 1))
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success (%)")
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    _save_figure(fig, path)


# --- the command -----------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    import draccus

    argv = sys.argv[1:] if argv is None else argv
    try:
        cfg = draccus.parse(config_class=ContinualConfig, args=argv, prog="repadapt-continual")
    except Exception as err:  # draccus wraps the config's own ValueError: report the root cause
        while err.__cause__ is not None:
            err = err.__cause__
        print(f"repadapt-continual: error: {err}", file=sys.stderr)
        return 2
    import datasets

    datasets.disable_progress_bars()
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    try:
        results = run_continual(cfg)
    except (RuntimeError, ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"repadapt-continual: error: {err}", file=sys.stderr)
        return 1
    summary = ", ".join(
        f"{m}: {100 * r['average_final_success']:.0f}% final"
        + (f", {100 * r['average_forgetting']:.1f} points forgotten" if "average_forgetting" in r else "")
        for m, r in results["methods"].items()
    )
    print(
        f"repadapt-continual: done in {results['this_run']['wall_s']:.0f} s ({summary}); "
        f"report: {cfg.output_dir}/report.md"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
