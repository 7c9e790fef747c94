"""RepAdaptConfig: validation messages, defaults and (de)serialisation."""

import pytest
from lerobot.configs import NormalizationMode, PreTrainedConfig

from policies.repadapt.configuration_repadapt import RepAdaptConfig
from policies.repadapt.task_spec import TaskSpec


def spec(name: str = "pendulum", state_dim: int = 3) -> TaskSpec:
    return TaskSpec(
        name, state_dim, 1, ["s"] * state_dim, ["u"], [0.5] * state_dim, [2.0] * state_dim, [0.0], [1.0]
    )


@pytest.mark.parametrize("value", [-0.1, 1.5])
def test_review_prob_outside_the_unit_interval_is_refused(value):
    with pytest.raises(ValueError, match=r"`review_prob` must lie in \[0, 1\]"):
        RepAdaptConfig(device="cpu", review_prob=value)


def test_unknown_discriminator_input_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="`discriminator_input` must be one of .*'state_action'"):
        RepAdaptConfig(device="cpu", discriminator_input="state")


def test_lerobot_normalisation_of_state_must_stay_identity():
    mapping = {"STATE": NormalizationMode.MEAN_STD, "ACTION": NormalizationMode.IDENTITY}
    with pytest.raises(ValueError, match=r"`normalization_mapping\['STATE'\]` must be IDENTITY"):
        RepAdaptConfig(device="cpu", normalization_mapping=mapping)


def test_target_tasks_must_be_known_tasks():
    with pytest.raises(ValueError, match="`target_tasks` \\['cartpole'\\] are not among `tasks`"):
        RepAdaptConfig(device="cpu", tasks=[spec()], target_tasks=["cartpole"])


def test_paper_defaults():
    cfg = RepAdaptConfig(device="cpu")
    assert (cfg.embedding_dim, cfg.optimizer_lr, cfg.review_prob, cfg.source_noise_std) == (
        64,
        1e-4,
        0.1,
        1.0,
    )
    assert cfg.discriminator_input == "action"
    opt = cfg.get_optimizer_preset()
    assert (opt.type, opt.lr) == ("adam", 1e-4)


def test_tasks_round_trip_through_config_json(tmp_path):
    cfg = RepAdaptConfig(device="cpu", tasks=[spec(), spec("cartpole", 4)], target_tasks=["cartpole"])
    cfg._save_pretrained(tmp_path)
    loaded = PreTrainedConfig.from_pretrained(tmp_path, cli_overrides=["--review_prob=0.25"])
    assert isinstance(loaded, RepAdaptConfig)
    assert loaded.tasks == cfg.tasks and isinstance(loaded.tasks[0], TaskSpec)
    assert loaded.target_tasks == ["cartpole"] and loaded.source_tasks == ["pendulum"]
    assert loaded.review_prob == 0.25
    assert (loaded.max_state_dim, loaded.max_action_dim) == (4, 1)


@pytest.mark.parametrize("field", ["bc_weight", "contrastive_weight", "adversarial_weight"])
def test_negative_loss_weight_is_refused_naming_the_field(field):
    with pytest.raises(ValueError, match=f"`{field}` must be >= 0, got -1"):
        RepAdaptConfig(**{field: -1.0})
