"""Training speed at batch 256, side by side in one run: lerobot-train and repadapt-train with the
repadapt policy, and lerobot-train with a small ACT on the same data.

    .venv/bin/python benchmarks/train_speed.py [--episodes=30] [--threads=1,default] [--repeats=1]

Each trainer runs twice as a fresh subprocess (a short and a long run, ``--short`` and its own
long step count); the difference of the two wall times over the difference of steps is the time
per optimizer step, without start-up (imports, dataset loading, DataLoader workers starting).
The same difference of user+system CPU seconds (GNU time, the DataLoader workers included) is
the CPU cost per step, which depends much less on what else the machine runs.

Threads: ``1`` pins every process to one torch thread (OMP_NUM_THREADS=1); ``default`` leaves
torch's default (one thread per core). Rows per thread setting: lerobot-train with repadapt at
``--num_workers=0`` and at its default (4 DataLoader workers), repadapt-train in float32 (the
default) and with ``--policy.use_amp=true`` (bfloat16 autocast, opt-in), and lerobot-train with
the protocol's small ACT (``--threads`` ``1`` only: it is slow). Peak memory is the largest
resident set size of the trainer or any of its workers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
COMMON = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--wandb.enable=false",
    "--env_eval_freq=0",
    "--batch_size=256",
    "--log_freq=1000000",
    "--save_checkpoint=false",
]


def run(cmd: list[str], out: Path, threads: str) -> tuple[float, float, float]:
    """Wall seconds, CPU seconds (user + system) and peak resident MiB of one training subprocess."""
    env = dict(os.environ)
    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.pop(key, None)
        if threads != "default":
            env[key] = threads
    start = time.perf_counter()
    proc = subprocess.run(
        ["/usr/bin/time", "-f", "TIME_STATS %U %S %M", *cmd, f"--output_dir={out}"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed:\n{proc.stderr[-2000:]}")
    user, system, peak_kb = proc.stderr.rsplit("TIME_STATS", 1)[1].split()[:3]
    return wall, float(user) + float(system), int(peak_kb) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--short", type=int, default=20)
    parser.add_argument("--long_lerobot", type=int, default=220, help="long run of lerobot-train, repadapt")
    parser.add_argument("--long_fast", type=int, default=2020, help="long run of repadapt-train")
    parser.add_argument("--long_act", type=int, default=80, help="long run of lerobot-train, small ACT")
    parser.add_argument("--threads", default="1,default", help="comma-separated: a thread count or 'default'")
    parser.add_argument("--repeats", type=int, default=1, help="measure each row this often; keep the best")
    args = parser.parse_args()
    from dataset_tools.merge import merge_datasets
    from dataset_tools.record import record_dataset
    from eval.protocol.act import SMALL_ACT

    load_before = os.getloadavg()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        pend = record_dataset("pendulum", args.episodes, "local/p", tmp / "p", progress=False).root
        cart = record_dataset("cartpole", 2, "local/c", tmp / "c", progress=False).root
        env_state = tmp / "pe"  # the same pendulum frames with observation.environment_state, for ACT
        merge_datasets(
            ["local/p", "local/c"],
            [pend, cart],
            "local/pe",
            env_state,
            progress=False,
            environment_state=True,
            min_action_dim=2,
        )
        lerobot_repadapt = [str(BIN / "lerobot-train"), "--policy.type=repadapt"]
        lerobot_repadapt += ["--dataset.repo_id=local/p", f"--dataset.root={pend}"]
        fast = [str(BIN / "repadapt-train"), "--policy.type=repadapt", "--dataset.repo_id=local/p"]
        fast += [f"--dataset.root={pend}", "--num_workers=0"]
        act = [str(BIN / "lerobot-train"), *SMALL_ACT, "--dataset.repo_id=local/pe"]
        act += [f"--dataset.root={env_state}", f"--dataset.episodes={list(range(args.episodes))}"]
        trainers = {  # name: (command, long steps, thread settings it runs under)
            "lerobot-train, repadapt, num_workers=0": (
                [*lerobot_repadapt, "--num_workers=0"],
                args.long_lerobot,
                None,
            ),
            "lerobot-train, repadapt, num_workers=4 (default)": (lerobot_repadapt, args.long_lerobot, None),
            "repadapt-train, repadapt (float32)": (fast, args.long_fast, None),
            "repadapt-train, repadapt, --policy.use_amp=true (bf16)": (
                [*fast, "--policy.use_amp=true"],
                args.long_fast,
                None,
            ),
            "lerobot-train, small ACT, num_workers=0": ([*act, "--num_workers=0"], args.long_act, {"1"}),
        }
        settings = args.threads.split(",")
        best: dict[tuple[str, str], dict] = {}
        for _ in range(args.repeats):
            for threads in settings:
                for name, (cmd, long_steps, only) in trainers.items():
                    if only is not None and threads not in only:
                        continue
                    measured = {}
                    for steps in (args.short, long_steps):
                        out = tmp / f"run-{len(rows)}-{steps}"
                        measured[steps] = run([*cmd, *COMMON, f"--steps={steps}"], out, threads)
                    span = long_steps - args.short
                    per_step = (measured[long_steps][0] - measured[args.short][0]) / span
                    cpu_per_step = (measured[long_steps][1] - measured[args.short][1]) / span
                    row = {
                        "threads": threads,
                        "trainer": name,
                        "steps": [args.short, long_steps],
                        "steps_per_s": 1 / per_step,
                        "samples_per_s": 256 / per_step,
                        "cpu_ms_per_step": 1000 * cpu_per_step,
                        "startup_s": measured[args.short][0] - args.short * per_step,
                        "peak_rss_mib": max(m[2] for m in measured.values()),
                    }
                    rows.append(row)
                    print(row, flush=True)
                    key = (threads, name)
                    if key not in best or row["steps_per_s"] > best[key]["steps_per_s"]:
                        best[key] = row
    load_after = os.getloadavg()
    table = list(best.values())
    print(f"\nload average before {load_before}, after {load_after}")
    print(
        "| threads | trainer | steps/s | samples/s | vs lerobot-train (repadapt, same threads, "
        "num_workers=0 / 4) | CPU ms/step | start-up s | peak RSS MiB |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in table:
        base0 = best[(r["threads"], "lerobot-train, repadapt, num_workers=0")]["steps_per_s"]
        base4 = best[(r["threads"], "lerobot-train, repadapt, num_workers=4 (default)")]["steps_per_s"]
        ratios = f"{r['steps_per_s'] / base0:.1f}× / {r['steps_per_s'] / base4:.1f}×"
        print(
            f"| {r['threads']} | {r['trainer']} | {r['steps_per_s']:.1f} | {r['samples_per_s']:.0f} | "
            f"{ratios} | {r['cpu_ms_per_step']:.1f} | {r['startup_s']:.1f} | {r['peak_rss_mib']:.0f} |"
        )
    out = Path(__file__).parent / "results" / "train_speed.json"
    result = {"args": vars(args), "load_before": load_before, "load_after": load_after}
    out.write_text(json.dumps({**result, "runs": rows, "best": table}, indent=2))


if __name__ == "__main__":
    main()
