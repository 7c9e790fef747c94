"""The weight average of E and G (``--policy.ema_decay``): what acts, what trains, what is saved."""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import PreTrainedConfig
from policy_fixtures import fast_train_config

from policies.repadapt import train_fast
from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.inference import RepAdaptInference
from policies.repadapt.modeling_repadapt import RepAdaptPolicy


def train(policy, pendulum_and_merged, dataset: str, out, steps: int = 30):
    cfg = fast_train_config(
        f"local/{dataset}", pendulum_and_merged[dataset], policy, out, steps=steps, log_freq=0
    )
    return train_fast.train(cfg)


def load_with(checkpoint, *overrides: str) -> RepAdaptPolicy:
    config = PreTrainedConfig.from_pretrained(checkpoint, cli_overrides=list(overrides))
    return RepAdaptPolicy.from_pretrained(checkpoint, config=config)


def states(n: int = 16, width: int = 3) -> dict:
    torch.manual_seed(0)
    return {"observation.state": torch.randn(n, width), "task": ["pendulum"] * n}


def test_ema_decay_must_lie_in_unit_interval():
    with pytest.raises(ValueError, match=r"`ema_decay` must lie in \[0, 1\), got 1.0"):
        RepAdaptConfig(ema_decay=1.0)
    with pytest.raises(ValueError, match=r"`ema_decay` must lie in \[0, 1\), got -0.1"):
        RepAdaptConfig(ema_decay=-0.1)


def test_average_follows_the_ema_formula_and_is_not_optimised(pendulum_and_merged, tmp_path):
    decay = 0.9
    source = train(
        RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32, ema_decay=decay),
        pendulum_and_merged,
        "pendulum",
        tmp_path / "s",
        steps=2,
    )
    policy = RepAdaptPolicy.from_pretrained(source)
    assert int(policy.averaged.n_averaged) == 2
    optimised = {id(p) for p in policy.get_optim_params()}
    assert not any(id(p) in optimised for p in policy.averaged.parameters())
    assert all(not p.requires_grad for p in policy.averaged.parameters())

    before = {k: v.clone() for k, v in policy.averaged.module.state_dict().items()}
    with torch.no_grad():
        for p in policy.model.parameters():
            p.add_(0.5)
    policy.update()
    live = {"encoder": policy.model.encoder, "generator": policy.model.generator}
    for key, old in before.items():
        part, rest = key.split(".", 1)
        new = live[part].state_dict()[rest]
        torch.testing.assert_close(policy.averaged.module.state_dict()[key], decay * old + (1 - decay) * new)
    assert int(policy.averaged.n_averaged) == 3


def test_the_average_acts_and_round_trips_through_the_checkpoint(pendulum_and_merged, tmp_path):
    cfg = RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32, ema_decay=0.95)
    policy = RepAdaptPolicy.from_pretrained(
        train(cfg, pendulum_and_merged, "pendulum", tmp_path / "s", steps=40)
    )
    batch = states()
    encoder, generator = policy.acting_networks()
    assert encoder is policy.averaged.module["encoder"]
    ids = policy.task_ids(batch["task"], 16, 3)
    norm_state = policy.normalize_state(batch["observation.state"], ids)[0]
    with torch.no_grad():
        averaged_action = generator(encoder(norm_state))
        trained_action = policy.model.act(norm_state)
        averaged_embedding = encoder(norm_state)
    assert not torch.allclose(averaged_action, trained_action)  # 40 steps apart: the average lags
    action = policy.select_action(batch)
    torch.testing.assert_close(action, policy.unnormalize_action(averaged_action, ids))
    numpy_copy = RepAdaptInference.from_policy(policy)
    torch.testing.assert_close(
        torch.from_numpy(numpy_copy.act(batch["observation.state"].numpy(), "pendulum")),
        action,
        rtol=1e-5,
        atol=1e-5,
    )
    torch.testing.assert_close(policy.embed(batch["observation.state"], "pendulum"), averaged_embedding)


def test_adaptation_starts_from_the_source_average_and_acts_as_the_source(pendulum_and_merged, tmp_path):
    cfg = RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32, ema_decay=0.95)
    source_dir = train(cfg, pendulum_and_merged, "pendulum", tmp_path / "s", steps=40)
    source = RepAdaptPolicy.from_pretrained(source_dir)
    batch = states()
    expected = source.select_action(batch)

    adapt_cfg = PreTrainedConfig.from_pretrained(source_dir)
    adapt_cfg.pretrained_path = source_dir
    from lerobot.datasets import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("local/merged", root=pendulum_and_merged["merged"])
    grown = RepAdaptPolicy.from_pretrained(source_dir, config=adapt_cfg, dataset_meta=meta)
    assert grown.config.target_tasks == ["cartpole"]
    padded = {
        "observation.state": torch.nn.functional.pad(batch["observation.state"], (0, 1)),
        "task": batch["task"],
    }
    torch.testing.assert_close(grown.select_action(padded), expected, rtol=0, atol=0)

    adapted = RepAdaptPolicy.from_pretrained(
        train(adapt_cfg, pendulum_and_merged, "merged", tmp_path / "a", steps=10)
    )
    assert int(adapted.averaged.n_averaged) == int(source.averaged.n_averaged) + 10


def test_switching_the_average_on_or_off_at_load(pendulum_and_merged, tmp_path):
    plain_dir = train(
        RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32),
        pendulum_and_merged,
        "pendulum",
        tmp_path / "plain",
        steps=20,
    )
    plain = RepAdaptPolicy.from_pretrained(plain_dir)
    assert plain.averaged is None
    batch = states()
    on = load_with(plain_dir, "--ema_decay=0.99")
    assert on.averaged is not None and int(on.averaged.n_averaged) == 1
    torch.testing.assert_close(on.select_action(batch), plain.select_action(batch), rtol=0, atol=0)

    averaged_dir = train(
        RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32, ema_decay=0.9),
        pendulum_and_merged,
        "pendulum",
        tmp_path / "avg",
        steps=20,
    )
    averaged = RepAdaptPolicy.from_pretrained(averaged_dir)
    off = load_with(averaged_dir, "--ema_decay=0")
    assert off.averaged is None
    torch.testing.assert_close(off.select_action(batch), averaged.select_action(batch), rtol=0, atol=0)
