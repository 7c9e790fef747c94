"""Fewer target demonstrations: target success and source deterioration per method (issue 6).

    .venv/bin/python benchmarks/few_demos.py --pair=window --demos=1,3,5 --seeds=0 \
        --methods=repadapt,bc_review,repadapt_finetune --main=benchmarks/window/results.json \
        [--flags="--source_steps=6000"]

Runs ``repadapt-experiment`` once per number of target demonstrations (everything else as the
main run: 30 source demonstrations, the same seeds, steps and evaluation), into
``outputs/few-demos/<pair>-<N>`` (resumable), and adds the main run's rows for its own number of
target demonstrations (15) from ``--main``. Writes ``benchmarks/<pair>/few_demos.md``,
``few_demos.json`` and ``few_demos.png``.
"""

from __future__ import annotations

import argparse
import json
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", default="window")
    parser.add_argument("--demos", default="1,3,5")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--methods", default="repadapt,bc_review,repadapt_finetune")
    parser.add_argument("--main", default=None, help="results.json of the main run (15 demonstrations)")
    parser.add_argument("--flags", default="", help="more repadapt-experiment flags, as in the main run")
    args = parser.parse_args()
    methods = args.methods.split(",")
    rows: list[dict] = []
    for n in (int(x) for x in args.demos.split(",")):
        cfg = draccus.parse(
            config_class=ExperimentConfig,
            args=[
                f"--pair={args.pair}",
                f"--output_dir=outputs/few-demos/{args.pair}-{n}",
                f"--seeds=[{args.seeds}]",
                f"--methods=[{args.methods}]",
                f"--target_episodes={n}",
                "--rerun_episodes=0",
                *args.flags.split(),
            ],
        )
        rows += _rows(run_experiment(cfg), methods, n)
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
