"""LeRobot's ACT as a baseline: a built-in policy trained with ``lerobot-train``, then fine-tuned.

ACT needs an image or ``observation.environment_state``; our data is state-only, so the merged
dataset is written once more with the (padded) state copied into ``observation.environment_state``.
Source training uses the source episodes of that dataset, fine-tuning the target episodes
(``--dataset.episodes``), so both stages share one feature layout and one set of statistics,
and ACT's fixed input size fits both tasks. A small ACT (dim 64, one encoder and one decoder
layer, no VAE, chunks of 10 actions of which it executes 1) keeps LeRobot's data loader, the
bottleneck at about 5 steps/s here, within the experiment's time budget.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dataset_tools.tasks import Task, get_task
from eval.errors import EvalInputError
from eval.policy_loading import LeRobotPolicy, load_checkpoint
from eval.protocol import training

SMALL_ACT = [
    "--policy.type=act",
    "--policy.dim_model=64",
    "--policy.n_heads=2",
    "--policy.dim_feedforward=256",
    "--policy.n_encoder_layers=1",
    "--policy.n_decoder_layers=1",
    "--policy.use_vae=false",
    "--policy.chunk_size=10",
    "--policy.n_action_steps=1",
]


class PaddedLeRobotPolicy(LeRobotPolicy):
    """A LeRobot policy trained on padded multi-task data: pad states, cut actions to the task."""

    def check_task(self, task: Task) -> None:
        width = self._state_width()
        if task.state_dim > width:
            raise EvalInputError(f"{self._flag()} takes states of {width} dims, --task={task.name} has more")

    def _state_width(self) -> int:
        features = self.config.input_features or {}
        key = "observation.state" if "observation.state" in features else "observation.environment_state"
        return int(features[key].shape[0])

    def act(self, states: np.ndarray, task: str) -> np.ndarray:
        padded = np.zeros((len(states), self._state_width()), np.float32)
        padded[:, : states.shape[1]] = states
        return super().act(padded, task)[:, : get_task(task).action_dim]


def load_padded(path: str) -> PaddedLeRobotPolicy:
    base = load_checkpoint(path)
    return PaddedLeRobotPolicy(base.policy, base.preprocessor, base.postprocessor, path=path)


def run_act(run, method, data: dict[str, Any]) -> dict[str, Any]:
    cfg = run.cfg

    def with_env_state(work: Path) -> dict[str, Any]:
        from dataset_tools.merge import merge_datasets

        root = work / "merged_env_state"
        merge_datasets(
            [f"local/{run.source}", f"local/{run.target}"],
            [data["source_root"], data["target_root"]],
            "local/merged_env_state",
            root,
            progress=False,
            environment_state=True,
            min_action_dim=2,
        )
        return {"root": str(root)}

    dataset = run.stage("data/act", with_env_state)
    common = [
        "--dataset.repo_id=local/merged_env_state",
        f"--dataset.root={dataset['root']}",
        f"--batch_size={min(cfg.batch_size, 64)}",
        f"--seed={run.seed}",
        f"--steps={cfg.act_steps}",
        f"--save_freq={cfg.act_steps}",
        f"--log_freq={max(cfg.act_steps // 4, 1)}",
    ]

    def source(work: Path) -> dict[str, Any]:
        ckpt, wall = training.lerobot_train(
            [
                *SMALL_ACT,
                *common,
                f"--dataset.episodes={data['source_episodes']}",
                f"--output_dir={work / 'train'}",
            ],
            work / "lerobot-train.log",
        )
        return {"checkpoint": str(ckpt), "train_s": wall}

    def finetune(work: Path) -> dict[str, Any]:
        ckpt, wall = training.lerobot_train(
            [
                f"--policy.path={src['checkpoint']}",
                *common,
                f"--dataset.episodes={data['target_episodes']}",
                f"--output_dir={work / 'train'}",
            ],
            work / "lerobot-train.log",
        )
        return {"checkpoint": str(ckpt), "train_s": wall}

    src = run.stage("train/act", source)
    before = run.evaluate("act-source", load_padded(src["checkpoint"]), run.source)
    tuned = run.stage("adapt/act_finetune", finetune)
    policy = load_padded(tuned["checkpoint"])
    return {
        "source_train_s": src["train_s"],
        "adapt": {"train_s": tuned["train_s"], "steps": cfg.act_steps},
        "source_before": before,
        "target_after": run.evaluate("act_finetune", policy, run.target, rerun=True),
        "source_after": run.evaluate("act_finetune", policy, run.source, rerun=True),
    }
