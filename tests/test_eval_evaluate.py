"""evaluate(): real simulators, real LeRobot checkpoints, small sizes."""

from __future__ import annotations

import json
import sys
import types

import numpy as np
import pytest
from test_eval_support import demo_seeds_of, save_repadapt_checkpoint

from eval.evaluate import evaluate
from eval.metrics import EpisodeResult, deterioration, summarize
from eval.policy_loading import EvalPolicy
from eval.seeds import plan_seeds
from eval.simulators import NEW_EPISODE_OPTION, HoldAfterEpisodeEnd, make_task_env

METRICS_KEYS = {
    "task",
    "policy",
    "seed",
    "batch_size",
    "workers",
    "seeds",
    "num_episodes",
    "num_successes",
    "success_rate",
    "pc_success",
    "return_mean",
    "return_std",
    "episode_length_mean",
    "total_steps",
    "episodes",
    "rerun",
    "versions",
    "timing",
    "steps_per_s",
    "wall_time_s",
    "finished_at",
}


@pytest.fixture(scope="module")
def pendulum_root(recorded):
    return recorded("pendulum", 2)


@pytest.fixture(scope="module")
def pendulum_checkpoint(pendulum_root, tmp_path_factory):
    return save_repadapt_checkpoint(pendulum_root, tmp_path_factory.mktemp("ckpt") / "pretrained_model")


def test_expert_metrics_have_every_key_and_per_episode_rows(tmp_path):
    out = tmp_path / "metrics.json"
    metrics = evaluate(
        "expert:pendulum", "pendulum", num_episodes=3, seed=1000, batch_size=1, progress=False, output=out
    )
    assert METRICS_KEYS <= set(metrics)
    assert metrics["success_rate"] == 1.0 and metrics["num_successes"] == 3
    assert [e["seed"] for e in metrics["episodes"]] == [1000, 1001, 1002]
    assert all(e["length"] == 200 and e["success"] for e in metrics["episodes"])
    returns = [e["return"] for e in metrics["episodes"]]
    assert metrics["return_mean"] == pytest.approx(np.mean(returns))
    assert metrics["return_std"] == pytest.approx(np.std(returns))
    assert {"repadapt", "lerobot", "torch", "gymnasium", "mujoco"} <= set(metrics["versions"])
    assert json.loads(out.read_text())["episodes"] == metrics["episodes"]
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]  # no temporary file left


def test_async_batches_with_a_short_last_batch_match_one_env_seed_for_seed():
    one = evaluate("expert:pendulum", "pendulum", num_episodes=5, seed=7, batch_size=1, progress=False)
    batched = evaluate("expert:pendulum", "pendulum", num_episodes=5, seed=7, batch_size=3, progress=False)
    assert batched["episodes"] == one["episodes"]


def test_episodes_ending_at_different_times_are_masked_after_their_end():
    """CartPole terminates when the pole falls: a random-ish policy ends episodes at different steps."""

    class PushRight(EvalPolicy):
        name = "push-right"

        def act(self, states, task):
            return np.full((len(states), 1), 0.6, dtype=np.float32)

    one = evaluate(PushRight(), "cartpole", num_episodes=4, seed=0, batch_size=1, progress=False)
    many = evaluate(PushRight(), "cartpole", num_episodes=4, seed=0, batch_size=4, progress=False)
    lengths = [e["length"] for e in one["episodes"]]
    assert max(lengths) < 500 and len(set(lengths)) > 1
    assert many["episodes"] == one["episodes"]
    for e in one["episodes"]:  # CartPole's reward is +1 a step: the return counts the episode's steps only
        assert e["return"] == e["length"] and not e["success"]


def test_seeds_of_the_policys_demonstrations_are_skipped_and_reported(pendulum_root, pendulum_checkpoint):
    demo = demo_seeds_of(pendulum_root, "pendulum")
    metrics = evaluate(
        pendulum_checkpoint, "pendulum", num_episodes=3, seed=min(demo), batch_size=2, progress=False
    )
    used = [e["seed"] for e in metrics["episodes"]]
    assert not set(used) & set(demo)
    assert metrics["seeds"]["skipped_demo_seeds"] == sorted(demo)
    assert metrics["seeds"]["demo_seed_sources"] == ["policy config"]
    assert metrics["policy"]["type"] == "repadapt" and metrics["policy"]["known_tasks"] == ["pendulum"]


def test_dataset_root_and_demo_seeds_are_skipped_for_an_expert(pendulum_root):
    demo = demo_seeds_of(pendulum_root, "pendulum")
    metrics = evaluate(
        "expert:pendulum",
        "pendulum",
        num_episodes=2,
        seed=0,
        batch_size=1,
        progress=False,
        dataset_root=pendulum_root,
        demo_seeds=[max(demo) + 1],
    )
    assert [e["seed"] for e in metrics["episodes"]] == [max(demo) + 2, max(demo) + 3]
    assert metrics["seeds"]["demo_seed_sources"] == [f"dataset {pendulum_root}", "--demo_seeds"]


def test_an_in_memory_policy_object_evaluates_like_its_checkpoint(pendulum_checkpoint):
    from policies.repadapt.modeling_repadapt import RepAdaptPolicy

    policy = RepAdaptPolicy.from_pretrained(pendulum_checkpoint)
    from_dir = evaluate(pendulum_checkpoint, "pendulum", num_episodes=2, batch_size=2, progress=False)
    in_memory = evaluate(policy, "pendulum", num_episodes=2, batch_size=2, progress=False)
    assert in_memory["episodes"] == from_dir["episodes"]


class _FakeRecorder:
    """Stands in for eval.rerun_log.RolloutRecorder and keeps every call."""

    instances: list = []

    def __init__(self, path, task, render=False):
        self.path, self.task, self.render = path, task, render
        self.calls: list[tuple] = []
        _FakeRecorder.instances.append(self)

    def start_episode(self, *args):
        self.calls.append(("start", args))

    def log_step(self, step, **kwargs):
        self.calls.append(("step", step, kwargs))

    def end_episode(self, summary):
        self.calls.append(("end", summary))

    def close(self):
        self.calls.append(("close",))


def test_recorded_episodes_log_embeddings_task_means_frames_and_count_in_metrics(
    pendulum_checkpoint, tmp_path, monkeypatch
):
    monkeypatch.setitem(sys.modules, "eval.rerun_log", types.SimpleNamespace(RolloutRecorder=_FakeRecorder))
    _FakeRecorder.instances.clear()
    metrics = evaluate(
        pendulum_checkpoint,
        "pendulum",
        num_episodes=3,
        batch_size=2,
        progress=False,
        rerun_path=tmp_path / "r.rrd",
        rerun_episodes=1,
        render=True,
    )
    (rec,) = _FakeRecorder.instances
    kinds = [c[0] for c in rec.calls]
    assert kinds[0] == "start" and kinds[-2:] == ["end", "close"] and kinds.count("step") == 200
    episode_index, seed, policy_name, known = rec.calls[0][1]
    assert (episode_index, seed, known) == (0, metrics["episodes"][0]["seed"], ["pendulum"])
    step = rec.calls[1][2]
    assert step["embedding"].shape == (64,)
    assert set(step["task_means"]) == {"pendulum"} and step["task_means"]["pendulum"].shape == (64,)
    assert step["frame"].ndim == 3 and step["frame"].dtype == np.uint8 and step["frame"].std() > 0
    assert step["mj_model_data"] is None  # pendulum is not a MuJoCo task
    assert rec.calls[-2][1] == metrics["episodes"][0]
    assert metrics["rerun"] == {"path": str(tmp_path / "r.rrd"), "episodes": 1, "render": True}
    assert metrics["num_episodes"] == 3


def test_recorded_mujoco_episode_gets_the_model_and_the_pose_it_acted_in(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "eval.rerun_log", types.SimpleNamespace(RolloutRecorder=_FakeRecorder))
    _FakeRecorder.instances.clear()
    evaluate(
        "expert:door",
        "door",
        num_episodes=1,
        batch_size=1,
        progress=False,
        rerun_path=tmp_path / "r.rrd",
        rerun_episodes=1,
    )
    steps = [c for c in _FakeRecorder.instances[0].calls if c[0] == "step"]
    model, data = steps[0][2]["mj_model_data"]
    assert model.nbody > 1 and data is not steps[1][2]["mj_model_data"][1]
    assert steps[0][2]["embedding"] is None and steps[0][2]["task_means"] is None


def test_real_rerun_file_is_written_for_recorded_episodes(pendulum_checkpoint, tmp_path):
    pytest.importorskip("eval.rerun_log")
    path = tmp_path / "rollouts.rrd"
    evaluate(
        pendulum_checkpoint,
        "pendulum",
        num_episodes=1,
        batch_size=1,
        progress=False,
        rerun_path=path,
        rerun_episodes=1,
    )
    assert path.is_file() and path.stat().st_size > 0


def test_hold_after_episode_end_replays_the_end_until_a_new_episode():
    env = HoldAfterEpisodeEnd(make_task_env("cartpole"))
    env.reset(seed=0)
    while True:
        obs, reward, terminated, truncated, _ = env.step(np.array([1.0], dtype=np.float32))
        if terminated or truncated:
            break
    again = env.step(np.array([1.0], dtype=np.float32))
    assert np.array_equal(again[0], obs) and again[1] == 0.0 and again[2]
    assert np.array_equal(env.reset()[0], obs)  # an autoreset does not start an episode
    fresh, _ = env.reset(seed=0, options={NEW_EPISODE_OPTION: True})
    assert not env.is_held and not np.array_equal(fresh, obs)


def test_new_episode_option_is_lerobots_new_rollout_option():
    from lerobot.envs.utils import NEW_ROLLOUT_OPTION

    assert NEW_EPISODE_OPTION == NEW_ROLLOUT_OPTION


def test_seed_plan_skips_demo_seeds_and_keeps_the_count():
    plan = plan_seeds(3, 4, demo_seeds=[4, 5, 9], sources=["x"])
    assert plan.seeds == [3, 6, 7, 8] and plan.skipped == [4, 5]


def test_deterioration_is_points_and_relative_for_success_and_return():
    before = {"task": "door", **summarize([EpisodeResult(0, 100.0, True, 5)] * 4)}
    after = {
        "task": "door",
        **summarize([EpisodeResult(0, 100.0, True, 5)] * 3 + [EpisodeResult(1, 20.0, False, 5)]),
    }
    d = deterioration(before, after)
    assert d["success_points"] == pytest.approx(25.0) and d["success_relative"] == pytest.approx(0.25)
    assert d["return_drop"] == pytest.approx(20.0) and d["return_relative"] == pytest.approx(0.2)


def test_envs_are_spread_evenly_over_at_most_one_worker_per_core():
    from eval.env_groups import group_layout

    assert group_layout(1) == (0, 1)  # in-process
    assert group_layout(8, workers=2) == (2, 4)
    assert group_layout(5, workers=2) == (2, 3)  # one spare env
    assert group_layout(3, workers=8) == (3, 1)


def test_uneven_groups_with_a_spare_env_give_the_same_episodes():
    one = evaluate("expert:pendulum", "pendulum", num_episodes=5, seed=3, batch_size=1, progress=False)
    grouped = evaluate(
        "expert:pendulum", "pendulum", num_episodes=5, seed=3, batch_size=5, workers=2, progress=False
    )
    assert grouped["workers"] == 2 and grouped["episodes"] == one["episodes"]
