"""What ``--policy.ema_decay`` costs a training step (issue 6's weight average, issue 3's speed).

    .venv/bin/python benchmarks/weight_average_cost.py [--steps=40] [--windows=12]

One process, one thread, Door's sizes (39 states, 28 actions) and the default networks, batch
256, Algorithm 1. Windows of ``--steps`` training steps (forward, backward, gradient clipping,
fused Adam) alternate between a policy without the average and one with it (the same step plus
``policy.update()``), so both see the same load; CPU time per step, best and median window.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from policies.repadapt.algorithms import StepBatch
from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.modeling_repadapt import RepAdaptPolicy
from policies.repadapt.task_spec import TaskSpec
from policies.repadapt.train_fast import use_fused_adam

STATE_DIM, ACTION_DIM, BATCH = 39, 28, 256


def door_like_policy(ema_decay: float) -> RepAdaptPolicy:
    from lerobot.configs.types import FeatureType, PolicyFeature

    spec = TaskSpec(
        name="door",
        state_dim=STATE_DIM,
        action_dim=ACTION_DIM,
        state_names=[f"s{i}" for i in range(STATE_DIM)],
        action_names=[f"a{i}" for i in range(ACTION_DIM)],
        state_mean=[0.0] * STATE_DIM,
        state_std=[1.0] * STATE_DIM,
        action_mean=[0.0] * ACTION_DIM,
        action_std=[1.0] * ACTION_DIM,
    )
    config = RepAdaptConfig(
        device="cpu",
        push_to_hub=False,
        tasks=[spec],
        ema_decay=ema_decay,
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
    )
    return RepAdaptPolicy(config)


def cpu_ms_per_step(policy, optimizer, batch: StepBatch, steps: int) -> float:
    start = time.process_time()
    for _ in range(steps):
        loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.model.parameters(), 10.0, foreach=True)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        policy.update()
    return (time.process_time() - start) / steps * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--windows", type=int, default=12)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    batch = StepBatch(
        torch.randn(BATCH, STATE_DIM),
        torch.randn(BATCH, ACTION_DIM),
        torch.ones(BATCH, STATE_DIM),
        torch.ones(BATCH, ACTION_DIM),
        torch.zeros(BATCH, dtype=torch.long),
    )
    runs = {}
    for decay in (0.0, 0.999):
        policy = door_like_policy(decay)
        optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-4)
        use_fused_adam(optimizer)
        cpu_ms_per_step(policy, optimizer, batch, 5)  # warm up
        runs[decay] = (policy, optimizer, [])
    for _ in range(args.windows):
        for policy, optimizer, times in runs.values():
            times.append(cpu_ms_per_step(policy, optimizer, batch, args.steps))
    update_ms = []
    policy = runs[0.999][0]
    for _ in range(args.windows):
        start = time.process_time()
        for _ in range(args.steps):
            policy.update()
        update_ms.append((time.process_time() - start) / args.steps * 1e3)
    print(f"threads 1, batch {BATCH}, {args.windows} windows of {args.steps} steps, CPU ms per step")
    for decay, (_, _, times) in runs.items():
        print(f"ema_decay={decay}: best {min(times):.2f}, median {statistics.median(times):.2f}")
    print(f"policy.update() alone: best {min(update_ms):.3f}, median {statistics.median(update_ms):.3f}")


if __name__ == "__main__":
    main()
