"""End to end: source training then adaptation, with the real lerobot-train CLI and with repadapt-train."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies import make_pre_post_processors
from lerobot.policies.factory import get_policy_class
from policy_fixtures import fast_train_config
from safetensors.torch import load_file

from policies.repadapt import train_fast
from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.modeling_repadapt import RepAdaptPolicy

VENV_BIN = Path(sys.executable).parent
COMMON = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--wandb.enable=false",
    "--env_eval_freq=0",
    "--num_workers=0",
    "--log_freq=50",
    "--policy.hidden_dim=64",
]
LEROBOT_TRAIN_TIMEOUT_S = 900  # a guard against a hang, not a speed check (speed lives in benchmarks/)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def dataset_args(name: str, root: Path) -> list[str]:
    return [f"--dataset.repo_id=local/{name}", f"--dataset.root={root}"]


def lerobot_train(args: list[str], timeout: float) -> None:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [str(VENV_BIN / "lerobot-train"), *COMMON, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )
    assert result.returncode == 0, result.stderr[-4000:]


def check_adapted(pretrained: Path) -> RepAdaptPolicy:
    policy = RepAdaptPolicy.from_pretrained(pretrained)
    assert policy.config.task_names == ["pendulum", "cartpole"]
    assert policy.config.target_tasks == ["cartpole"]
    pendulum = policy.select_action({"observation.state": torch.randn(5, 3), "task": ["pendulum"] * 5})
    cartpole = policy.select_action({"observation.state": torch.randn(5, 4), "task": ["cartpole"] * 5})
    assert pendulum.shape == (5, 1) and cartpole.shape == (5, 1)
    assert torch.isfinite(pendulum).all() and torch.isfinite(cartpole).all()
    train_cfg = json.loads((pretrained / "train_config.json").read_text())
    assert [t["name"] for t in train_cfg["policy"]["tasks"]] == ["pendulum", "cartpole"]
    assert train_cfg["policy"]["target_tasks"] == ["cartpole"]
    return policy


@pytest.mark.slow
def test_lerobot_train_learns_a_source_then_adapts_to_a_target(pendulum_and_merged, tmp_path):
    lerobot_train(
        [
            "--policy.type=repadapt",
            *dataset_args("pendulum", pendulum_and_merged["pendulum"]),
            f"--output_dir={tmp_path / 'source'}",
            "--steps=100",
            "--batch_size=32",
            "--save_freq=100",
        ],
        timeout=LEROBOT_TRAIN_TIMEOUT_S,
    )
    source = tmp_path / "source" / "checkpoints" / "last" / "pretrained_model"
    assert (source / "model.safetensors").is_file()
    assert (tmp_path / "source" / "checkpoints" / "000100" / "training_state").is_dir()
    lerobot_train(
        [
            f"--policy.path={source}",
            *dataset_args("merged", pendulum_and_merged["merged"]),
            f"--output_dir={tmp_path / 'adapted'}",
            "--policy.review_prob=0.1",
            "--policy.ema_decay=0.99",
            "--steps=100",
            "--batch_size=32",
            "--save_freq=100",
        ],
        timeout=LEROBOT_TRAIN_TIMEOUT_S,
    )
    pretrained = tmp_path / "adapted" / "checkpoints" / "last" / "pretrained_model"
    adapted = check_adapted(pretrained)
    assert adapted.config.review_prob == 0.1
    # the average starts from the source's trained E and G and lerobot-train's policy.update() hook
    # folds in every one of its 100 steps
    assert int(load_file(pretrained / "model.safetensors")["averaged.n_averaged"]) == 101
    check_eval_path(pretrained, adapted)


def check_eval_path(pretrained: Path, trained: RepAdaptPolicy) -> None:
    """Load as lerobot-eval does (make_policy from an env's features, saved processors) and act."""
    cfg = PreTrainedConfig.from_pretrained(pretrained)
    cfg.pretrained_path = pretrained
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (1,))}  # what an env's features give
    policy = get_policy_class("repadapt").from_pretrained(pretrained, config=cfg)
    pre, post = make_pre_post_processors(
        policy_cfg=cfg,
        pretrained_path=pretrained,
        preprocessor_overrides={"device_processor": {"device": "cpu"}},
    )
    for task, dim in (("pendulum", 3), ("cartpole", 4)):
        state = torch.randn(dim)
        observation = pre({"observation.state": state, "task": task})
        action = post(policy.select_action(observation))
        assert action.shape == (1, 1)
        want = trained.select_action({"observation.state": state[None], "task": [task]})
        torch.testing.assert_close(action, want)


def repadapt_train(monkeypatch, args: list[str]) -> None:
    """Run the repadapt-train console entry point in this process with these CLI flags."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(sys, "argv", ["repadapt-train", *COMMON, *args])
    train_fast.main()


def test_repadapt_train_learns_a_source_then_adapts_to_a_target(pendulum_and_merged, tmp_path, monkeypatch):
    repadapt_train(
        monkeypatch,
        [
            "--policy.type=repadapt",
            *dataset_args("pendulum", pendulum_and_merged["pendulum"]),
            f"--output_dir={tmp_path / 'source'}",
            "--steps=200",
            "--batch_size=64",
            "--save_freq=100",
        ],
    )
    checkpoints = tmp_path / "source" / "checkpoints"
    assert sorted(p.name for p in checkpoints.iterdir()) == ["000100", "000200", "last"]
    assert (checkpoints / "last").resolve() == (checkpoints / "000200").resolve()
    for part in ("training_state/training_step.json", "training_state/optimizer_state.safetensors"):
        assert (checkpoints / "000200" / part).is_file()
    source = checkpoints / "last" / "pretrained_model"
    assert json.loads((source / "config.json").read_text())["type"] == "repadapt"

    repadapt_train(
        monkeypatch,
        [
            f"--policy.path={source}",
            *dataset_args("merged", pendulum_and_merged["merged"]),
            f"--output_dir={tmp_path / 'adapted'}",
            "--policy.review_prob=0.5",
            "--steps=100",
            "--batch_size=64",
            "--save_freq=100",
        ],
    )
    adapted = check_adapted(tmp_path / "adapted" / "checkpoints" / "last" / "pretrained_model")
    assert adapted.config.review_prob == 0.5

    # --resume keeps the target (and the step count) from the checkpoint
    train_config = tmp_path / "adapted" / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    repadapt_train(monkeypatch, ["--resume=true", f"--config_path={train_config}", "--steps=150"])
    resumed = check_adapted(tmp_path / "adapted" / "checkpoints" / "last" / "pretrained_model")
    assert resumed.config.review_prob == 0.5
    step = json.loads((tmp_path / "adapted/checkpoints/last/training_state/training_step.json").read_text())
    assert step["step"] == 150


def test_repadapt_train_with_the_same_seed_gives_the_same_weights(pendulum_and_merged, tmp_path, monkeypatch):
    weights = []
    for run in ("a", "b"):
        repadapt_train(
            monkeypatch,
            [
                "--policy.type=repadapt",
                *dataset_args("merged", pendulum_and_merged["merged"]),
                f"--output_dir={tmp_path / run}",
                "--steps=30",
                "--batch_size=32",
                "--seed=7",
            ],
        )
        weights.append(
            load_file(tmp_path / run / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")
        )
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_train_function_runs_source_and_adaptation_from_python(pendulum_and_merged, tmp_path):
    def run(policy, dataset: str, out: str) -> Path:
        cfg = fast_train_config(
            f"local/{dataset}", pendulum_and_merged[dataset], policy, tmp_path / out, steps=20, log_freq=10
        )
        return train_fast.train(cfg)

    source = run(RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32), "pendulum", "source")
    assert source == tmp_path / "source" / "checkpoints" / "000020" / "pretrained_model"
    policy = PreTrainedConfig.from_pretrained(source, cli_overrides=["--review_prob=0.2"])
    policy.pretrained_path = source
    adapted = RepAdaptPolicy.from_pretrained(run(policy, "merged", "adapted"))
    assert adapted.config.target_tasks == ["cartpole"] and adapted.config.review_prob == 0.2
