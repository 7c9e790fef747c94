"""Fewer target demonstrations: target success and source deterioration per method (issue 6).

    .venv/bin/python benchmarks/few_demos.py --pair=window --demos=1,3,5 --seeds=0 \
        --methods=repadapt,bc_review,repadapt_finetune --main=benchmarks/window/results.json \
        [--reuse_source=outputs/window] [--flags="--source_steps=6000"]

Runs ``repadapt-experiment`` once per number of target demonstrations (everything else as the
main run: 30 source demonstrations, the same seeds, steps and evaluation), into
``outputs/few-demos/<pair>-<N>`` (resumable), and adds the main run's rows for its own number of
target demonstrations (15) from ``--main``. Writes ``benchmarks/<pair>/few_demos.md``,
``few_demos.json`` and ``few_demos.png``.

``--reuse_source=DIR`` (the main run's output directory) starts each run with the main run's
finished source stages: the source trainings (``train/*``), their evaluations on the source
(``eval/*-source/*``, the adaptation curve's step 0) and the expert's evaluations. None of them
depends on the target demonstrations (the source demonstrations have the same seeds, so the same
frames), so the source policies are the very ones of the main run and only the data (the N target
demonstrations are the first N of the main run's 15), the adaptations and their evaluations run.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import draccus
import numpy as np

from eval.protocol.config import ExperimentConfig, get_method
from eval.protocol.report import _collect
from eval.protocol.runner import run_experiment

BENCH = Path(__file__).parent


def _rows(results: dict, methods: list[str], demos: int) -> list[dict]:
    rows = []
    for m in methods:
        target = _collect(results, m, ("target_after", "success_rate"))
        drop = _collect(results, m, ("deterioration_points",))
        if target:
            rows.append(
                {
                    "demos": demos,
                    "method": m,
                    "seeds": len(target),
                    "target_success": 100 * float(np.mean(target)),
                    "target_success_std": 100 * float(np.std(target)),
                    "deterioration": float(np.mean(drop)) if drop else None,
                }
            )
    return rows


def _plot(rows: list[dict], methods: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=120)
    for m in methods:
        mine = sorted((r for r in rows if r["method"] == m), key=lambda r: r["demos"])
        if mine:
            ax.plot(
                [r["demos"] for r in mine],
                [r["target_success"] for r in mine],
                "o-",
                label=get_method(m).label,
            )
    ax.set_xscale("log")
    ax.set_xlabel("target demonstrations")
    ax.set_ylabel("target success %")
    ax.set_ylim(-5, 105)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def is_source_stage(record: str) -> bool:
    """A stage record (``seed0__train__agent.json``) whose result does not depend on the target data."""
    parts = record.removesuffix(".json").split("__")
    if len(parts) < 3:
        return False
    kind, name = parts[1], parts[2]
    if kind == "train":
        return name != "joint"
    if kind == "eval":
        return name.endswith("-source") or name == "expert" or (name == "curve" and parts[4] == "0")
    return False


def reuse_source_stages(main_dir: Path, out: Path, seeds: list[int]) -> list[str]:
    """Copy ``main_dir``'s finished source stages of ``seeds`` into ``out`` (never over a record)."""
    records = main_dir / "stages"
    if not records.is_dir():
        raise SystemExit(f"few_demos: error: --reuse_source={main_dir} holds no stages/ directory")
    copied = []
    (out / "stages").mkdir(parents=True, exist_ok=True)
    for path in sorted(records.glob("seed*__*.json")):
        seed = int(path.name.split("__")[0].removeprefix("seed"))
        if seed in seeds and is_source_stage(path.name) and not (out / "stages" / path.name).exists():
            shutil.copy2(path, out / "stages" / path.name)
            copied.append(path.name)
    return copied


def check_same_source_data(main_dir: Path, out: Path, seeds: list[int]) -> None:
    """The reused source stages were trained on these very source demonstrations (same frames)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    def frames(root: str) -> pa.Table:
        files = sorted(Path(root).glob("data/**/*.parquet"))
        if not files:
            raise SystemExit(f"few_demos: error: no data files under {root} (run from the main run's cwd)")
        return pa.concat_tables(pq.read_table(f) for f in files)

    for seed in seeds:
        mine = json.loads((out / "stages" / f"seed{seed}__data.json").read_text())["result"]
        theirs = json.loads((main_dir / "stages" / f"seed{seed}__data.json").read_text())["result"]
        same = frames(mine["source_root"]).equals(frames(theirs["source_root"]))
        if mine["frames"]["source"] != theirs["frames"]["source"] or not same:
            raise SystemExit(f"few_demos: seed {seed}: the source demonstrations differ from {main_dir}'s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", default="window")
    parser.add_argument("--demos", default="1,3,5")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--methods", default="repadapt,bc_review,repadapt_finetune")
    parser.add_argument("--main", default=None, help="results.json of the main run (15 demonstrations)")
    parser.add_argument("--flags", default="", help="more repadapt-experiment flags, as in the main run")
    parser.add_argument("--reuse_source", default=None, help="the main run's output directory")
    args = parser.parse_args()
    methods = args.methods.split(",")
    seeds = [int(x) for x in args.seeds.split(",")]
    rows: list[dict] = []
    for n in (int(x) for x in args.demos.split(",")):
        out_dir = Path(f"outputs/few-demos/{args.pair}-{n}")
        if args.reuse_source:
            copied = reuse_source_stages(Path(args.reuse_source), out_dir, seeds)
            print(f"few_demos: {len(copied)} source stages reused from {args.reuse_source}")
        cfg = draccus.parse(
            config_class=ExperimentConfig,
            args=[
                f"--pair={args.pair}",
                f"--output_dir={out_dir}",
                f"--seeds=[{args.seeds}]",
                f"--methods=[{args.methods}]",
                f"--target_episodes={n}",
                "--rerun_episodes=0",
                *args.flags.split(),
            ],
        )
        results = run_experiment(cfg)
        if args.reuse_source:
            check_same_source_data(Path(args.reuse_source), out_dir, seeds)
        rows += _rows(results, methods, n)
    if args.main:
        main_results = json.loads(Path(args.main).read_text())
        rows += _rows(main_results, methods, int(main_results["config"]["target_episodes"]))
    out = BENCH / args.pair
    out.mkdir(parents=True, exist_ok=True)
    (out / "few_demos.json").write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))
    _plot(rows, methods, out / "few_demos.png")
    lines = [
        f"# {args.pair}: fewer target demonstrations",
        "",
        f"`.venv/bin/python benchmarks/few_demos.py --pair={args.pair} --demos={args.demos} "
        f"--seeds={args.seeds} --methods={args.methods}"
        + (f" --main={args.main}" if args.main else "")
        + (f" --reuse_source={args.reuse_source}" if args.reuse_source else "")
        + (f' --flags="{args.flags}"' if args.flags else "")
        + "`",
        "",
        "| target demonstrations | method | seeds | target success % | source deterioration (points) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in sorted(rows, key=lambda r: (r["demos"], methods.index(r["method"]))):
        drop = "—" if r["deterioration"] is None else f"{r['deterioration']:.1f}"
        lines.append(
            f"| {r['demos']} | {get_method(r['method']).label} | {r['seeds']} | "
            f"{r['target_success']:.1f} ± {r['target_success_std']:.1f} | {drop} |"
        )
    lines += ["", "![target success against demonstrations](few_demos.png)", ""]
    (out / "few_demos.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
