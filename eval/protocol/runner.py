"""The paper's protocol on one pair, per seed (section 5.1), with every baseline under the same data.

For each seed: record 30 source and 15 target demonstrations (5.1.1); train on the source
(Algorithm 1); evaluate on the source; adapt on the merged dataset (Algorithm 2); evaluate on the
target and again on the source. Evaluation seeds never overlap demonstration seeds: the data
seeds of seed ``k`` start at ``k * 100000`` (source) and ``k * 100000 + 50000`` (target), the
evaluation seeds at ``1000000 + k * 10000`` (and the evaluator refuses demonstration seeds too).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dataset_tools.merge import merge_datasets
from dataset_tools.record import record_dataset
from dataset_tools.tasks import get_task
from eval.evaluate import evaluate
from eval.protocol import training
from eval.protocol.config import PRESETS, ExperimentConfig, Method, get_method, is_ablation
from eval.protocol.stages import StageStore

logger = logging.getLogger(__name__)
SUMMARY_KEYS = (
    "success_rate",
    "pc_success",
    "return_mean",
    "return_std",
    "episode_length_mean",
    "num_episodes",
)
CURVE_METHODS = ("repadapt", "repadapt_finetune")


def data_seeds(seed: int) -> tuple[int, int]:
    return seed * 100_000, seed * 100_000 + 50_000


def eval_seed(seed: int, offset: int = 0) -> int:
    return 1_000_000 + seed * 10_000 + offset


def summary(metrics: dict[str, Any]) -> dict[str, Any]:
    return {k: metrics[k] for k in SUMMARY_KEYS}


class StageMissing(Exception):
    """A stage that ``--report_only`` finds unfinished."""


class SeedRun:
    """Everything the protocol does for one seed, stage by stage (each stage resumable)."""

    def __init__(self, cfg: ExperimentConfig, seed: int, store: StageStore, bar: tqdm):
        self.cfg, self.seed, self.store, self.bar = cfg, seed, store, bar
        self.source, self.target = cfg.source_task, cfg.target_task
        self.prefix = f"seed{seed}"

    def stage(self, name: str, fn):
        full = f"{self.prefix}/{name}"
        if self.cfg.report_only and not self.store.done(full):
            raise StageMissing(full)
        self.bar.set_description(full)
        result = self.store.run(full, fn)
        self.bar.update(0)
        return result

    # --- data ------------------------------------------------------------------------------------

    def data(self) -> dict[str, Any]:
        def record(work: Path) -> dict[str, Any]:
            src_seed, tgt_seed = data_seeds(self.seed)
            src = record_dataset(
                self.source,
                self.cfg.source_episodes,
                f"local/{self.source}",
                work / self.source,
                seed=src_seed,
                expert_noise=self.cfg.expert_noise,
                progress=False,
            )
            tgt = record_dataset(
                self.target,
                self.cfg.target_episodes,
                f"local/{self.target}",
                work / self.target,
                seed=tgt_seed,
                expert_noise=self.cfg.expert_noise,
                progress=False,
            )
            merged = work / "merged"
            merge_datasets(
                [f"local/{self.source}", f"local/{self.target}"],
                [src.root, tgt.root],
                "local/merged",
                merged,
                progress=False,
            )
            return {
                "source_root": str(src.root),
                "target_root": str(tgt.root),
                "merged_root": str(merged),
                "source_episodes": list(range(src.episodes)),
                "target_episodes": list(range(src.episodes, src.episodes + tgt.episodes)),
                "source_expert_success": src.successes / src.attempted,
                "target_expert_success": tgt.successes / tgt.attempted,
                "frames": {"source": src.frames, "target": tgt.frames},
            }

        return self.stage("data", record)

    # --- evaluation ------------------------------------------------------------------------------

    def evaluate(
        self,
        name: str,
        policy: Any,
        task: str,
        episodes: int | None = None,
        offset: int = 0,
        rerun: bool = False,
    ) -> dict[str, Any]:
        def run(work: Path) -> dict[str, Any]:
            n = episodes or self.cfg.eval_episodes
            rerun_path = work / f"{task}.rrd" if rerun and self.cfg.rerun_episodes else None
            metrics = evaluate(
                policy,
                task,
                num_episodes=n,
                seed=eval_seed(self.seed, offset),
                batch_size=self.cfg.eval_batch_size,
                rerun_path=rerun_path,
                rerun_episodes=self.cfg.rerun_episodes if rerun_path else 0,
                progress=False,
                output=work / "metrics.json",
            )
            return {
                **summary(metrics),
                "task": task,
                "wall_s": metrics.get("wall_time_s"),
                "rerun": str(rerun_path) if rerun_path else None,
            }

        return self.stage(f"eval/{name}/{task}", run)

    # --- training --------------------------------------------------------------------------------

    def policy_flags(self, method: Method) -> list[str]:
        flags = {**PRESETS[self.cfg.preset], **method.source_flags}
        return [f"--policy.{k}={v}" for k, v in flags.items()]

    def train_source(self, method: Method, data: dict[str, Any]) -> dict[str, Any]:
        def run(work: Path) -> dict[str, Any]:
            ckpt, wall = training.repadapt_train(
                [
                    "--policy.type=repadapt",
                    *self.policy_flags(method),
                    f"--dataset.repo_id=local/{self.source}",
                    f"--dataset.root={data['source_root']}",
                    f"--output_dir={work / 'train'}",
                    f"--steps={self.cfg.source_steps}",
                    f"--batch_size={self.cfg.batch_size}",
                    f"--seed={self.seed}",
                    f"--save_freq={self.cfg.source_steps}",
                    "--log_freq=0",
                ]
            )
            return {"checkpoint": str(ckpt), "train_s": wall}

        return self.stage(f"train/{method.source}", run)

    def adapt(self, method: Method, source_ckpt: str, data: dict[str, Any]) -> dict[str, Any]:
        review = self.cfg.review_prob if method.review else 0.0
        if method.review_prob is not None:
            review = method.review_prob
        curve = method.name in CURVE_METHODS

        def run(work: Path) -> dict[str, Any]:
            save_freq = self.cfg.curve_every if curve else self.cfg.adapt_steps
            ckpt, wall = training.repadapt_train(
                [
                    f"--policy.path={source_ckpt}",
                    f"--policy.review_prob={review}",
                    "--dataset.repo_id=local/merged",
                    f"--dataset.root={data['merged_root']}",
                    f"--output_dir={work / 'train'}",
                    f"--steps={self.cfg.adapt_steps}",
                    f"--batch_size={self.cfg.batch_size}",
                    f"--seed={self.seed}",
                    f"--save_freq={save_freq}",
                    "--log_freq=0",
                ]
            )
            frames = data["frames"]["source"] + data["frames"]["target"]
            epochs = self.cfg.adapt_steps * self.cfg.batch_size / frames
            steps = [(s, str(p)) for s, p in training.checkpoints(work / "train")] if curve else []
            return {
                "checkpoint": str(ckpt),
                "train_s": wall,
                "epochs": epochs,
                "s_per_epoch": wall / epochs,
                "review_prob": review,
                "curve_checkpoints": steps,
            }

        return self.stage(f"adapt/{method.name}", run)

    def curve(self, method: Method, source_ckpt: str, adapted: dict[str, Any]) -> list[dict[str, Any]]:
        points = [(0, source_ckpt)] + [tuple(p) for p in adapted["curve_checkpoints"]]
        rows = []
        for step, ckpt in points:
            row: dict[str, Any] = {"step": step}
            for role, task in (("source", self.source), ("target", self.target)):
                if step == 0 and role == "target":  # the source policy does not know the target yet
                    row[role], row[f"{role}_return"] = 0.0, None
                    continue
                m = self.evaluate(
                    f"curve/{method.name}/{step}", ckpt, task, self.cfg.curve_episodes, offset=5000
                )
                row[role] = m["success_rate"]
                row[f"{role}_return"] = m["return_mean"]
            rows.append(row)
        return rows

    # --- methods ---------------------------------------------------------------------------------

    def run_method(self, method: Method, data: dict[str, Any]) -> dict[str, Any]:
        if method.kind == "repadapt":
            return self._repadapt(method, data)
        if method.kind == "joint":
            return self._joint(method, data)
        if method.kind == "expert":
            return {
                "source_before": self.evaluate("expert", f"expert:{self.source}", self.source),
                "target_after": self.evaluate("expert", f"expert:{self.target}", self.target),
                "source_after": self.evaluate("expert", f"expert:{self.source}", self.source),
            }
        if method.kind == "act":
            from eval.protocol.act import run_act

            return run_act(self, method, data)
        if method.kind == "ppo":
            from eval.protocol.ppo_stage import run_ppo

            return run_ppo(self, method)
        raise ValueError(f"unknown method kind {method.kind!r}")

    def _repadapt(self, method: Method, data: dict[str, Any]) -> dict[str, Any]:
        source = self.train_source(method, data)
        before = self.evaluate(f"{method.source}-source", source["checkpoint"], self.source)
        adapted = self.adapt(method, source["checkpoint"], data)
        result = {
            "source_train_s": source["train_s"],
            "adapt": {k: v for k, v in adapted.items() if k != "curve_checkpoints"},
            "source_before": before,
            "target_after": self.evaluate(method.name, adapted["checkpoint"], self.target, rerun=True),
            "source_after": self.evaluate(method.name, adapted["checkpoint"], self.source, rerun=True),
        }
        # Figures 3 and 7 only add to a method's result: --report_only keeps the method without them.
        with contextlib.suppress(StageMissing):
            if method.name in CURVE_METHODS:
                result["curve"] = self.curve(method, source["checkpoint"], adapted)
            if method.name == "repadapt":
                from eval.protocol.embedding import embedding_stage

                result["embedding"] = embedding_stage(self, adapted["checkpoint"], data)
        return result

    def _joint(self, method: Method, data: dict[str, Any]) -> dict[str, Any]:
        def run(work: Path) -> dict[str, Any]:
            steps = self.cfg.source_steps + self.cfg.adapt_steps
            ckpt, wall = training.repadapt_train(
                [
                    "--policy.type=repadapt",
                    *self.policy_flags(method),
                    "--dataset.repo_id=local/merged",
                    f"--dataset.root={data['merged_root']}",
                    f"--output_dir={work / 'train'}",
                    f"--steps={steps}",
                    f"--batch_size={self.cfg.batch_size}",
                    f"--seed={self.seed}",
                    f"--save_freq={steps}",
                    "--log_freq=0",
                ]
            )
            return {"checkpoint": str(ckpt), "train_s": wall}

        trained = self.stage("train/joint", run)
        return {
            "train_s": trained["train_s"],
            "target_after": self.evaluate("joint", trained["checkpoint"], self.target, rerun=True),
            "source_after": self.evaluate("joint", trained["checkpoint"], self.source, rerun=True),
        }

    def run(self) -> dict[str, Any]:
        try:
            data = self.data()
        except StageMissing:
            return {"data": None, "methods": {}}
        methods = {}
        for name in self.cfg.methods:
            method = get_method(name)
            if is_ablation(name) and self.cfg.ablation_seeds and self.seed not in self.cfg.ablation_seeds:
                continue  # ablations and the λ sweep run on their own seeds only
            if method.kind == "ppo" and not all(
                get_task(t).family == "classic" for t in (self.source, self.target)
            ):
                continue  # the paper's PPO baseline is run on Pendulum -> CartPole only
            try:
                methods[name] = self.run_method(method, data)
            except StageMissing:
                continue  # --report_only: this method is not finished yet
            for key in ("source_before", "source_after"):
                if key not in methods[name]:
                    break
            else:
                methods[name]["deterioration_points"] = 100 * (
                    methods[name]["source_before"]["success_rate"]
                    - methods[name]["source_after"]["success_rate"]
                )
        return {"data": data, "methods": methods}


def run_experiment(cfg: ExperimentConfig, progress: bool = True) -> dict[str, Any]:
    """Run (or resume) the whole protocol; write results.json, report.md and the plots."""
    from eval.protocol.lock import output_lock
    from eval.protocol.report import write_outputs
    from eval.protocol.stages import write_json_atomic

    out = Path(cfg.output_dir)
    start = time.perf_counter()
    with contextlib.nullcontext() if cfg.report_only else output_lock(out):
        if cfg.report_only and not (out / "settings.json").is_file():
            raise FileNotFoundError(f"--report_only: {out} holds no experiment (no settings.json)")
        check_same_settings(cfg, out)
        store = StageStore(out)
        per_seed: dict[str, Any] = {}
        jobs = min(cfg.jobs, len(cfg.seeds))
        with tqdm(total=len(cfg.seeds), desc="experiment", unit="seed", disable=not progress) as bar:
            if jobs <= 1 or cfg.report_only:
                for seed in cfg.seeds:
                    per_seed[str(seed)] = SeedRun(cfg, seed, store, bar).run()
                    bar.update(1)
            else:
                per_seed = _run_seeds_in_parallel(cfg, jobs, bar)
        ran = store.ran + _ran_by_workers(per_seed)
        if not cfg.report_only:  # --report_only reports exactly the stages finished
            _keep_earlier_methods(per_seed, out / "results.json")
        results = {
            "config": {k: v for k, v in vars(cfg).items()},
            "pair": cfg.pair_name,
            "seeds": per_seed,
            "stage_wall_s": {name: store.wall_s(name) for name in sorted(_all_stages(store))},
            "this_run": {
                "wall_s": time.perf_counter() - start,
                "stages_run": ran,
                "stages_skipped": len(_all_stages(store)) - len(ran),
            },
        }
        from eval.metrics import versions

        results["versions"] = versions()
        write_json_atomic(out / "results.json", results)
        write_outputs(results, out)
    return results


def _keep_earlier_methods(per_seed: dict[str, Any], path: Path) -> None:
    """Add to ``per_seed`` the seeds and methods of an earlier run's ``results.json`` this run left out.

    A resumed run may name fewer ``--seeds``/``--methods`` (an ablation added on its own); the
    report then still shows every method finished so far. This run's results win where both have one.
    """
    if not path.is_file():
        return
    try:
        earlier = json.loads(path.read_text()).get("seeds", {})
    except (json.JSONDecodeError, AttributeError):
        return
    for seed, old in earlier.items():
        mine = per_seed.setdefault(seed, {"data": old.get("data"), "methods": {}})
        if mine.get("data") is None:
            mine["data"] = old.get("data")
        for name, result in old.get("methods", {}).items():
            mine["methods"].setdefault(name, result)


# Settings that do not change any stage's result: a rerun may change them freely.
RESUME_NEUTRAL = {"output_dir", "seeds", "methods", "lambdas", "ablation_seeds", "report_only", "jobs"}


def check_same_settings(cfg: ExperimentConfig, out: Path) -> None:
    """Refuse to resume an output directory made with other settings (its stages would not match)."""
    from eval.protocol.stages import write_json_atomic

    path = out / "settings.json"
    mine = {k: v for k, v in vars(cfg).items() if k not in RESUME_NEUTRAL}
    if path.is_file():
        theirs = json.loads(path.read_text())
        changed = {k: (theirs.get(k), v) for k, v in mine.items() if theirs.get(k) != v}
        if changed:
            diff = ", ".join(f"--{k}: {a!r} there, {b!r} now" for k, (a, b) in sorted(changed.items()))
            raise ValueError(
                f"--output_dir={out} holds an experiment with other settings ({diff}); "
                "resume it with the same flags or use another --output_dir"
            )
    else:
        write_json_atomic(path, mine)


def _exit_when_orphaned(parent: int, every_s: float = 0.5) -> None:
    """End this worker soon after the experiment process that started it is gone (issue 7).

    A killed ``repadapt-experiment`` (SIGKILL too) does not take its spawned workers with it; they
    would go on running their seed while the same command, started again, runs it too and wipes
    the stage directories they write. A daemon thread checks the parent pid and exits the worker.
    """
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(3)

    threading.Thread(target=watch, name="exit-when-orphaned", daemon=True).start()


def _seed_worker(cfg: ExperimentConfig, seed: int, parent: int) -> dict[str, Any]:
    """One seed in a worker process (its own single-threaded torch, its own stage records)."""
    import datasets

    _exit_when_orphaned(parent)
    datasets.disable_progress_bars()
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    store = StageStore(Path(cfg.output_dir))
    with tqdm(total=1, disable=True) as bar:
        result = SeedRun(cfg, seed, store, bar).run()
    result["stages_run"] = store.ran
    return result


def _run_seeds_in_parallel(cfg: ExperimentConfig, jobs: int, bar: tqdm) -> dict[str, Any]:
    """Seeds are independent: run them ``jobs`` at a time in spawned processes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: dict[str, Any] = {}
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_seed_worker, cfg, seed, os.getpid()): seed for seed in cfg.seeds}
        for future in as_completed(futures):
            seed = futures[future]
            results[str(seed)] = future.result()
            bar.set_description(f"seed{seed} done")
            bar.update(1)
    return {str(seed): results[str(seed)] for seed in cfg.seeds}


def _ran_by_workers(per_seed: dict[str, Any]) -> list[str]:
    return [name for result in per_seed.values() for name in result.pop("stages_run", [])]


def _all_stages(store: StageStore) -> list[str]:
    return [p.stem.replace("__", "/") for p in store.records.glob("*.json")]


def mean_std(values: list[float]) -> tuple[float, float]:
    arr = np.asarray(values, dtype=float)
    return float(arr.mean()), float(arr.std())
