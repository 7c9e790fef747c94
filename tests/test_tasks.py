"""The registry's tasks run in their real simulators, with the right sizes, timing and experts."""

from __future__ import annotations

import numpy as np
import pytest

from dataset_tools.tasks import PAIRS, TASKS, get_task, run_episode

PAPER_SIZES = {  # Table 1 of the paper (CartPole with a continuous force), ours for Meta-World
    "pendulum": (3, 1),
    "cartpole": (4, 1),
    "window-open": (39, 4),
    "window-close": (39, 4),
    "door": (39, 28),
    "hammer": (46, 26),
}


@pytest.mark.parametrize("name", list(TASKS))
def test_task_sizes_timing_and_names_match_the_simulator(name):
    task = get_task(name)
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    assert (task.state_dim, task.action_dim) == PAPER_SIZES[name]
    assert obs.shape == (task.state_dim,)
    assert env.action_space.shape == (task.action_dim,)
    assert env.spec.max_episode_steps == task.episode_length
    dt = getattr(env.unwrapped, "dt", None) or env.unwrapped.tau  # CartPole calls it tau
    assert task.fps == round(1 / dt)
    if task.family == "adroit":
        model = env.unwrapped.model
        assert list(task.action_names) == [model.actuator(i).name for i in range(model.nu)]
    env.close()


@pytest.mark.parametrize("name", list(TASKS))
def test_expert_succeeds_and_episode_runs_full_length(name):
    task = get_task(name)
    env = task.make_env()
    expert = task.make_expert(env)
    rows, success = run_episode(env, expert.act, seed=7)
    assert success, f"the {name} expert failed on seed 7"
    assert len(rows) == task.episode_length
    assert rows[-1]["done"] and rows[-1]["success"]
    env.close()


@pytest.mark.parametrize("name", ["pendulum", "cartpole", "window-open", "door"])
def test_same_seed_same_episode_other_seed_other_start(name):
    task = get_task(name)
    env = task.make_env()
    first, _ = env.reset(seed=11)
    again, _ = env.reset(seed=11)
    other, _ = env.reset(seed=12)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    env.close()


def test_metaworld_seed_moves_the_objects():
    env = get_task("window-close").make_env()
    positions = {tuple(np.round(env.reset(seed=s)[0][4:7], 4)) for s in range(5)}
    assert len(positions) == 5
    env.close()


def test_pendulum_success_needs_the_last_50_steps_upright():
    task = get_task("pendulum")
    env = task.make_env()
    rows, success = run_episode(env, lambda obs: np.zeros(1, np.float32), seed=0)
    assert not success and not any(r["success"] for r in rows)


def test_cartpole_falls_without_a_controller_and_fails():
    env = get_task("cartpole").make_env()
    rows, success = run_episode(env, lambda obs: np.ones(1, np.float32), seed=0)
    assert not success and len(rows) < 500


def test_any_metaworld_v3_environment_with_a_scripted_policy_is_a_task():
    task = get_task("button-press-v3")
    env = task.make_env()
    rows, success = run_episode(env, task.make_expert(env).act, seed=3)
    assert success and task.state_dim == 39
    env.close()


def test_unknown_task_lists_the_valid_names():
    with pytest.raises(
        ValueError, match="unknown task 'pendulun'; valid names: pendulum, cartpole, window-open"
    ):
        get_task("pendulun")


def test_pairs_name_registry_tasks():
    assert all(s in TASKS and t in TASKS for s, t in PAIRS.values())


def test_expert_noise_changes_actions_but_negative_noise_is_refused():
    task = get_task("pendulum")
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    clean = task.make_expert(env).act(obs)
    noisy = task.make_expert(env, noise_std=0.2, seed=1).act(obs)
    assert not np.allclose(clean, noisy)
    with pytest.raises(ValueError, match="--expert_noise must be >= 0"):
        task.make_expert(env, noise_std=-0.1)
