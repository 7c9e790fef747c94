"""repadapt-train's speed paths: normalising every frame once, and lerobot-train's opt-in AMP."""

import contextlib

import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.policies import make_policy
from policy_fixtures import fast_train_config, make_merged_dataset
from safetensors.torch import load_file

from policies.repadapt import train_fast
from policies.repadapt.algorithms import StepBatch
from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.modeling_repadapt import RepAdaptPolicy

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def merged(tmp_path_factory):
    root, _ = make_merged_dataset(tmp_path_factory.mktemp("fast") / "merged", n_pendulum=3, n_cartpole=2)
    return root


def _policy_and_data(root):
    dataset = LeRobotDataset("local/merged", root=root)
    torch.manual_seed(0)
    cfg = RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32)
    return make_policy(cfg=cfg, ds_meta=dataset.meta), train_fast.load_in_memory(dataset, torch.device("cpu"))


def test_frames_normalised_once_give_the_same_batches_and_the_same_training(merged):
    policy, data = _policy_and_data(merged)
    indices = torch.randperm(len(data), generator=torch.Generator().manual_seed(1))[:48]
    per_batch = policy._step_batch(data.batch(indices))
    data.normalise_for(policy)
    once = data.batch(indices)
    assert isinstance(once, StepBatch)
    for field in ("state", "action", "state_mask", "action_mask", "task_ids"):
        assert torch.equal(getattr(once, field), getattr(per_batch, field)), field

    weights = []
    for normalised in (False, True):
        policy, data = _policy_and_data(merged)
        if normalised:
            data.normalise_for(policy)
        optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
        torch.manual_seed(2)
        for step in range(5):
            loss, _ = policy.forward(data.batch(torch.arange(step * 32, step * 32 + 32)))
            loss.backward()
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
        weights.append({k: v.clone() for k, v in policy.state_dict().items()})
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_training_autocast_follows_use_amp():
    off = train_fast.training_autocast(RepAdaptConfig(device="cpu", push_to_hub=False))
    assert isinstance(off, contextlib.nullcontext)
    on = train_fast.training_autocast(RepAdaptConfig(device="cpu", push_to_hub=False, use_amp=True))
    assert isinstance(on, torch.autocast) and on.fast_dtype == torch.bfloat16


def test_repadapt_train_with_use_amp_runs_the_forward_pass_under_bf16_autocast(merged, tmp_path, monkeypatch):
    seen = []

    original = RepAdaptPolicy.forward

    def spy(self, batch):
        seen.append((torch.is_autocast_enabled("cpu"), torch.get_autocast_dtype("cpu")))
        return original(self, batch)

    monkeypatch.setattr(RepAdaptPolicy, "forward", spy)
    policy = RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32, use_amp=True)
    cfg = fast_train_config("local/merged", merged, policy, tmp_path / "amp", steps=10, log_freq=5)
    pretrained = train_fast.train(cfg)
    assert seen == [(True, torch.bfloat16)] * 10
    weights = load_file(pretrained / "model.safetensors")
    assert all(w.dtype == torch.float32 and torch.isfinite(w).all() for w in weights.values())


@pytest.mark.parametrize("schedule, last_lr", [("constant", 1e-4), ("cosine", 1e-6)])
def test_lr_schedule_decays_over_the_runs_steps(merged, tmp_path, schedule, last_lr):
    """cosine: the rate falls from optimizer_lr to optimizer_lr * lr_final_ratio over --steps."""
    import json

    policy = RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32, lr_schedule=schedule)
    cfg = fast_train_config("local/merged", merged, policy, tmp_path / schedule, steps=30, log_freq=0)
    pretrained = train_fast.train(cfg)
    state = pretrained.parent / "training_state"
    groups = json.loads((state / "optimizer_param_groups.json").read_text())
    assert groups[0]["lr"] == pytest.approx(last_lr, rel=1e-6)
    assert (state / "scheduler_state.json").exists() == (schedule == "cosine")
    saved = json.loads((pretrained / "train_config.json").read_text())
    assert (saved["scheduler"] or {}).get("type") == (
        "cosine_decay_with_warmup" if schedule == "cosine" else None
    )


def test_unknown_lr_schedule_is_refused_naming_the_choices():
    with pytest.raises(
        ValueError, match=r"`lr_schedule` must be one of \('constant', 'cosine'\), got 'step'"
    ):
        RepAdaptConfig(lr_schedule="step")


def test_lr_final_ratio_outside_its_range_is_refused():
    with pytest.raises(ValueError, match=r"`lr_final_ratio` must lie in \(0, 1\], got 0.0"):
        RepAdaptConfig(lr_final_ratio=0.0)
