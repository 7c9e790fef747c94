"""Which objective should the agent's G learn from? Measured on Algorithm 1 (source learning).

    .venv/bin/python benchmarks/agent_objectives.py --task=pendulum --episodes=30 --steps=3000 \
        --eval_episodes=50

Variants (repadapt policy flags): the paper's losses as written (bc_weight=0, D sees the action),
a state-conditioned D, behaviour cloning added to each, at the paper's learning rate 1e-4 and at
1e-3. Each is trained with repadapt-train on the same recorded demonstrations and evaluated with
repadapt-eval's evaluate() on seeds the demonstrations did not use. Prints a Markdown table and
writes benchmarks/results/agent_objectives.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from dataset_tools.record import record_dataset
from eval.evaluate import evaluate
from eval.protocol.training import repadapt_train

VARIANTS = {  # name: (description, policy flags)
    "paper": ("paper: bc 0, D sees the action", {"bc_weight": 0.0, "discriminator_input": "action"}),
    "paper_sa": ("bc 0, D sees state and action", {"bc_weight": 0.0, "discriminator_input": "state_action"}),
    "bc": ("bc 1, D sees the action", {"bc_weight": 1.0, "discriminator_input": "action"}),
    "bc_sa": ("bc 1, D sees state and action", {"bc_weight": 1.0, "discriminator_input": "state_action"}),
    "bc_only": (
        "bc only (no L_E, no L_GD)",
        {"bc_weight": 1.0, "contrastive_weight": 0.0, "adversarial_weight": 0.0},
    ),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pendulum")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--eval_episodes", type=int, default=50)
    parser.add_argument("--lrs", default="1e-4,1e-3")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        data = record_dataset(
            args.task,
            args.episodes,
            f"local/{args.task}",
            Path(tmp) / "data",
            seed=args.seed * 100_000,
            expert_noise=0.1,
            progress=False,
        )
        for lr in args.lrs.split(","):
            for name in args.variants.split(","):
                label, policy_flags = VARIANTS[name]
                flags = [f"--policy.{k}={v}" for k, v in policy_flags.items()]
                out = Path(tmp) / f"{name}-{lr}"
                ckpt, train_s = repadapt_train(
                    [
                        "--policy.type=repadapt",
                        *flags,
                        f"--policy.optimizer_lr={lr}",
                        f"--dataset.repo_id=local/{args.task}",
                        f"--dataset.root={data.root}",
                        f"--output_dir={out}",
                        f"--steps={args.steps}",
                        "--batch_size=256",
                        f"--seed={args.seed}",
                        f"--save_freq={args.steps}",
                        "--log_freq=0",
                    ]
                )
                start = time.perf_counter()
                m = evaluate(
                    str(ckpt),
                    args.task,
                    num_episodes=args.eval_episodes,
                    seed=2_000_000,
                    batch_size=10,
                    progress=False,
                )
                rows.append(
                    {
                        "variant": name,
                        "lr": float(lr),
                        "success_rate": m["success_rate"],
                        "return_mean": m["return_mean"],
                        "return_std": m["return_std"],
                        "train_s": train_s,
                        "eval_s": time.perf_counter() - start,
                    }
                )
                print(rows[-1], flush=True)
    out = Path(__file__).parent / "results" / "agent_objectives.json"
    out.write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))
    print(
        f"\n{args.task}, {args.episodes} demonstrations, {args.steps} steps at batch 256, "
        f"{args.eval_episodes} evaluation episodes\n"
    )
    print("| objective | lr | success | return mean ± std | train s |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['variant']} | {r['lr']:g} | {100 * r['success_rate']:.0f}% | "
            f"{r['return_mean']:.1f} ± {r['return_std']:.1f} | {r['train_s']:.0f} |"
        )


if __name__ == "__main__":
    main()
