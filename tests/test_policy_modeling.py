"""RepAdaptPolicy: task handling, padding, save/load and the adaptation invariant."""

import json
import shutil

import pytest
import torch
from lerobot.configs import PreTrainedConfig
from lerobot.configs.default import DatasetConfig
from lerobot.configs.train import TrainPipelineConfig
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies import make_policy, make_pre_post_processors
from policy_fixtures import make_merged_dataset, make_pendulum_dataset, make_three_task_dataset

from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.modeling_repadapt import RepAdaptPolicy
from policies.repadapt.networks import RepAdaptNetworks, pad_state_dict_to
from policies.repadapt.task_spec import TaskSpec

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("datasets")
    pendulum, pendulum_specs = make_pendulum_dataset(root / "pendulum")
    # the merged dataset's pendulum has other episodes, hence other statistics
    merged, merged_specs = make_merged_dataset(root / "merged", n_pendulum=2, n_cartpole=2)
    three, _ = make_three_task_dataset(root / "three")
    return {
        "pendulum": LeRobotDatasetMetadata("local/pendulum", root=pendulum),
        "merged": LeRobotDatasetMetadata("local/merged", root=merged),
        "three": LeRobotDatasetMetadata("local/three", root=three),
        "pendulum_specs": pendulum_specs,
        "merged_specs": merged_specs,
        "root": root,
    }


def new_policy(meta, **overrides) -> RepAdaptPolicy:
    torch.manual_seed(0)
    cfg = RepAdaptConfig(device="cpu", hidden_dim=32, **overrides)
    return make_policy(cfg, ds_meta=meta)


def adapt_from(checkpoint, meta) -> RepAdaptPolicy:
    """What lerobot-train does with --policy.path=<checkpoint> on the dataset of ``meta``."""
    cfg = PreTrainedConfig.from_pretrained(checkpoint)
    cfg.pretrained_path = checkpoint
    return make_policy(cfg, ds_meta=meta)


# Zero-padded input columns add exact zeros, but a wider matmul may sum in another order: the
# grown policy's actions match the old one's to float32 rounding (seen: <= 1e-8), not bit for bit.
SAME_UP_TO_ROUNDING = {"rtol": 0.0, "atol": 1e-6}


def pendulum_states(n: int = 16, width: int = 3) -> torch.Tensor:
    gen = torch.Generator().manual_seed(5)
    states = torch.zeros(n, width)
    states[:, :3] = torch.randn(n, 3, generator=gen)
    return states


def test_new_policy_on_one_task_learns_it_as_source(datasets):
    policy = new_policy(datasets["pendulum"])
    assert policy.config.task_names == ["pendulum"]
    assert policy.config.target_tasks == []
    assert policy.config.tasks[0] == datasets["pendulum_specs"]["pendulum"]


def test_new_policy_on_two_tasks_trains_jointly_without_targets(datasets):
    policy = new_policy(datasets["merged"])
    assert policy.config.task_names == ["pendulum", "cartpole"]
    assert policy.config.target_tasks == []
    loss, logs = policy.forward(batch_of(datasets["merged"], 32))
    assert "branch" not in logs and loss.requires_grad


def test_dataset_without_task_file_is_refused(datasets, tmp_path):
    copy = tmp_path / "plain"
    shutil.copytree(datasets["pendulum"].root, copy)
    (copy / "meta" / "repadapt_tasks.json").unlink()
    meta = LeRobotDatasetMetadata("local/plain", root=copy)
    with pytest.raises(FileNotFoundError, match="repadapt_tasks.json is missing"):
        new_policy(meta)


def test_policy_without_any_task_is_refused():
    cfg = RepAdaptConfig(device="cpu", **features(3, 1))
    with pytest.raises(ValueError, match="knows no task"):
        RepAdaptPolicy(cfg)


def batch_of(meta, n: int, start: int = 0) -> dict:
    ds = LeRobotDataset(meta.repo_id, root=meta.root)
    step = max(1, len(ds) // n)
    return torch.utils.data.default_collate([ds[(start + i * step) % len(ds)] for i in range(n)])


def test_forward_logs_every_loss_term(datasets):
    _, logs = new_policy(datasets["pendulum"]).forward(batch_of(datasets["pendulum"], 16))
    assert set(logs) == {"loss_E", "loss_G", "loss_D", "loss_bc", "d_accuracy"}
    assert all(isinstance(v, float) for v in logs.values())


def test_forward_gives_the_same_loss_on_raw_and_preprocessed_batches(datasets):
    policy = new_policy(datasets["pendulum"])
    pre, _ = make_pre_post_processors(policy.config, dataset_stats=datasets["pendulum"].stats)
    batch = batch_of(datasets["pendulum"], 16)
    torch.manual_seed(1)
    raw, _ = policy.forward(batch)
    torch.manual_seed(1)
    processed, _ = policy.forward(pre(dict(batch)))
    assert raw.item() == pytest.approx(processed.item(), rel=1e-6)


def test_unknown_task_in_batch_is_refused(datasets):
    policy = new_policy(datasets["pendulum"])
    with pytest.raises(ValueError, match="task 'cartpole' in the batch is not one this policy knows"):
        policy.select_action({"observation.state": torch.zeros(2, 3), "task": ["pendulum", "cartpole"]})


def test_batch_without_task_strings_uses_the_only_task_or_the_state_width(datasets):
    single = new_policy(datasets["pendulum"])
    assert single.select_action({"observation.state": torch.zeros(2, 3)}).shape == (2, 1)
    specs = [
        TaskSpec("a", 3, 1, ["x"] * 3, ["u"], [0.0] * 3, [1.0] * 3, [0.0], [1.0]),
        TaskSpec("b", 4, 2, ["x"] * 4, ["u"] * 2, [0.0] * 4, [1.0] * 4, [0.0] * 2, [1.0] * 2),
    ]
    two = RepAdaptPolicy(RepAdaptConfig(device="cpu", tasks=specs, **features(4, 2)))
    assert two.select_action({"observation.state": torch.zeros(2, 4)}).shape == (2, 2)
    with pytest.raises(ValueError, match="state width 5 does not identify"):
        two.select_action({"observation.state": torch.zeros(2, 5)})


def features(state_dim: int, action_dim: int) -> dict:
    from lerobot.configs.types import FeatureType, PolicyFeature

    return {
        "input_features": {"observation.state": PolicyFeature(FeatureType.STATE, (state_dim,))},
        "output_features": {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))},
    }


def test_each_sample_is_normalised_with_its_own_tasks_statistics_and_padded(datasets):
    policy = new_policy(datasets["merged"], state_normalization="per_task")
    specs = {t.name: t for t in policy.config.tasks}
    state = torch.tensor([[1.0, 2.0, 3.0, 0.0], [1.0, 2.0, 3.0, 4.0]])
    ids = policy.task_ids(["pendulum", "cartpole"], 2, 4)
    norm, mask = policy.normalize_state(state, ids)
    p, c = specs["pendulum"], specs["cartpole"]
    clip = policy.config.state_clip
    want_p = (torch.tensor([1.0, 2.0, 3.0]) - torch.tensor(p.state_mean)) / torch.tensor(p.state_std)
    want_c = (torch.tensor([1.0, 2.0, 3.0, 4.0]) - torch.tensor(c.state_mean)) / torch.tensor(c.state_std)
    want_p, want_c = want_p.clamp(-clip, clip), want_c.clamp(-clip, clip)
    torch.testing.assert_close(norm[0, :3], want_p)
    assert norm[0, 3] == 0 and mask[0].tolist() == [1, 1, 1, 0]
    torch.testing.assert_close(norm[1], want_c)


def test_a_nearly_constant_feature_is_divided_by_the_floor_and_far_states_are_clipped(datasets):
    policy = new_policy(datasets["pendulum"], state_std_floor=0.5, state_clip=3.0)
    spec = policy.config.tasks[0]
    ids = policy.task_ids("pendulum", 1, 3)
    torch.testing.assert_close(
        policy.state_std[0, :3], torch.tensor(spec.state_std).clamp(min=0.5), check_dtype=False
    )
    far = torch.tensor([spec.state_mean]) + 100.0
    norm, _ = policy.normalize_state(far, ids)
    assert norm.tolist() == [[3.0, 3.0, 3.0]]
    with pytest.raises(ValueError, match="state_clip"):
        new_policy(datasets["pendulum"], state_clip=0.0)


def test_select_action_unnormalises_and_cuts_to_the_tasks_action_dim(datasets):
    policy = new_policy(datasets["three"])  # pendulum 3/1, cartpole 4/1, reacher 5/2
    reacher = policy.config.tasks[2]
    states = torch.randn(4, 5)
    out = policy.select_action({"observation.state": states, "task": ["reacher"] * 4})
    ids = policy.task_ids(["reacher"] * 4, 4, 5)
    norm, _ = policy.normalize_state(states, ids)
    raw = policy.model.act(norm) * torch.tensor(reacher.action_std) + torch.tensor(reacher.action_mean)
    torch.testing.assert_close(out, raw)
    pend = policy.select_action({"observation.state": pendulum_states(4), "task": "pendulum"})
    assert pend.shape == (4, 1)
    chunk = policy.predict_action_chunk(
        {"observation.state": pendulum_states(4, 5), "task": ["pendulum"] * 4}
    )
    assert chunk.shape == (4, 1, 1)


def test_embed_returns_one_embedding_per_state(datasets):
    policy = new_policy(datasets["merged"], embedding_dim=16)
    z = policy.embed(torch.randn(6, 4), ["pendulum"] * 3 + ["cartpole"] * 3)
    assert z.shape == (6, 16) and not z.requires_grad


def test_save_and_load_round_trip_keeps_tasks_and_actions(datasets, tmp_path):
    policy = new_policy(datasets["merged"])
    policy.save_pretrained(tmp_path / "ckpt")
    saved = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert [t["name"] for t in saved["tasks"]] == ["pendulum", "cartpole"]
    assert saved["tasks"][1]["state_mean"] == policy.config.tasks[1].state_mean
    loaded = RepAdaptPolicy.from_pretrained(tmp_path / "ckpt")
    assert loaded.config.tasks == policy.config.tasks
    batch = {"observation.state": torch.randn(5, 4), "task": ["cartpole"] * 5}
    torch.testing.assert_close(loaded.select_action(batch), policy.select_action(batch), rtol=0, atol=0)


def test_train_config_json_round_trips_the_tasks(datasets, tmp_path):
    policy = new_policy(datasets["merged"])
    cfg = TrainPipelineConfig(dataset=DatasetConfig(repo_id="local/merged"), policy=policy.config)
    cfg.save_pretrained(tmp_path)
    loaded = TrainPipelineConfig.from_pretrained(tmp_path / "train_config.json")
    assert loaded.policy.tasks == policy.config.tasks
    assert loaded.policy.target_tasks == policy.config.target_tasks


def test_padded_state_dict_keeps_outputs_on_zero_padded_inputs():
    torch.manual_seed(0)
    small = RepAdaptNetworks(3, 1, 8, 16, 2, discriminator_uses_state=True)
    big = RepAdaptNetworks(5, 2, 8, 16, 2, discriminator_uses_state=True)
    big.load_state_dict(pad_state_dict_to(big.state_dict(), small.state_dict()))
    s = torch.randn(7, 3)
    s_big = torch.nn.functional.pad(s, (0, 2))
    torch.testing.assert_close(big.encoder(s_big), small.encoder(s))
    a_big = big.act(s_big)
    torch.testing.assert_close(a_big[:, :1], small.act(s))
    assert torch.all(a_big[:, 1] == 0)
    a = torch.randn(7, 1)
    torch.testing.assert_close(
        big.discriminator(torch.nn.functional.pad(a, (0, 1)), s_big), small.discriminator(a, s)
    )


def test_padded_state_dict_refuses_to_shrink():
    big = RepAdaptNetworks(5, 2, 8, 16, 2, discriminator_uses_state=False)
    other = RepAdaptNetworks(3, 1, 8, 32, 2, discriminator_uses_state=False)
    with pytest.raises(ValueError, match="can only grow"):
        pad_state_dict_to(other.state_dict(), big.state_dict())


def test_adaptation_starts_from_exactly_the_source_policys_actions(datasets, tmp_path):
    source = new_policy(datasets["pendulum"])
    source.save_pretrained(tmp_path / "source")
    adapted = adapt_from(tmp_path / "source", datasets["merged"])
    assert adapted.config.task_names == ["pendulum", "cartpole"]
    assert adapted.config.target_tasks == ["cartpole"]
    assert adapted.config.source_tasks == ["pendulum"]
    assert adapted.config.max_state_dim == 4
    # the source statistics survive although the merged dataset's pendulum differs
    assert adapted.config.tasks[0] == datasets["pendulum_specs"]["pendulum"]
    assert adapted.config.tasks[0] != datasets["merged_specs"]["pendulum"]
    states = pendulum_states()
    want = source.select_action({"observation.state": states, "task": ["pendulum"] * 16})
    for width in (3, 4):
        batch = {"observation.state": pendulum_states(16, width), "task": ["pendulum"] * 16}
        torch.testing.assert_close(adapted.select_action(batch), want, **SAME_UP_TO_ROUNDING)
    assert adapted.select_action({"observation.state": torch.randn(3, 4), "task": "cartpole"}).shape == (3, 1)


def test_adaptation_forward_reviews_with_frequency_lambda(datasets, tmp_path):
    source = new_policy(datasets["pendulum"])
    source.save_pretrained(tmp_path / "source")
    cfg = PreTrainedConfig.from_pretrained(tmp_path / "source", cli_overrides=["--review_prob=0.3"])
    cfg.pretrained_path = tmp_path / "source"
    adapted = make_policy(cfg, ds_meta=datasets["merged"])
    batch = batch_of(datasets["merged"], 16)
    torch.manual_seed(0)
    branches = [adapted.forward(batch)[1]["branch"] for _ in range(300)]
    assert sum(branches) / len(branches) == pytest.approx(0.3, abs=0.08)


def test_policy_keeps_adapting_to_a_third_task(datasets, tmp_path):
    source = new_policy(datasets["pendulum"])
    source.save_pretrained(tmp_path / "source")
    second = adapt_from(tmp_path / "source", datasets["merged"])
    second.save_pretrained(tmp_path / "second")
    third = adapt_from(tmp_path / "second", datasets["three"])
    assert third.config.target_tasks == ["reacher"]
    assert third.config.source_tasks == ["pendulum", "cartpole"]
    assert (third.config.max_state_dim, third.config.max_action_dim) == (5, 2)
    for task, width in (("pendulum", 3), ("cartpole", 4)):
        batch = {"observation.state": torch.randn(6, width), "task": [task] * 6}
        torch.testing.assert_close(
            third.select_action(batch), second.select_action(batch), **SAME_UP_TO_ROUNDING
        )
    assert third.select_action({"observation.state": torch.randn(2, 5), "task": "reacher"}).shape == (2, 2)
    # resuming on the same dataset keeps the target
    third.save_pretrained(tmp_path / "third")
    again = adapt_from(tmp_path / "third", datasets["three"])
    assert again.config.target_tasks == ["reacher"]


@pytest.mark.parametrize("schedule, want", [("shared", 0.3), ("per_task", 0.6 / (0.6 + 0.7))])
def test_third_task_reviews_the_two_known_tasks_by_the_schedule(datasets, tmp_path, schedule, want):
    """Two known tasks: "shared" reviews with lambda, "per_task" with 2 lambda / (2 lambda + 1 - lambda)."""
    source = new_policy(datasets["pendulum"], review_schedule=schedule)
    source.save_pretrained(tmp_path / "source")
    adapt_from(tmp_path / "source", datasets["merged"]).save_pretrained(tmp_path / "second")
    cfg = PreTrainedConfig.from_pretrained(tmp_path / "second", cli_overrides=["--review_prob=0.3"])
    cfg.pretrained_path = tmp_path / "second"
    third = make_policy(cfg, ds_meta=datasets["three"])
    assert third.config.review_schedule == schedule
    batch = batch_of(datasets["three"], 16)
    torch.manual_seed(0)
    branches = [third.forward(batch)[1]["branch"] for _ in range(400)]
    assert sum(branches) / len(branches) == pytest.approx(want, abs=0.07)


def test_unknown_review_schedule_is_refused_naming_the_choices():
    match = r"`review_schedule` must be one of \('shared', 'per_task'\), got 'x'"
    with pytest.raises(ValueError, match=match):
        RepAdaptConfig(review_schedule="x")


def test_first_task_normalisation_keeps_the_source_and_scales_later_tasks_by_it(datasets, tmp_path):
    source = new_policy(datasets["pendulum"], state_normalization="first_task")
    source.save_pretrained(tmp_path / "source")
    adapted = adapt_from(tmp_path / "source", datasets["merged"])
    assert adapted.config.state_normalization == "first_task"
    want = source.select_action({"observation.state": pendulum_states(), "task": ["pendulum"] * 16})
    got = adapted.select_action({"observation.state": pendulum_states(), "task": ["pendulum"] * 16})
    torch.testing.assert_close(got, want, **SAME_UP_TO_ROUNDING)
    pendulum, cartpole = adapted.config.tasks
    ids = adapted.task_ids(["cartpole"], 1, 4)
    mean = torch.tensor(pendulum.state_mean + cartpole.state_mean[3:])
    std = torch.tensor(pendulum.state_std + cartpole.state_std[3:])
    state = (mean + 0.5 * std)[None]
    normalised, _ = adapted.normalize_state(state, ids)
    torch.testing.assert_close(normalised[0], (state[0] - mean) / std)


def test_unknown_state_normalisation_is_refused_naming_the_choices():
    match = r"`state_normalization` must be one of \('per_task', 'first_task'\)"
    with pytest.raises(ValueError, match=match):
        RepAdaptConfig(state_normalization="global")
