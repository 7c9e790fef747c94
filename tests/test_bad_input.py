"""Damaged datasets are refused at load by every entry point, naming the file (and episode and frame),
and a refused command loses nothing: the inputs, an existing output and a remote copy stay as they were."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from dataset_tools.cli import main as data_main
from eval.protocol.cli import main as experiment_main
from policies.repadapt import train_fast

pytestmark = pytest.mark.usefixtures("keep_logging")

DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"


def _edit_data(root: Path, edit) -> None:
    table = pq.read_table(root / DATA)
    pq.write_table(edit(table), root / DATA)


def _states(table: pa.Table) -> np.ndarray:
    return np.stack(table.column("observation.state").to_numpy(zero_copy_only=False))


def _with(table: pa.Table, name: str, array: pa.Array) -> pa.Table:
    return table.set_column(table.column_names.index(name), name, array)


def nan_state(root: Path) -> None:
    def edit(t):
        s = _states(t)
        s[217, 1] = np.nan  # episode 1 starts at row 200
        return _with(t, "observation.state", pa.array(s.tolist(), pa.list_(pa.float32(), 3)))

    _edit_data(root, edit)


def inf_action(root: Path) -> None:
    def edit(t):
        a = t.column("action").to_numpy().copy()
        a[5] = -np.inf
        return _with(t, "action", pa.array(a, pa.float32()))

    _edit_data(root, edit)


def null_reward(root: Path) -> None:
    def edit(t):
        r = t.column("next.reward").to_pylist()
        r[203] = None
        return _with(t, "next.reward", pa.array(r, pa.float32()))

    _edit_data(root, edit)


def float64_state(root: Path) -> None:
    _edit_data(
        root,
        lambda t: _with(t, "observation.state", pa.array(_states(t).tolist(), pa.list_(pa.float64(), 3))),
    )


def string_action(root: Path) -> None:
    _edit_data(root, lambda t: _with(t, "action", pa.array([str(x) for x in t.column("action").to_pylist()])))


def narrow_state(root: Path) -> None:
    _edit_data(
        root,
        lambda t: _with(
            t, "observation.state", pa.array(_states(t)[:, :2].tolist(), pa.list_(pa.float32(), 2))
        ),
    )


def unknown_task_index(root: Path) -> None:
    def edit(t):
        ti = t.column("task_index").to_numpy().copy()
        ti[230:] = 1
        return _with(t, "task_index", pa.array(ti, pa.int64()))

    _edit_data(root, edit)


def dropped_frames(root: Path) -> None:
    _edit_data(root, lambda t: t.slice(0, t.num_rows - 10))


def renamed_task(root: Path) -> None:
    pd.DataFrame({"task_index": [0]}, index=pd.Index(["other"], name="task")).to_parquet(
        root / "meta/tasks.parquet"
    )


def spec_wider_than_stored(root: Path) -> None:
    path = root / "meta/repadapt_tasks.json"
    specs = json.loads(path.read_text())
    spec = specs["tasks"]["pendulum"]
    spec["state_dim"] = 5
    for key, extra in (("state_names", ["a", "b"]), ("state_mean", [0.0, 0.0]), ("state_std", [1.0, 1.0])):
        spec[key] += extra
    path.write_text(json.dumps(specs))


def remove(rel: str):
    def corrupt(root: Path) -> None:
        path = root / rel
        shutil.rmtree(path) if path.is_dir() else path.unlink()

    return corrupt


def truncate(rel: str):
    def corrupt(root: Path) -> None:
        path = root / rel
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])

    return corrupt


# (name, corruption, the message's fragments; {root} is the damaged dataset). A missing file is named
# by its path (push words it its own way).
CASES = [
    ("nan", nan_state, [f"{{root}}/{DATA}: observation.state is nan at episode 1, frame 17"]),
    ("inf", inf_action, [f"{{root}}/{DATA}: action is -inf at episode 0, frame 5"]),
    ("null", null_reward, [f"{{root}}/{DATA}: next.reward is missing (null) at episode 1, frame 3"]),
    ("float64", float64_state, ["observation.state holds double values but meta/info.json declares float32"]),
    (
        "string",
        string_action,
        [f"{{root}}/{DATA}: action holds string values but meta/info.json declares float32"],
    ),
    (
        "shape",
        narrow_state,
        ["observation.state holds 2 values per frame but meta/info.json declares shape [3]"],
    ),
    (
        "task_index",
        unknown_task_index,
        ["episode 1, frame 30 has task_index 1, which meta/tasks.parquet does not"],
    ),
    ("frames", dropped_frames, ["{root}/meta/episodes says episode 1 has 200 frames", "hold 190"]),
    (
        "task_name",
        renamed_task,
        ["{root}/meta/repadapt_tasks.json has no entry for the dataset's tasks ['other']"],
    ),
    (
        "spec",
        spec_wider_than_stored,
        ["'pendulum' has state_dim 5 but the dataset stores observation.state with 3"],
    ),
    ("no_info", remove("meta/info.json"), ["{root}/meta/info.json"]),
    ("no_stats", remove("meta/stats.json"), ["{root}/meta/stats.json"]),
    ("no_tasks", remove("meta/tasks.parquet"), ["{root}/meta/tasks.parquet"]),
    ("no_episodes", remove("meta/episodes"), ["{root}/meta/episodes"]),
    ("no_specs", remove("meta/repadapt_tasks.json"), ["{root}/meta/repadapt_tasks.json is missing"]),
    ("cut_data", truncate(DATA), [f"{{root}}/{DATA} is not a readable parquet file (truncated or corrupt?)"]),
    (
        "cut_tasks",
        truncate("meta/tasks.parquet"),
        ["{root}/meta/tasks.parquet is not a readable parquet file"],
    ),
    ("cut_episodes", truncate(EPISODES), [f"{{root}}/{EPISODES} is not a readable parquet file"]),
]
# Push and pull publish LeRobot datasets: repadapt's own task file is not theirs to check.
NOT_FOR_PUSH = {"task_name", "spec", "no_specs"}


def digest(root: Path) -> str:
    """One hash over every file's path and bytes under ``root``."""
    h = hashlib.sha256()
    for path in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def damaged(recorded, tmp_path_factory):
    """Each case's damaged copy of a real 2-episode Pendulum dataset (400 frames)."""
    base = tmp_path_factory.mktemp("damaged")
    roots = {}
    for name, corrupt, _ in CASES:
        root = base / name
        shutil.copytree(recorded("pendulum", 2), root)
        corrupt(root)
        roots[name] = root
    return roots


def run_train(monkeypatch, capsys, args: list[str]) -> tuple[int, str]:
    """``repadapt-train ARGS`` in this process: (exit status, stderr)."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(
        sys, "argv", ["repadapt-train", "--policy.device=cpu", "--policy.push_to_hub=false", *args]
    )
    try:
        train_fast.main()
        code = 0
    except SystemExit as exit_:
        code = exit_.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("name, corrupt, fragments", CASES, ids=[c[0] for c in CASES])
def test_every_entry_point_refuses_the_damaged_dataset_naming_the_fault(
    name, corrupt, fragments, damaged, recorded, tmp_path, monkeypatch, capsys, one_line_error
):
    root = damaged[name]
    expected = [f.format(root=root) for f in fragments]
    before = digest(root)

    assert data_main(["info", "--repo_id=local/p", f"--root={root}"]) == 1
    one_line_error(capsys.readouterr().err, "repadapt-data info: error: ", *expected)

    merged = tmp_path / "merged"
    cartpole = recorded("cartpole", 1)
    argv = [
        "merge",
        "--repo_ids=['local/c','local/p']",
        f"--roots=['{cartpole}','{root}']",
        "--repo_id=local/m",
    ]
    assert data_main([*argv, f"--root={merged}"]) == 1
    one_line_error(capsys.readouterr().err, "repadapt-data merge: error: ", *expected)
    assert not merged.exists() and not list(tmp_path.glob(".merged.partial-*"))

    if name not in NOT_FOR_PUSH:
        remote = tmp_path / "remote"
        assert data_main(["push", "--repo_id=u/p", f"--root={root}", f"--remote={remote}"]) == 1
        one_line_error(capsys.readouterr().err, "repadapt-data push: error: ", *expected)
        assert not remote.exists()

    out = tmp_path / "run"
    code, err = run_train(
        monkeypatch,
        capsys,
        [
            "--policy.type=repadapt",
            "--dataset.repo_id=local/p",
            f"--dataset.root={root}",
            f"--output_dir={out}",
            "--steps=2",
            "--batch_size=8",
        ],
    )
    assert code == 1
    one_line_error(err, "repadapt-train: error: ", *expected)
    assert not (out / "checkpoints").exists()
    assert digest(root) == before  # no entry point repaired or touched the input


def test_failed_merge_and_push_leave_the_existing_output_and_remote_copy_intact(
    damaged, recorded, tmp_path, capsys
):
    good, cartpole = recorded("pendulum", 2), recorded("cartpole", 1)
    merged, remote = tmp_path / "merged", tmp_path / "remote"
    assert (
        data_main(
            [
                "merge",
                "--repo_ids=['local/c','local/p']",
                f"--roots=['{cartpole}','{good}']",
                "--repo_id=local/m",
                f"--root={merged}",
            ]
        )
        == 0
    )
    assert data_main(["push", "--repo_id=u/p", f"--root={good}", f"--remote={remote}"]) == 0
    kept = digest(merged), digest(remote)
    for name in ("nan", "cut_data", "task_index"):
        bad = damaged[name]
        assert (
            data_main(
                [
                    "merge",
                    "--repo_ids=['local/c','local/p']",
                    f"--roots=['{cartpole}','{bad}']",
                    "--repo_id=local/m",
                    f"--root={merged}",
                    "--overwrite=true",
                ]
            )
            == 1
        )
        assert data_main(["push", "--repo_id=u/p", f"--root={bad}", f"--remote={remote}"]) == 1
    assert (digest(merged), digest(remote)) == kept
    assert data_main(["info", "--repo_id=local/m", f"--root={merged}"]) == 0
    capsys.readouterr()


def test_pull_of_a_damaged_remote_copy_installs_nothing(damaged, tmp_path, capsys, one_line_error):
    remote = tmp_path / "remote"
    shutil.copytree(damaged["nan"], remote / "u" / "p")  # damaged after it was published
    root = tmp_path / "pulled"
    assert data_main(["pull", "--repo_id=u/p", f"--root={root}", f"--remote={remote}"]) == 1
    one_line_error(
        capsys.readouterr().err,
        "repadapt-data pull: error: ",
        f"the download of u/p is damaged, nothing was written at {root}",
        f"<download>/{DATA}: observation.state is nan at episode 1, frame 17",
    )
    assert not root.exists() and not list(tmp_path.glob(".pulled.partial-*"))


def test_failed_record_leaves_an_existing_dataset_intact(recorded, tmp_path, capsys):
    root = tmp_path / "p"
    shutil.copytree(recorded("pendulum", 2), root)
    before = digest(root)
    for bad in ("--num_episodes=0", "--expert_noise=-1", "--task=nope", "--seed=x"):
        assert (
            data_main(
                ["record", "--task=pendulum", "--repo_id=local/p", f"--root={root}", "--overwrite=true", bad]
            )
            != 0
        )
    assert digest(root) == before
    capsys.readouterr()


def test_lerobot_train_refuses_nan_values(damaged, tmp_path):
    """Under lerobot-train the policy checks the dataset LeRobot opened (a traceback, our last line)."""
    out = tmp_path / "run"
    flags = [
        "--policy.type=repadapt",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--wandb.enable=false",
    ]
    flags += ["--env_eval_freq=0", "--num_workers=0", "--steps=2", "--batch_size=8", f"--output_dir={out}"]
    flags += ["--dataset.repo_id=local/p", f"--dataset.root={damaged['nan']}"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    exe = str(Path(sys.executable).parent / "lerobot-train")
    proc = subprocess.run([exe, *flags], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode != 0
    last = [line for line in proc.stderr.splitlines() if line.strip()][-1]
    assert last.startswith("policies.repadapt.dataset_checks.DatasetError: "), last
    assert f"{damaged['nan']}/{DATA}: observation.state is nan at episode 1, frame 17" in last
    assert not (out / "checkpoints").exists()


def test_experiment_resumed_on_a_damaged_recording_names_the_file(tmp_path, capsys, one_line_error):
    """The experiment's own recordings are checked too when a later stage reads them."""
    out = tmp_path / "exp"
    tiny = [
        f"--output_dir={out}",
        "--seeds=[0]",
        "--source_episodes=1",
        "--target_episodes=1",
        "--eval_episodes=1",
        "--source_steps=4",
        "--adapt_steps=4",
        "--batch_size=8",
        "--curve_every=4",
        "--curve_episodes=1",
        "--rerun_episodes=0",
        "--eval_batch_size=1",
        "--jobs=1",
    ]
    assert experiment_main([*tiny, "--methods=[expert]"]) == 0
    source = out / "work/seed0/data/pendulum"
    _edit_data(source, lambda t: _with(t, "next.reward", pa.array([float("nan")] * t.num_rows, pa.float32())))
    assert experiment_main([*tiny, "--methods=[repadapt]"]) == 1
    one_line_error(
        capsys.readouterr().err,
        "repadapt-experiment: error: ",
        f"{source}/{DATA}: next.reward is nan at episode 0, frame 0",
        "200 frames hold NaN or infinite values",
    )


@pytest.mark.parametrize("command", ["record", "merge", "pull"])
def test_overwrite_never_replaces_a_directory_that_is_not_a_dataset(
    command, recorded, tmp_path, capsys, monkeypatch
):
    """``--root=. --overwrite=true`` (or any folder of other files) is refused, the folder kept."""
    work = tmp_path / "work"
    work.mkdir()
    (work / "notes.txt").write_text("mine")
    monkeypatch.chdir(work)
    pendulum, cartpole = recorded("pendulum", 2), recorded("cartpole", 1)
    remote = tmp_path / "remote"
    assert data_main(["push", "--repo_id=u/p", f"--root={pendulum}", f"--remote={remote}"]) == 0
    argv = {
        "record": ["record", "--task=pendulum", "--num_episodes=1"],
        "merge": ["merge", "--repo_ids=['local/c','local/p']", f"--roots=['{cartpole}','{pendulum}']"],
        "pull": ["pull", "--repo_id=u/p", f"--remote={remote}"],
    }[command]
    assert data_main([*argv, "--root=.", "--overwrite=true"]) == 1
    err = capsys.readouterr().err
    assert "is a directory that holds no LeRobot dataset (no meta/info.json)" in err
    assert sorted(p.name for p in work.iterdir()) == ["notes.txt"]
