"""push/pull of LeRobot datasets: through the real huggingface_hub client against a loopback
fake Hub (tests/hub_server.py), and through directory / fsspec remotes."""

from __future__ import annotations

import json
from pathlib import Path

import fsspec
import numpy as np
import pytest
import torch
from huggingface_hub.errors import EntryNotFoundError
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset

from dataset_tools import hub

try:  # tests/ is a rootdir-less folder (pytest puts it on sys.path) ...
    from hub_server import FakeHub
except ModuleNotFoundError:  # ... or a package
    from tests.hub_server import FakeHub

REPO_ID = "tester/tiny"
REPADAPT_TASKS = {"tasks": {"reach": {"state_dim": 3}, "push": {"state_dim": 3}}}
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},
    "action": {"dtype": "float32", "shape": (2,), "names": ["dx", "dy"]},
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
}


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny v3.0 dataset: 2 episodes, 2 tasks, plus meta/repadapt_tasks.json."""
    root = tmp_path_factory.mktemp("src") / "tiny"
    ds = LeRobotDataset.create(REPO_ID, fps=10, features=FEATURES, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    for episode, (task, length) in enumerate([("reach", 5), ("push", 4)]):
        for _ in range(length):
            ds.add_frame(
                {
                    "observation.state": rng.standard_normal(3).astype(np.float32),
                    "action": rng.standard_normal(2).astype(np.float32),
                    "next.reward": np.array([episode], dtype=np.float32),
                    "task": task,
                }
            )
        ds.save_episode()
    ds.finalize()
    (root / "meta" / "repadapt_tasks.json").write_text(json.dumps(REPADAPT_TASKS))
    return root


def assert_same_dataset(a_root: Path, b_root: Path) -> None:
    """Load both with LeRobotDataset and compare every frame's tensors and task string."""
    a = LeRobotDataset(REPO_ID, root=a_root)
    b = LeRobotDataset(REPO_ID, root=b_root)
    assert a.num_episodes == b.num_episodes == 2
    assert a.num_frames == b.num_frames == 9
    assert a.meta.features == b.meta.features
    for i in range(a.num_frames):
        fa, fb = a[i], b[i]
        assert fa.keys() == fb.keys()
        for key, value in fa.items():
            if isinstance(value, torch.Tensor):
                assert torch.equal(value, fb[key]), (i, key)
            else:
                assert value == fb[key], (i, key)
    assert {a[i]["task"] for i in range(a.num_frames)} == {"reach", "push"}
    assert json.loads((b_root / "meta" / "repadapt_tasks.json").read_text()) == REPADAPT_TASKS


# ── Hub ───────────────────────────────────────────────────────────────────────
def test_hub_round_trip(dataset_root: Path, fake_hub: FakeHub, tmp_path: Path) -> None:
    url = hub.push_dataset(REPO_ID, dataset_root)
    assert url == f"{fake_hub.url}/datasets/{REPO_ID}"
    repo = fake_hub.repos[("dataset", REPO_ID)]
    assert CODEBASE_VERSION in repo.tags  # the version tag that loading needs
    stored = fake_hub.files(REPO_ID, CODEBASE_VERSION)
    assert {"meta/info.json", "meta/repadapt_tasks.json", "README.md"} <= stored.keys()
    assert any(p.startswith("data/") and p.endswith(".parquet") for p in stored)
    assert json.loads(stored["meta/repadapt_tasks.json"]) == REPADAPT_TASKS

    # pushing again updates main and moves the version tag to the new commit
    hub.push_dataset(REPO_ID, dataset_root)
    assert repo.tags[CODEBASE_VERSION] == repo.branches["main"]
    assert len(repo.commits) == 5  # create, folder + card, folder + card

    dest = tmp_path / "pulled"
    assert hub.pull_dataset(REPO_ID, dest) == dest
    assert not (dest / ".cache").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pulled"]  # no staging left behind
    assert_same_dataset(dataset_root, dest)

    # the file download went through the resolve endpoint, at the tagged commit
    assert any(m == "GET" and "/resolve/" in p for m, p in fake_hub.requests)


def test_hub_branch_and_revision(dataset_root: Path, fake_hub: FakeHub, tmp_path: Path) -> None:
    url = hub.push_dataset(REPO_ID, dataset_root, branch="exp")
    assert url.endswith(f"/datasets/{REPO_ID}/tree/exp")
    assert "meta/repadapt_tasks.json" in fake_hub.files(REPO_ID, "exp")
    dest = hub.pull_dataset(REPO_ID, tmp_path / "exp", revision="exp")
    assert_same_dataset(dataset_root, dest)
    with pytest.raises(ValueError, match="--revision=nope not found"):
        hub.pull_dataset(REPO_ID, tmp_path / "nope", revision="nope")
    assert not (tmp_path / "nope").exists()


def test_hub_private_push(dataset_root: Path, fake_hub: FakeHub) -> None:
    hub.push_dataset("tester/secret", dataset_root, private=True)
    assert fake_hub.repos[("dataset", "tester/secret")].private


def test_hub_pull_missing_repo(fake_hub: FakeHub, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=rf"'nobody/nothing' not found on the Hub at {fake_hub.url}"):
        hub.pull_dataset("nobody/nothing", tmp_path / "x")
    assert list(tmp_path.iterdir()) == []


def test_hub_interrupted_pull_leaves_nothing(dataset_root: Path, fake_hub: FakeHub, tmp_path: Path) -> None:
    hub.push_dataset(REPO_ID, dataset_root)
    fake_hub.fail_downloads_under = "data/"  # meta/ downloads, then the data download fails
    with pytest.raises(EntryNotFoundError):
        hub.pull_dataset(REPO_ID, tmp_path / "pulled")
    downloaded = [p for m, p in fake_hub.requests if m == "GET" and "/resolve/" in p]
    assert any(p.endswith("meta/info.json") for p in downloaded)  # it failed mid-way
    assert list(tmp_path.iterdir()) == []


# ── directory / fsspec remotes ────────────────────────────────────────────────
@pytest.mark.parametrize("scheme", ["plain", "file", "memory"])
def test_remote_round_trip(dataset_root: Path, tmp_path: Path, scheme: str) -> None:
    if scheme == "memory":
        remote = f"memory://repadapt-test-{tmp_path.name}"
    else:
        remote = str(tmp_path / "shared") if scheme == "plain" else (tmp_path / "shared").as_uri()
    location = hub.push_dataset(REPO_ID, dataset_root, remote=remote)
    assert location.endswith(REPO_ID)
    if scheme != "memory":
        assert (tmp_path / "shared" / REPO_ID / "meta" / "repadapt_tasks.json").is_file()
        assert [p.name for p in (tmp_path / "shared" / "tester").iterdir()] == ["tiny"]
    # pushing again replaces the copy
    hub.push_dataset(REPO_ID, dataset_root, remote=remote)
    dest = hub.pull_dataset(REPO_ID, tmp_path / "pulled", remote=remote)
    assert_same_dataset(dataset_root, dest)
    if scheme == "memory":
        fsspec.filesystem("memory").rm(remote.removeprefix("memory://"), recursive=True)


def test_pull_into_existing_root_refused(dataset_root: Path, tmp_path: Path) -> None:
    remote = str(tmp_path / "shared")
    hub.push_dataset(REPO_ID, dataset_root, remote=remote)
    dest = tmp_path / "pulled"
    dest.mkdir()
    (dest / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match=rf"--root={dest} already exists; pass --overwrite=true"):
        hub.pull_dataset(REPO_ID, dest, remote=remote)
    assert (dest / "keep.txt").read_text() == "mine"
    with pytest.raises(
        FileExistsError, match="holds no LeRobot dataset .* --overwrite=true replaces only a dataset"
    ):
        hub.pull_dataset(REPO_ID, dest, remote=remote, overwrite=True)
    assert (dest / "keep.txt").read_text() == "mine"
    (dest / "meta").mkdir()  # an old copy of a dataset: --overwrite replaces it
    (dest / "meta" / "info.json").write_text("{}")
    hub.pull_dataset(REPO_ID, dest, remote=remote, overwrite=True)
    assert not (dest / "keep.txt").exists()
    assert_same_dataset(dataset_root, dest)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pulled", "shared"]


def test_push_non_dataset_names_info_json(tmp_path: Path) -> None:
    (tmp_path / "notads").mkdir()
    info = tmp_path / "notads" / "meta" / "info.json"
    with pytest.raises(
        FileNotFoundError, match=rf"--root=.*notads is not a LeRobot dataset: {info} not found"
    ):
        hub.push_dataset(REPO_ID, tmp_path / "notads", remote=str(tmp_path / "shared"))
    with pytest.raises(FileNotFoundError, match="meta/info.json not found"):
        hub.push_dataset(REPO_ID, tmp_path / "missing")
    assert not (tmp_path / "shared").exists()


def test_pull_missing_repo_from_remote(tmp_path: Path) -> None:
    remote = str(tmp_path / "shared")
    with pytest.raises(FileNotFoundError, match=rf"'nobody/nothing' not found on --remote={remote}"):
        hub.pull_dataset("nobody/nothing", tmp_path / "x", remote=remote)
    assert not (tmp_path / "x").exists()


def test_interrupted_remote_pull_leaves_nothing(
    dataset_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    remote = str(tmp_path / "shared")
    hub.push_dataset(REPO_ID, dataset_root, remote=remote)
    real_fetch, calls = hub._fetch_file, []

    def flaky_fetch(fs, remote_path, local_path):  # noqa: ANN001
        if calls:
            raise OSError("connection lost")
        calls.append(remote_path)
        real_fetch(fs, remote_path, local_path)

    monkeypatch.setattr(hub, "_fetch_file", flaky_fetch)
    with pytest.raises(OSError, match="connection lost"):
        hub.pull_dataset(REPO_ID, tmp_path / "pulled", remote=remote)
    assert len(calls) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shared"]

    # with --overwrite, a failed pull keeps the existing root as it was
    (tmp_path / "pulled" / "meta").mkdir(parents=True)  # an old copy of the dataset
    (tmp_path / "pulled" / "meta" / "info.json").write_text("{}")
    (tmp_path / "pulled" / "keep.txt").write_text("mine")
    calls.clear()
    with pytest.raises(OSError, match="connection lost"):
        hub.pull_dataset(REPO_ID, tmp_path / "pulled", remote=remote, overwrite=True)
    assert sorted(p.name for p in (tmp_path / "pulled").iterdir()) == ["keep.txt", "meta"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pulled", "shared"]


def test_interrupted_remote_push_keeps_old_copy(
    dataset_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    remote = str(tmp_path / "shared")
    hub.push_dataset(REPO_ID, dataset_root, remote=remote)
    before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "shared").rglob("*"))

    def broken_put(fs, local_path, remote_path):  # noqa: ANN001
        raise OSError("disk full")

    monkeypatch.setattr(hub, "_put_file", broken_put)
    with pytest.raises(OSError, match="disk full"):
        hub.push_dataset(REPO_ID, dataset_root, remote=remote)
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "shared").rglob("*")) == before


@pytest.mark.parametrize("bad", ["tiny", "a/b/c", "../x", "/abs", ""])
def test_bad_repo_id(bad: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--repo_id must look like 'user/name'"):
        hub.pull_dataset(bad, tmp_path / "x", remote=str(tmp_path))


def test_remote_rejects_hub_only_flags(dataset_root: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--revision applies only to the Hub"):
        hub.pull_dataset(REPO_ID, tmp_path / "x", remote=str(tmp_path), revision="v3.0")
    with pytest.raises(ValueError, match="--revision/--branch apply only to the Hub"):
        hub.push_dataset(REPO_ID, dataset_root, remote=str(tmp_path), branch="exp")
