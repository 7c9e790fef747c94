"""repadapt-train: lerobot-train's configuration and checkpoints, with the dataset held in memory.

``lerobot-train`` spends most of a small policy's step loading single frames through a
DataLoader. This trainer parses the same ``TrainPipelineConfig`` (the same flags:
``--policy.type=repadapt`` or ``--policy.path=...``, ``--dataset.repo_id``, ``--dataset.root``,
``--steps``, ``--batch_size``, ``--seed``, ``--output_dir``, ``--save_freq``, ``--log_freq``,
``--resume``, ``--policy.review_prob`` ...), builds the policy, processors and optimizer with
LeRobot's own factories, and writes checkpoints with LeRobot's own utilities
(``checkpoints/NNNNNN/pretrained_model`` + ``training_state`` + ``last``), but it reads the
dataset's parquet columns once into tensors and samples batches itself.

Sampling matches lerobot-train's in kind: every epoch is a fresh random permutation of the
frames, cut into batches of ``batch_size`` (the last one may be smaller). It is seeded by
``--seed``: the same seed gives the same weights. Batches hold exactly what LeRobot's
preprocessor would give this policy (its normalisation is IDENTITY), so the preprocessor is
built and saved with the checkpoint but not run per step; the policy's own normalisation runs
once on all frames at load (the same values as per batch). ``--policy.use_amp=true`` runs the
forward pass under bfloat16 autocast, as lerobot-train does (opt-in; float32 by default). Adam
runs PyTorch's fused kernel (the same update as lerobot-train's, computed in fewer operations).

Faults (issue 7): a checkpoint is written beside its final place and moved in, and ``last`` is
swapped in one rename (:mod:`.checkpointing`), so a run killed at any moment (SIGKILL included)
leaves ``last`` on a complete checkpoint; ``--resume=true
--config_path=OUT/checkpoints/last/pretrained_model/train_config.json`` continues from it and,
with a fixed seed, ends with exactly the weights of an uninterrupted run (bit for bit on CPU: the
sampler is deterministic in (seed, step), and the global RNG behind Algorithm 1's noise and
Algorithm 2's review draws is saved in and restored from ``training_state``). A run killed
before its first checkpoint leaves nothing to resume; started again without ``--resume`` it
starts over. A NaN or infinite loss stops training before that step's update with a message
naming the step, and checkpoints are never written with non-finite weights, so the last good
checkpoint stays ``last``.

Threads: on a shared machine run it (and lerobot-train, when comparing) with
``OMP_NUM_THREADS=1``; with more threads than free cores, PyTorch's thread pool stalls and a
step of this small policy can take 20x longer.

Not supported (rejected with an error): environment evaluation during training
(``--env_eval_freq`` > 0 with an env), held-out eval (``--eval_steps``), PEFT, reward models,
streaming datasets, delta timestamps. Weights & Biases logging is ignored with a warning.
"""

import contextlib
import logging
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.common.train_utils import (
    get_step_checkpoint_dir,
    load_training_state,
    save_checkpoint,
    should_save_checkpoint,
)
from lerobot.configs import parser
from lerobot.configs.train import TrainPipelineConfig
from lerobot.datasets import LeRobotDataset
from lerobot.optim.factory import make_optimizer_and_scheduler
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.random_utils import set_seed
from lerobot.utils.utils import init_logging

from .algorithms import StepBatch
from .checkpointing import (
    NonFiniteLossError,
    check_finite_loss,
    check_finite_weights,
    holds_no_checkpoint,
    write_checkpoint_atomically,
)
from .cli_errors import USER_ERRORS, parse_flags, run_cli
from .configuration_repadapt import RepAdaptConfig
from .dataset_checks import check_dataset

logger = logging.getLogger(__name__)


@dataclass
class InMemoryDataset:
    """A dataset's training columns as tensors on the training device."""

    state: torch.Tensor  # (N, S)
    action: torch.Tensor  # (N, A)
    task_index: torch.Tensor  # (N,) the dataset's task index of each frame
    task_names: list[str]  # the dataset's task string of each task index

    def __len__(self) -> int:
        return self.state.shape[0]

    normalised: StepBatch | None = None  # every frame as the policy's objectives see it, once

    def normalise_for(self, policy) -> None:
        """Normalise every frame once with ``policy``'s statistics: :meth:`batch` then indexes it.

        The values are those of normalising each batch (the policy does it row by row); a step
        saves the per-batch task lookup and normalisation.
        """
        self.normalised = policy._step_batch(self.batch(torch.arange(len(self), device=self.state.device)))

    def batch(self, indices: torch.Tensor) -> dict | StepBatch:
        """The batch lerobot-train would hand this policy for these frame rows (or, after
        :meth:`normalise_for`, its normalised rows, which the policy's ``forward`` also takes)."""
        if self.normalised is not None:
            return self.normalised.select(indices)
        task_idx = self.task_index[indices].tolist()
        return {
            OBS_STATE: self.state[indices],
            ACTION: self.action[indices],
            "task": [self.task_names[i] for i in task_idx],
        }


def _column(table, name: str) -> np.ndarray:
    """A (N, D) float32 array from a parquet column of lists (or scalars)."""
    column = table.column(name).combine_chunks()
    values = column.flatten() if hasattr(column, "flatten") else column
    return np.array(values.to_numpy(zero_copy_only=False), dtype=np.float32).reshape(len(column), -1)


def load_in_memory(dataset: LeRobotDataset, device: torch.device) -> InMemoryDataset:
    """Read ``observation.state``, ``action`` and ``task_index`` of every selected frame once."""
    table = dataset.hf_dataset.data
    state = torch.from_numpy(_column(table, OBS_STATE))
    action = torch.from_numpy(_column(table, ACTION))
    task_index = torch.from_numpy(table.column("task_index").to_numpy().astype(np.int64))
    tasks = dataset.meta.tasks
    names = [""] * (int(tasks["task_index"].max()) + 1)
    for name, row in tasks.iterrows():
        names[int(row["task_index"])] = str(name)
    return InMemoryDataset(state.to(device), action.to(device), task_index.to(device), names)


class EpochSampler:
    """Row indices, a fresh seeded permutation per epoch, in batches (the last may be smaller).

    Deterministic in (seed, step), so a resumed run continues the same order.
    """

    def __init__(self, num_frames: int, batch_size: int, seed: int, start_step: int = 0):
        self.num_frames, self.batch_size, self.seed = num_frames, batch_size, seed
        self.batches_per_epoch = math.ceil(num_frames / batch_size)
        self.epoch, self.offset = divmod(start_step, self.batches_per_epoch)
        self._perm = self._permutation(self.epoch)

    def _permutation(self, epoch: int) -> torch.Tensor:
        gen = torch.Generator().manual_seed(self.seed * 100_003 + epoch)
        return torch.randperm(self.num_frames, generator=gen)

    def next(self) -> torch.Tensor:
        if self.offset == self.batches_per_epoch:
            self.epoch, self.offset = self.epoch + 1, 0
            self._perm = self._permutation(self.epoch)
        start = self.offset * self.batch_size
        self.offset += 1
        return self._perm[start : start + self.batch_size]


def _check_supported(cfg: TrainPipelineConfig) -> None:
    if not isinstance(cfg.policy, RepAdaptConfig):
        raise ValueError(f"repadapt-train trains repadapt policies only, got --policy.type={cfg.policy.type}")
    if cfg.env is not None and cfg.env_eval_freq > 0:
        raise ValueError(
            "repadapt-train does not evaluate in an env: pass --env_eval_freq=0 or use lerobot-train"
        )
    if cfg.eval_steps > 0:
        raise ValueError("repadapt-train has no held-out eval: pass --eval_steps=0 or use lerobot-train")
    if cfg.peft is not None or cfg.reward_model is not None:
        raise ValueError("repadapt-train supports neither --peft nor --reward_model")
    if cfg.dataset.streaming:
        raise ValueError(
            "repadapt-train reads the whole dataset into memory: --dataset.streaming is unsupported"
        )
    if cfg.wandb.enable:
        logger.warning("repadapt-train does not log to Weights & Biases; --wandb.enable is ignored")
    for flag in ("batch_size", "steps"):
        if getattr(cfg, flag) < 1:
            raise ValueError(f"--{flag} must be >= 1, got {getattr(cfg, flag)}")


def _load_dataset(cfg: TrainPipelineConfig) -> LeRobotDataset:
    """LeRobot's dataset, checked (:mod:`.dataset_checks`) before its frames are read.

    A local ``--dataset.root`` holding a dataset is checked before LeRobot opens it: LeRobot would
    try to fetch a missing file from the Hub and fail far from the cause.
    """
    root = Path(cfg.dataset.root) if cfg.dataset.root else None
    if root is not None and any((root / part).exists() for part in ("meta", "data")):
        check_dataset(root)
    try:
        dataset = LeRobotDataset(
            cfg.dataset.repo_id,
            root=cfg.dataset.root,
            episodes=cfg.dataset.episodes,
            revision=cfg.dataset.revision,
        )
    except OSError as err:  # the Hub, for a root that holds no dataset
        where = f"--dataset.root={root} holds no dataset and " if root is not None else ""
        raise FileNotFoundError(
            f"{where}--dataset.repo_id={cfg.dataset.repo_id} could not be fetched: {err}"
        ) from None
    check_dataset(dataset.root)
    return dataset


def _make_processors(cfg: TrainPipelineConfig, policy, dataset: LeRobotDataset):
    """The processors lerobot-train would build (and save with each checkpoint)."""
    kwargs: dict = {}
    pretrained = cfg.policy.pretrained_path
    if not pretrained or not cfg.resume:
        kwargs["dataset_stats"] = dataset.meta.stats
    if pretrained is not None:
        features = {**policy.config.input_features, **policy.config.output_features}
        pre = {
            "device_processor": {"device": torch.device(cfg.policy.device).type},
            "normalizer_processor": {"features": features, "norm_map": policy.config.normalization_mapping},
            "rename_observations_processor": {"rename_map": cfg.rename_map},
        }
        post = {
            "unnormalizer_processor": {
                "features": policy.config.output_features,
                "norm_map": policy.config.normalization_mapping,
            }
        }
        if not cfg.resume:
            pre["normalizer_processor"]["stats"] = dataset.meta.stats
            post["unnormalizer_processor"]["stats"] = dataset.meta.stats
        kwargs["preprocessor_overrides"] = pre
        kwargs["postprocessor_overrides"] = post
    return make_pre_post_processors(
        policy_cfg=cfg.policy,
        pretrained_path=pretrained,
        pretrained_revision=cfg.policy.pretrained_revision,
        **kwargs,
    )


def use_fused_adam(optimizer: torch.optim.Optimizer) -> None:
    """Switch a fresh Adam/AdamW to PyTorch's fused kernel (same update, fewer small ops).

    For a policy this small the per-parameter loop of the default implementation costs as much
    as the networks. Must run before the first step (the step counters are created then).
    """
    if type(optimizer) not in (torch.optim.Adam, torch.optim.AdamW):
        return
    params = [p for g in optimizer.param_groups for p in g["params"]]
    if all(p.dtype == torch.float32 and p.device.type in ("cpu", "cuda") for p in params):
        for group in optimizer.param_groups:
            group["fused"], group["foreach"] = True, False


def _forget_run_killed_before_its_first_checkpoint(cfg: TrainPipelineConfig) -> None:
    """A fresh start on the output dir of a run killed before its first checkpoint was complete.

    That run left only ``checkpoints/.NNNNNN.partial-PID`` (there is nothing to resume); without
    this, LeRobot's check refuses the existing ``--output_dir``. Only such left-overs of dead
    processes and the then empty directories are removed.
    """
    out = Path(cfg.output_dir) if cfg.output_dir else None
    if cfg.resume or out is None or not out.is_dir() or not holds_no_checkpoint(out):
        return
    if (out / "checkpoints").exists():
        (out / "checkpoints").rmdir()
    out.rmdir()
    logger.info(f"repadapt-train: {out} held only the left-overs of a run killed before its first checkpoint")


def training_autocast(policy_cfg) -> contextlib.AbstractContextManager:
    """lerobot-train's mixed precision for the forward pass: with ``--policy.use_amp=true``,
    ``torch.autocast`` in the device's default autocast dtype (bfloat16 on CPU, as lerobot-train's
    Accelerator picks it for policies without a ``dtype`` field); otherwise nothing (float32)."""
    if not getattr(policy_cfg, "use_amp", False):
        return contextlib.nullcontext()
    device_type = torch.device(policy_cfg.device).type
    return torch.autocast(device_type, dtype=torch.get_autocast_dtype(device_type))


def train(cfg: TrainPipelineConfig) -> Path:
    """Train a repadapt policy as configured; return the last checkpoint's pretrained_model dir."""
    _forget_run_killed_before_its_first_checkpoint(cfg)
    cfg.validate()
    _check_supported(cfg)
    if cfg.seed is not None:
        set_seed(cfg.seed)
    device = torch.device(cfg.policy.device)

    dataset = _load_dataset(cfg)
    data = load_in_memory(dataset, device)
    policy = make_policy(cfg=cfg.policy, ds_meta=dataset.meta, rename_map=cfg.rename_map)
    data.normalise_for(policy)
    preprocessor, postprocessor = _make_processors(cfg, policy, dataset)
    optimizer, scheduler = make_optimizer_and_scheduler(cfg, policy)
    use_fused_adam(optimizer)
    grad_clip = cfg.optimizer.grad_clip_norm

    step = 0
    if cfg.resume:
        step, optimizer, scheduler = load_training_state(cfg.checkpoint_path, optimizer, scheduler)
    trained = [p for group in optimizer.param_groups for p in group["params"]]  # not the weight average
    sampler = EpochSampler(len(data), cfg.batch_size, cfg.seed or 0, start_step=step)
    logger.info(
        f"repadapt-train: {len(data)} frames of tasks {data.task_names}, policy tasks "
        f"{policy.config.task_names} (targets {policy.config.target_tasks}), {cfg.steps} steps, "
        f"batch {cfg.batch_size}, output {cfg.output_dir}"
    )

    policy.train()
    sums: dict[str, float] = {}
    window_start, window_steps = time.perf_counter(), 0
    last_dir: Path | None = None
    while step < cfg.steps:
        batch = data.batch(sampler.next())
        with training_autocast(cfg.policy):
            loss, logs = policy.forward(batch)
        loss_value = loss.item()
        check_finite_loss(loss_value, logs, step + 1, Path(cfg.output_dir))
        loss.backward()
        if grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(trained, grad_clip, foreach=True)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        policy.update()
        if scheduler is not None:
            scheduler.step()
        step += 1

        if cfg.log_freq > 0:
            for key, value in {"loss": loss_value, **logs}.items():
                sums[key] = sums.get(key, 0.0) + value
            window_steps += 1
            if step % cfg.log_freq == 0:
                rate = window_steps / (time.perf_counter() - window_start)
                means = " ".join(f"{k}:{v / window_steps:.4f}" for k, v in sums.items())
                logger.info(f"step:{step} {means} steps/s:{rate:.1f}")
                sums, window_start, window_steps = {}, time.perf_counter(), 0

        if cfg.save_checkpoint and should_save_checkpoint(step, cfg.save_freq, cfg.steps):
            checkpoint_dir = get_step_checkpoint_dir(cfg.output_dir, cfg.steps, step)
            logger.info(f"Checkpoint policy after step {step}")
            check_finite_weights(policy, step, Path(cfg.output_dir))
            write_checkpoint_atomically(
                checkpoint_dir,
                lambda partial, step=step: save_checkpoint(
                    checkpoint_dir=partial,
                    step=step,
                    cfg=cfg,
                    policy=policy,
                    optimizer=optimizer,
                    scheduler=scheduler,
                    preprocessor=preprocessor,
                    postprocessor=postprocessor,
                    num_processes=1,
                    batch_size=cfg.batch_size,
                ),
            )
            last_dir = checkpoint_dir

    if cfg.policy.push_to_hub:
        policy.push_model_to_hub(cfg, dataset_meta=dataset.meta)
        preprocessor.push_to_hub(cfg.policy.repo_id)
        postprocessor.push_to_hub(cfg.policy.repo_id)
    if last_dir is None:
        last_dir = Path(cfg.output_dir) / "checkpoints" / "last"
    return last_dir / "pretrained_model"


@parser.wrap()
def _train_cli(cfg: TrainPipelineConfig) -> Path:
    return train(cfg)


@parser.wrap()
def _parse_cli(cfg: TrainPipelineConfig) -> TrainPipelineConfig:
    return cfg


def main() -> None:
    """Console entry point ``repadapt-train`` (same flags as ``lerobot-train``)."""
    init_logging()
    register_third_party_plugins()
    code = run_cli(
        "repadapt-train",
        lambda: train(parse_flags(_parse_cli)),
        errors=(*USER_ERRORS, NonFiniteLossError),
        interrupted="; checkpoints already written are kept",
    )
    if code:
        sys.exit(code)


if __name__ == "__main__":
    main()
