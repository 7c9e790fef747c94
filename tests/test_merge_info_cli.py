"""Merging tasks of different sizes, the info summary, and the CLI's messages for bad input."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dataset_tools.cli import main
from dataset_tools.dataset_io import load_frames
from dataset_tools.info import dataset_summary
from dataset_tools.merge import merge_datasets
from policies.repadapt.task_spec import read_task_specs

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def merged(recorded, tmp_path_factory):
    root = tmp_path_factory.mktemp("merged") / "pc"
    merge_datasets(
        ["local/pendulum", "local/cartpole"],
        [recorded("pendulum", 3), recorded("cartpole", 2)],
        "local/pc",
        root,
        progress=False,
    )
    return root


def test_merge_pads_each_task_and_keeps_its_own_frames(recorded, merged):
    out = load_frames("local/pc", merged)
    pendulum = load_frames("local/pendulum", recorded("pendulum", 3))
    cartpole = load_frames("local/cartpole", recorded("cartpole", 2))
    assert out.state.shape == (600 + 1000, 4) and out.action.shape == (1600, 1)
    assert out.num_episodes == 5
    is_pendulum = np.array(out.task) == "pendulum"
    np.testing.assert_array_equal(out.state[is_pendulum, :3], pendulum.state)
    assert not out.state[is_pendulum, 3].any()  # the padding
    np.testing.assert_array_equal(out.state[~is_pendulum], cartpole.state)
    np.testing.assert_array_equal(out.reward[~is_pendulum], cartpole.reward)


def test_merge_keeps_each_tasks_true_sizes_and_statistics(recorded, merged):
    specs = read_task_specs(merged)
    assert {n: (s.state_dim, s.action_dim) for n, s in specs.items()} == {
        "pendulum": (3, 1),
        "cartpole": (4, 1),
    }
    assert specs["pendulum"] == read_task_specs(recorded("pendulum", 3))["pendulum"]


def test_merged_dataset_loads_in_lerobot_with_both_tasks(merged):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset("local/pc", root=merged)
    assert set(dataset.meta.tasks.index) == {"pendulum", "cartpole"}
    assert dataset[0]["task"] == "pendulum" and dataset[len(dataset) - 1]["task"] == "cartpole"


def test_info_reports_each_task(merged):
    summary = dataset_summary("local/pc", merged)
    assert summary["episodes"] == 5 and summary["frames"] == 1600
    assert summary["tasks"]["cartpole"]["return_mean"] == 500.0
    assert summary["tasks"]["pendulum"]["success_rate"] == 1.0
    assert summary["tasks"]["pendulum"]["state_dim"] == 3


def test_merge_refuses_a_task_in_two_inputs(recorded, tmp_path):
    root = recorded("pendulum", 3)
    with pytest.raises(ValueError, match="task 'pendulum' appears in more than one input dataset"):
        merge_datasets(["local/a", "local/b"], [root, root], "local/m", tmp_path / "m", progress=False)
    assert not (tmp_path / "m").exists()


def test_merge_refuses_mismatched_flag_lengths(recorded, tmp_path):
    with pytest.raises(ValueError, match="--repo_ids has 2 entries but --roots has 1"):
        merge_datasets(["a/b", "c/d"], [recorded("pendulum", 3)], "local/m", tmp_path / "m")


def test_missing_meta_file_is_named(recorded, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(recorded("pendulum", 3), broken)
    (broken / "meta/info.json").unlink()
    assert main(["info", "--repo_id=local/p", f"--root={broken}"]) == 1
    assert f"{broken}/meta/info.json is missing" in capsys.readouterr().err


def test_missing_task_file_is_named(recorded, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(recorded("pendulum", 3), broken)
    (broken / "meta/repadapt_tasks.json").unlink()
    assert main(["info", "--repo_id=local/p", f"--root={broken}"]) == 1
    assert "meta/repadapt_tasks.json is missing" in capsys.readouterr().err


def test_truncated_parquet_names_the_dataset(recorded, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(recorded("pendulum", 3), broken)
    (parquet,) = broken.glob("data/*/*.parquet")
    parquet.write_bytes(parquet.read_bytes()[: parquet.stat().st_size // 2])
    assert main(["info", "--repo_id=local/p", f"--root={broken}"]) == 1
    assert f"{parquet} is not a readable parquet file (truncated or corrupt?)" in capsys.readouterr().err


def test_cli_record_info_and_merge_end_to_end(tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "dataset_tools.cli", *args],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
        )

    a, b = tmp_path / "a", tmp_path / "b"
    r = run("record", "--task=pendulum", "--num_episodes=2", "--repo_id=local/a", f"--root={a}")
    assert r.returncode == 0, r.stderr
    assert "recorded 2 episodes (400 frames) of pendulum" in r.stdout
    assert (
        run("record", "--task=cartpole", "--num_episodes=1", "--repo_id=local/b", f"--root={b}").returncode
        == 0
    )
    r = run(
        "merge",
        "--repo_ids=['local/a','local/b']",
        f"--roots=['{a}','{b}']",
        "--repo_id=local/ab",
        f"--root={tmp_path / 'ab'}",
    )
    assert r.returncode == 0, r.stderr
    r = run("info", "--repo_id=local/ab", f"--root={tmp_path / 'ab'}")
    assert "task pendulum: 2 episodes, state/action 3/1" in r.stdout
    assert "task cartpole: 1 episodes, state/action 4/1, return 500.00" in r.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["record", "--task=pendulun"], "unknown task 'pendulun'; valid names"),
        (["record", "--task=pendulum", "--num_episodes=0"], "--num_episodes must be >= 1"),
        (["record", "--task=pendulum", "--expert_noise=-1"], "--expert_noise must be >= 0"),
        (["nonsense"], "unknown command 'nonsense'; choose from record, info, merge, push, pull"),
        (["push", "--root=/tmp"], "--repo_id is required"),
    ],
)
def test_cli_bad_input_gives_a_clear_message(args, message, tmp_path, capsys):
    assert main(args + ([f"--root={tmp_path / 'x'}"] if args[0] == "record" else [])) != 0
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_cli_missing_dapg_file_says_where_to_get_it(tmp_path, capsys):
    code = main(
        ["record", "--task=door", f"--expert_path={tmp_path / 'nope.pickle'}", f"--root={tmp_path / 'd'}"]
    )
    assert code == 1
    err = capsys.readouterr().err
    assert "nope.pickle does not exist" in err and "aravindr93/hand_dapg" in err
