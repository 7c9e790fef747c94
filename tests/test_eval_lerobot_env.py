"""The ``repadapt`` LeRobot env plugin, run through LeRobot's own ``lerobot-eval``."""

from __future__ import annotations

import json
import sys

import av
import gymnasium as gym
import numpy as np
import pytest
from test_eval_support import save_repadapt_checkpoint

import eval.lerobot_env  # noqa: F401  (registers --env.type=repadapt)
from eval.evaluate import evaluate
from eval.lerobot_env import RepAdaptEnvConfig
from eval.simulators import lerobot_env_factory


@pytest.fixture(scope="module")
def pendulum_root(recorded):
    return recorded("pendulum", 2)


@pytest.fixture(scope="module")
def checkpoint(pendulum_root, tmp_path_factory):
    return save_repadapt_checkpoint(pendulum_root, tmp_path_factory.mktemp("ckpt") / "pretrained_model")


@pytest.fixture(scope="module")
def act_checkpoint(pendulum_root, tmp_path_factory):
    """A small LeRobot ACT that reads the state copied to observation.environment_state."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    meta = LeRobotDatasetMetadata("local/pendulum", root=pendulum_root)
    state = PolicyFeature(type=FeatureType.STATE, shape=(3,))
    config = ACTConfig(
        device="cpu",
        push_to_hub=False,
        chunk_size=5,
        n_action_steps=5,
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        use_vae=False,
        input_features={
            "observation.state": state,
            "observation.environment_state": PolicyFeature(type=FeatureType.ENV, shape=(3,)),
        },
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(1,))},
    )
    stats = {**meta.stats, "observation.environment_state": meta.stats["observation.state"]}
    out = tmp_path_factory.mktemp("act") / "pretrained_model"
    ACTPolicy(config).save_pretrained(out)
    for processor in make_pre_post_processors(config, dataset_stats=stats):
        processor.save_pretrained(out)
    return out


def _lerobot_eval(monkeypatch, argv: list[str]) -> None:
    from lerobot.scripts.lerobot_eval import main

    monkeypatch.setattr(sys, "argv", ["lerobot-eval", *argv])
    main()


def _first_frame(path) -> np.ndarray:
    with av.open(str(path)) as container:
        return next(container.decode(video=0)).to_ndarray(format="rgb24")


def test_lerobot_eval_runs_a_repadapt_checkpoint_with_real_videos(checkpoint, tmp_path, monkeypatch):
    out = tmp_path / "eval"
    _lerobot_eval(
        monkeypatch,
        [
            f"--policy.path={checkpoint}",
            "--env.type=repadapt",
            "--env.task=pendulum",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--policy.device=cpu",
            f"--output_dir={out}",
            "--seed=1000",
        ],
    )
    overall = json.loads((out / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2 and len(overall["video_paths"]) == 2
    for path in overall["video_paths"]:
        frame = _first_frame(path)
        assert frame.shape[0] >= 64 and frame.std() > 1.0  # a real picture, not a blank
    ours = evaluate(checkpoint, "pendulum", num_episodes=2, seed=1000, batch_size=2, progress=False)
    per_task = json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
    assert per_task["sum_rewards"] == pytest.approx([e["return"] for e in ours["episodes"]], rel=1e-5)
    assert per_task["successes"] == [e["success"] for e in ours["episodes"]]


def test_lerobot_eval_runs_act_on_the_environment_state_copy(act_checkpoint, tmp_path, monkeypatch):
    out = tmp_path / "eval"
    _lerobot_eval(
        monkeypatch,
        [
            f"--policy.path={act_checkpoint}",
            "--env.type=repadapt",
            "--env.task=pendulum",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={out}",
        ],
    )
    assert json.loads((out / "eval_info.json").read_text())["overall"]["n_episodes"] == 1


def test_repadapt_eval_evaluates_a_lerobot_act_checkpoint(act_checkpoint):
    metrics = evaluate(act_checkpoint, "pendulum", num_episodes=2, batch_size=2, progress=False)
    assert metrics["policy"]["type"] == "act" and metrics["num_episodes"] == 2
    assert all(e["length"] == 200 for e in metrics["episodes"])


def test_act_checkpoint_with_another_state_size_is_refused(act_checkpoint):
    from eval.errors import EvalInputError

    with pytest.raises(EvalInputError, match=r"expects observation.state of shape \(3,\).*door"):
        evaluate(act_checkpoint, "door", num_episodes=1, progress=False)


def test_env_gives_state_keys_task_string_success_and_upright_frames():
    env = lerobot_env_factory("window-open")()
    obs, _ = env.reset(seed=0, options={"lerobot_new_rollout": True})
    assert set(obs) == {"agent_pos", "environment_state"} and obs["agent_pos"].dtype == np.float32
    assert env.get_wrapper_attr("task_description") == "window-open" == env.get_wrapper_attr("task")
    assert env.get_wrapper_attr("_max_episode_steps") == 500 and env.metadata["render_fps"] == 80
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["is_success"] is False
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and frame.std() > 1.0
    assert env.unwrapped.model.light_castshadow.sum() == 0
    env.close()


def test_env_config_takes_sizes_and_fps_from_the_registry():
    config = RepAdaptEnvConfig(task="door")
    assert config.type == "repadapt" and config.fps == 100 and config.episode_length == 200
    assert config.features["agent_pos"].shape == (39,) and config.features["action"].shape == (28,)
    assert config.features_map["environment_state"] == "observation.environment_state"
    plain = RepAdaptEnvConfig(task="pendulum", environment_state=False)
    assert "environment_state" not in plain.features
    vec = plain.create_envs(n_envs=1)["pendulum"][0]
    assert isinstance(vec, gym.vector.SyncVectorEnv) and list(vec.call("task")) == ["pendulum"]
    vec.close()


def test_env_config_refuses_an_unknown_task():
    with pytest.raises(ValueError, match="unknown task 'flying'"):
        RepAdaptEnvConfig(task="flying")


def test_vector_env_reports_the_registry_success_at_the_episode_end_as_lerobot_reads_it():
    from eval.policy_loading import load_policy

    expert = load_policy("expert:pendulum")
    vec = RepAdaptEnvConfig(task="pendulum", environment_state=False).create_envs(n_envs=1)["pendulum"][0]
    obs, _ = vec.reset(seed=[1000], options={"lerobot_new_rollout": True})
    for _ in range(200):
        obs, reward, terminated, truncated, info = vec.step(expert.act(obs["agent_pos"], "pendulum"))
        if truncated[0] or terminated[0]:
            break
    assert truncated[0] and info["final_info"]["is_success"][0]  # where lerobot_eval.rollout looks
    held = vec.step(expert.act(obs["agent_pos"], "pendulum"))
    assert held[1][0] == 0.0  # a finished sub-env replays its end with reward 0 (no new episode)
    vec.close()
