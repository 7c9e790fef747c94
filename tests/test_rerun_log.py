"""eval.rerun_log: Rerun recordings of real (short) rollouts, read back with RrdReader."""

from __future__ import annotations

import io
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from PIL import Image
from rerun.experimental import RrdReader

from dataset_tools.tasks import get_task
from eval import rerun_log
from eval.rerun_log import RolloutRecorder, camera_entity, mujoco_handles, render_frame

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")


def read(path: Path) -> dict[str, dict[str, pa.Table]]:
    """recording id -> entity path -> the entity's rows (all chunks) as one table."""
    reader = RrdReader(path)
    out: dict[str, dict[str, pa.Table]] = {}
    for entry in reader.recordings():
        batches: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        for chunk in reader.store(store=entry).stream():
            batches[chunk.entity_path].append(chunk.to_record_batch())
        out[entry.recording_id] = {
            k: pa.concat_tables([pa.Table.from_batches([b]) for b in v], promote_options="permissive")
            for k, v in batches.items()
        }
    return out


def column(table: pa.Table, name: str) -> list:
    """Non-null values of a column (rows of other chunks, e.g. static ones, drop out)."""
    return [v for v in table.column(name).to_pylist() if v is not None] if name in table.column_names else []


def timed(table: pa.Table, component: str) -> tuple[list[int], list]:
    """(step, value) of the rows on the step timeline that hold ``component``."""
    steps, values = table.column("step").to_pylist(), table.column(component).to_pylist()
    pairs = [(s, v) for s, v in zip(steps, values, strict=True) if s is not None and v is not None]
    return [s for s, _ in pairs], [v for _, v in pairs]


def rollout(task_name: str, steps: int, seed: int, render_at: tuple[int, ...] = ()):
    """A real expert rollout cut at ``steps``: yields (step, obs, action, reward, success, frame, env)."""
    task = get_task(task_name)
    env = task.make_env(render_mode="rgb_array" if render_at else None)
    expert = task.make_expert(env)
    obs, _ = env.reset(seed=seed)
    success = False
    try:
        for step in range(steps):
            action = expert.act(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            success = success or bool(info["is_success"])
            frame = render_frame(task, env) if step in render_at else None
            yield step, obs, action, float(reward), success, frame, env
            obs = next_obs
            if terminated or truncated:
                break
    finally:
        env.close()


def test_pendulum_two_episodes_one_file(tmp_path):
    task = get_task("pendulum")
    path = tmp_path / "eval.rrd"
    rng = np.random.default_rng(0)
    means = {"pendulum": rng.normal(size=8), "cartpole": rng.normal(size=8)}
    zs = rng.normal(size=(50, 8))
    recorder = RolloutRecorder(path, task)
    expected_rewards = {}
    for episode, policy in enumerate(("repadapt", "expert")):
        recorder.start_episode(episode, seed=10 + episode, policy_name=policy, known_tasks=list(means))
        ret, rewards = 0.0, []
        for step, obs, action, reward, success, _, _ in rollout("pendulum", 50, seed=10 + episode):
            z = zs[step] if policy == "repadapt" else None
            recorder.log_step(step, obs, action, reward, success, z, means if z is not None else None)
            ret += reward
            rewards.append(reward)
        expected_rewards[episode] = rewards
        recorder.end_episode(
            {
                "seed": 10 + episode,
                "return": ret,
                "success": False,
                "length": 50,
                "policy": policy,
                "task": "pendulum",
            }
        )
    recorder.close()

    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.rrd"]  # no temporaries left
    reader = RrdReader(path)
    entries = reader.recordings()
    assert len(entries) == 2 and len({e.recording_id for e in entries}) == 2
    assert {e.application_id for e in entries} == {rerun_log.APPLICATION_ID}
    assert len(reader.blueprints()) >= 1

    recordings = read(path)
    by_episode = {}
    for tables in recordings.values():
        props = tables["/__properties/episode"]
        by_episode[column(props, "episode_index")[0][0]] = tables
    assert sorted(by_episode) == [0, 1]
    for episode, tables in by_episode.items():
        props = tables["/__properties/episode"]
        assert column(props, "seed")[0] == [10 + episode]
        assert column(props, "task")[0] == ["pendulum"]
        for entity, names, width in (
            ("/state", task.state_names, 3),
            ("/action", task.action_names, 1),
            ("/next.reward", ["reward"], 1),
            ("/next.success", ["success"], 1),
        ):
            steps, values = timed(tables[entity], "Scalars:scalars")
            assert steps == list(range(50)), entity
            assert all(len(v) == width for v in values), entity
            assert column(tables[entity], "SeriesLines:names") == [list(names)], entity
            times = [t for t in tables[entity].column("timestamp").to_pylist() if t is not None]
            assert [t.total_seconds() for t in times] == pytest.approx([s / task.fps for s in range(50)])
        _, rewards = timed(tables["/next.reward"], "Scalars:scalars")
        assert [r[0] for r in rewards] == pytest.approx(expected_rewards[episode])
        texts = column(tables["/summary"], "TextLog:text")
        assert len(texts) == 2 and texts[0][0].startswith("start") and "return" in texts[1][0]
        summary = tables["/__properties/summary"]
        assert column(summary, "length")[0] == [50]
        assert column(summary, "policy")[0] == [("repadapt", "expert")[episode]]
        assert not any(k.startswith("/scene") or k.startswith("/observation.images") for k in tables)

    # episode 0 (repadapt) carries the embedding: |z| and its cosine to each known task's mean
    tables = by_episode[0]
    steps, norms = timed(tables["/embedding/norm"], "Scalars:scalars")
    assert steps == list(range(50))
    assert [n[0] for n in norms] == pytest.approx(np.linalg.norm(zs, axis=1).tolist())
    steps, cosines = timed(tables["/embedding/cosine"], "Scalars:scalars")
    assert steps == list(range(50))
    assert column(tables["/embedding/cosine"], "SeriesLines:names") == [["pendulum", "cartpole"]]
    m = np.stack([means["pendulum"], means["cartpole"]])
    expected = (zs @ m.T) / np.linalg.norm(zs, axis=1, keepdims=True) / np.linalg.norm(m, axis=1)
    np.testing.assert_allclose(np.asarray(cosines), expected, rtol=1e-6)
    assert "/embedding/norm" not in by_episode[1]


def test_door_scene_replay_and_jpeg_frames(tmp_path):
    task = get_task("door")
    path = tmp_path / "door.rrd"
    with RolloutRecorder(path, task, render=True) as recorder:
        recorder.start_episode(0, seed=3, policy_name="expert")
        shapes = []
        for step, obs, action, reward, success, frame, env in rollout("door", 30, seed=3, render_at=(0, 15)):
            handles = mujoco_handles(env)
            assert handles is not None
            if frame is not None:
                shapes.append(frame.shape)
            recorder.log_step(step, obs, action, reward, success, frame=frame, mj_model_data=handles)
            last_door = handles[1].body("door").xpos.copy()
        recorder.end_episode(
            {"seed": 3, "return": 0.0, "success": success, "length": step + 1, "policy": "expert"}
        )
        nbody = handles[0].nbody

    (tables,) = read(path).values()
    assert timed(tables["/state"], "Scalars:scalars")[0] == list(range(30))
    assert len(timed(tables["/action"], "Scalars:scalars")[1][0]) == len(task.action_names)

    bodies = [k for k in tables if k.startswith("/scene/bodies/")]
    assert len(bodies) == nbody
    door_steps, poses = timed(tables["/scene/bodies/door"], "Transform3D:translation")
    assert sorted(set(door_steps)) == list(range(30))  # log_model also logs the reset pose at step 0
    assert len(poses[-1][0]) == 3
    np.testing.assert_allclose(poses[int(np.argmax(door_steps))][0], last_door, rtol=1e-6)
    assert any(k.startswith("/scene/visual_geometries/") for k in tables)

    camera = tables["/" + camera_entity(task)]
    steps, blobs = timed(camera, "EncodedImage:blob")
    assert steps == [0, 15]
    assert column(camera, "EncodedImage:media_type") == [["image/jpeg"]] * 2
    image = Image.open(io.BytesIO(bytes(blobs[0][0])))
    assert image.format == "JPEG" and (image.height, image.width, 3) == shapes[0]


def test_render_frame_metaworld_upright_without_shadows():
    task = get_task("window-open")
    env = task.make_env(render_mode="rgb_array")
    try:
        env.reset(seed=0)
        assert env.unwrapped.model.light_castshadow.any()
        frame = render_frame(task, env)
        assert not env.unwrapped.model.light_castshadow.any()
        np.testing.assert_array_equal(frame, np.asarray(env.render())[::-1])
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.flags.c_contiguous
        assert mujoco_handles(env) is not None
    finally:
        env.close()
    pendulum = get_task("pendulum").make_env()
    assert mujoco_handles(pendulum) is None
    pendulum.close()


def test_lifecycle_and_atomic_write(tmp_path, monkeypatch):
    task = get_task("pendulum")
    recorder = RolloutRecorder(tmp_path / "a.rrd", task)
    with pytest.raises(RuntimeError, match="start_episode"):
        recorder.log_step(0, np.zeros(3), np.zeros(1), 0.0, False)
    recorder.close()  # nothing recorded: no file
    assert list(tmp_path.iterdir()) == []

    # an episode left open is ended on close, marked interrupted
    recorder = RolloutRecorder(tmp_path / "b.rrd", task)
    recorder.start_episode(0, 0, "expert")
    for step in range(5):
        recorder.log_step(step, np.full(3, step), np.zeros(1), -1.0, False)
    recorder.close()
    recorder.close()
    (tables,) = read(tmp_path / "b.rrd").values()
    assert timed(tables["/state"], "Scalars:scalars")[0] == list(range(5))
    assert column(tables["/__properties/summary"], "interrupted")[0] == [True]

    # a failing merge leaves neither a partial file nor temporaries behind
    (tmp_path / "b.rrd").unlink()
    monkeypatch.setattr(rerun_log, "rerun_binary", lambda: "false")
    recorder = RolloutRecorder(tmp_path / "c.rrd", task)
    recorder.start_episode(0, 0, "expert")
    recorder.log_step(0, np.zeros(3), np.zeros(1), 0.0, False)
    recorder.end_episode({"seed": 0})
    with pytest.raises(subprocess.CalledProcessError):
        recorder.close()
    assert list(tmp_path.iterdir()) == []
