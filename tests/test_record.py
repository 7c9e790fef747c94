"""Recording: real simulators into real LeRobot datasets, loaded back by LeRobot's own tools."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from dataset_tools.dataset_io import load_frames
from dataset_tools.record import record_dataset
from policies.repadapt.task_spec import read_task_specs

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "dataset_tools.cli"]


def test_recorded_dataset_loads_with_lerobot_with_names_and_task(recorded):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = recorded("door", 2)
    dataset = LeRobotDataset("local/door", root=root)
    assert dataset.num_episodes == 2 and len(dataset) == 400
    frame = dataset[0]
    assert frame["observation.state"].shape == (39,) and frame["observation.state"].dtype == torch.float32
    assert frame["action"].shape == (28,) and frame["action"].dtype == torch.float32
    assert frame["task"] == "door"
    features = dataset.meta.features
    assert features["action"]["names"][:2] == ["A_ARTz", "A_ARRx"]
    for key in ("next.reward", "next.success", "next.done"):
        assert key in features
    last = dataset[399]
    assert bool(last["next.done"]) and bool(last["next.success"])


def test_task_file_records_sizes_statistics_and_seeds(recorded):
    root = recorded("pendulum", 3)
    spec = read_task_specs(root)["pendulum"]
    frames = load_frames("local/pendulum", root)
    assert (spec.state_dim, spec.action_dim) == (3, 1)
    assert spec.seeds == [0, 1, 2]
    np.testing.assert_allclose(spec.state_mean, frames.state.mean(0), rtol=1e-5)
    assert spec.state_names == ["cos_theta", "sin_theta", "theta_dot"]


def test_same_seed_gives_the_same_data(tmp_path):
    a = record_dataset("cartpole", 2, "local/a", tmp_path / "a", seed=5, expert_noise=0.1, progress=False)
    b = record_dataset("cartpole", 2, "local/b", tmp_path / "b", seed=5, expert_noise=0.1, progress=False)
    fa, fb = load_frames("local/a", a.root), load_frames("local/b", b.root)
    np.testing.assert_array_equal(fa.state, fb.state)
    np.testing.assert_array_equal(fa.action, fb.action)


def test_failed_episodes_are_dropped_unless_kept(tmp_path):
    # A pendulum expert drowned in noise fails most episodes.
    kept = record_dataset(
        "pendulum", 3, "local/p", tmp_path / "all", expert_noise=3.0, keep_failures=True, progress=False
    )
    assert kept.attempted == 3 and kept.successes < 3
    with pytest.raises(RuntimeError, match=r"succeeded in \d+ of 4 episodes.*--keep_failures=true"):
        record_dataset(
            "pendulum", 3, "local/p", tmp_path / "only", expert_noise=3.0, max_attempts=4, progress=False
        )
    assert not (tmp_path / "only").exists()


def test_existing_root_is_refused_unless_overwrite(recorded, tmp_path):
    root = tmp_path / "p"
    record_dataset("pendulum", 1, "local/p", root, progress=False)
    with pytest.raises(FileExistsError, match=rf"--root={root} already exists; pass --overwrite=true"):
        record_dataset("pendulum", 1, "local/p", root, progress=False)
    record_dataset("pendulum", 2, "local/p", root, overwrite=True, progress=False)
    assert load_frames("local/p", root).num_episodes == 2


def test_render_adds_the_camera_as_video(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "pr"
    record_dataset("pendulum", 1, "local/pr", root, render=True, progress=False)
    dataset = LeRobotDataset("local/pr", root=root)
    assert dataset.meta.video_keys == ["observation.images.main"]
    frame = dataset[10]["observation.images.main"]
    assert frame.shape[0] == 3 and frame.float().std() > 0  # a real picture, not a blank
    assert list(root.glob("videos/**/*.mp4"))


def _partials(root: Path) -> list[Path]:
    return list(root.parent.glob(f".{root.name}.partial-*"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_recording_leaves_no_dataset_at_the_final_path(tmp_path, sig):
    root = tmp_path / "cartpole"
    args = ["record", "--task=cartpole", "--num_episodes=500", "--repo_id=local/c", f"--root={root}"]
    proc = subprocess.Popen(CLI + args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(f".{root.name}.partial-*/data/*/*.parquet")):
        time.sleep(0.2)
    assert _partials(root), "the recording never started writing"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert not root.exists()
    if sig == signal.SIGINT:
        assert not _partials(root)
        assert b"interrupted; nothing was written" in err
    else:  # a killed writer leaves its partial directory; the next recording removes it
        assert _partials(root)
        record_dataset("cartpole", 1, "local/c", root, progress=False)
        assert not _partials(root) and root.exists()


def test_lerobot_dataset_viz_saves_a_rerun_file(recorded, tmp_path):
    root = recorded("pendulum", 3)
    viz = Path(sys.executable).parent / "lerobot-dataset-viz"
    subprocess.run(
        [
            str(viz),
            "--repo-id=local/pendulum",
            f"--root={root}",
            "--episode-index=1",
            "--save=1",
            f"--output-dir={tmp_path}",
            "--num-workers=0",
        ],
        check=True,
        capture_output=True,
        timeout=180,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    (rrd,) = tmp_path.glob("*.rrd")
    from rerun.experimental import RrdReader

    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).store().stream()}
    assert {"/state", "/action", "/next.reward"} <= entities, entities  # the viewer drops "observation."


def test_info_json_is_a_lerobot_v3_dataset(recorded):
    info = json.loads((recorded("pendulum", 3) / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20
