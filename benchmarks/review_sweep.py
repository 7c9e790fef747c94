"""Adaptation settings against forgetting, on one source checkpoint: λ, balanced batches, steps.

    .venv/bin/python benchmarks/review_sweep.py --pair=pendulum-cartpole --lambdas=0,0.1,0.25,0.5 \
        [--flags="--policy.balanced_review=true"] [--steps=3000] [--eval_episodes=50]

Records the pair's demonstrations (30 / 15, expert noise 0.1), trains the source once (Algorithm
1), then adapts from that checkpoint once per λ (Algorithm 2) and evaluates the adapted policy on
the target and on the source. Prints a Markdown table: target success, source success after,
deterioration in points. Writes benchmarks/results/review_sweep-<pair>.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from dataset_tools.merge import merge_datasets
from dataset_tools.record import record_dataset
from eval.evaluate import evaluate
from eval.protocol.config import resolve_pair
from eval.protocol.training import repadapt_train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", default="pendulum-cartpole")
    parser.add_argument("--lambdas", default="0,0.1,0.25,0.5")
    parser.add_argument("--flags", default="", help="extra repadapt-train flags for every adaptation")
    parser.add_argument("--source_flags", default="", help="extra repadapt-train flags for the source")
    parser.add_argument("--source_steps", type=int, default=3000)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--eval_episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--root", default=None, help="keep data and checkpoints here (default: a temp dir)")
    args = parser.parse_args()
    source, target = resolve_pair(args.pair)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.root or tmp)
        src = record_dataset(
            source,
            30,
            f"local/{source}",
            root / source,
            seed=args.seed * 100_000,
            expert_noise=0.1,
            progress=False,
            overwrite=True,
        )
        tgt = record_dataset(
            target,
            15,
            f"local/{target}",
            root / target,
            seed=args.seed * 100_000 + 50_000,
            expert_noise=0.1,
            progress=False,
            overwrite=True,
        )
        merged = merge_datasets(
            [f"local/{source}", f"local/{target}"],
            [src.root, tgt.root],
            "local/m",
            root / "merged",
            progress=False,
            overwrite=True,
        )
        common = ["--batch_size=256", f"--seed={args.seed}", "--log_freq=0"]
        ckpt, source_s = repadapt_train(
            [
                "--policy.type=repadapt",
                *args.source_flags.split(),
                f"--dataset.repo_id=local/{source}",
                f"--dataset.root={src.root}",
                f"--output_dir={root / 'source'}",
                f"--steps={args.source_steps}",
                f"--save_freq={args.source_steps}",
                *common,
            ]
        )
        before = evaluate(str(ckpt), source, args.eval_episodes, seed=3_000_000, progress=False)
        for lam in args.lambdas.split(","):
            adapted, adapt_s = repadapt_train(
                [
                    f"--policy.path={ckpt}",
                    f"--policy.review_prob={lam}",
                    *args.flags.split(),
                    "--dataset.repo_id=local/m",
                    f"--dataset.root={merged}",
                    f"--output_dir={root / f'adapt-{lam}'}",
                    f"--steps={args.steps}",
                    f"--save_freq={args.steps}",
                    *common,
                ]
            )
            t = evaluate(str(adapted), target, args.eval_episodes, seed=3_000_000, progress=False)
            s = evaluate(str(adapted), source, args.eval_episodes, seed=3_000_000, progress=False)
            rows.append(
                {
                    "lambda": float(lam),
                    "target_success": t["success_rate"],
                    "target_return": t["return_mean"],
                    "source_before": before["success_rate"],
                    "source_after": s["success_rate"],
                    "deterioration_points": 100 * (before["success_rate"] - s["success_rate"]),
                    "adapt_s": adapt_s,
                }
            )
            print(rows[-1], flush=True)
    out = Path(__file__).parent / "results" / f"review_sweep-{args.pair.replace(':', '-')}.json"
    out.write_text(json.dumps({"args": vars(args), "source_train_s": source_s, "rows": rows}, indent=2))
    print(
        f"\n{source} -> {target}, flags: {args.flags or '(defaults)'}, {args.steps} adaptation steps, "
        f"{args.eval_episodes} evaluation episodes; "
        f"source success before: {100 * before['success_rate']:.0f}%\n"
    )
    print("| λ | target success | target return | source success after | deterioration (points) |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['lambda']:g} | {100 * r['target_success']:.0f}% | {r['target_return']:.1f} | "
            f"{100 * r['source_after']:.0f}% | {r['deterioration_points']:.0f} |"
        )


if __name__ == "__main__":
    main()
