"""Shared test set-up: the DAPG experts from ../shared/experts, off-screen rendering, small datasets,
a loopback fake Hub, and the check of a CLI's one-line error."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXPERT_DIR = Path(os.environ.get("REPADAPT_EXPERT_DIR", REPO.parent / "shared" / "experts"))
os.environ["REPADAPT_EXPERT_DIR"] = str(EXPERT_DIR)
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """Record (once per session) small real datasets: ``recorded("pendulum", 3)`` -> root."""
    from dataset_tools.record import record_dataset

    cache: dict[tuple[str, int, int], Path] = {}
    base = tmp_path_factory.mktemp("recorded")

    def get(task: str, episodes: int = 2, seed: int = 0) -> Path:
        key = (task, episodes, seed)
        if key not in cache:
            root = base / f"{task}-{episodes}-{seed}"
            record_dataset(task, episodes, f"local/{task}", root, seed=seed, progress=False)
            cache[key] = root
        return cache[key]

    return get


@pytest.fixture(scope="session")
def pendulum_and_merged(tmp_path_factory):
    """Tiny policy datasets, made once a session and only read: {"pendulum": root, "merged": root}
    (3 pendulum episodes; 3 pendulum and 2 cartpole merged; 40 frames each)."""
    from policy_fixtures import make_merged_dataset, make_pendulum_dataset

    root = tmp_path_factory.mktemp("pendulum-and-merged")
    pendulum, _ = make_pendulum_dataset(root / "pendulum", n_episodes=3, steps=40)
    merged, _ = make_merged_dataset(root / "merged", n_pendulum=3, n_cartpole=2, steps=40)
    return {"pendulum": pendulum, "merged": merged}


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small networks on a shared 2-core machine: one thread is faster and far steadier under load."""
    from eval.protocol.training import torch_threads

    with torch_threads(1):
        yield


@pytest.fixture
def fake_hub(monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory):
    """Point the real huggingface_hub client at a loopback fake Hub, with xet off."""
    from hub_server import FakeHub  # tests/ is on sys.path (a rootdir-less folder with a conftest)
    from huggingface_hub import constants, hf_api

    server = FakeHub().start()
    try:
        url = server.url
        monkeypatch.setenv("HF_ENDPOINT", url)
        monkeypatch.setenv("HF_TOKEN", "hf_fake_loopback_token")
        monkeypatch.setenv("NO_PROXY", "127.0.0.1")
        monkeypatch.setattr(constants, "ENDPOINT", url)
        monkeypatch.setattr(
            constants, "HUGGINGFACE_CO_URL_TEMPLATE", url + "/{repo_id}/resolve/{revision}/{filename}"
        )
        monkeypatch.setattr(constants, "HF_HUB_DISABLE_XET", True)
        monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
        monkeypatch.setattr(hf_api.api, "endpoint", url)  # module-level HfApi used by RepoCard.push_to_hub
        # the client fetches {ENDPOINT}/api/agent-harnesses and caches it under HF_HOME: keep it in tmp
        harnesses = tmp_path_factory.mktemp("hf_home") / ".agent_harnesses.json"
        monkeypatch.setattr(constants, "AGENT_HARNESSES_PATH", str(harnesses), raising=False)
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session")
def one_line_error():
    """``check(err, prog, *fragments)``: stderr ends with one ``prog...: error: ...`` line holding
    every fragment, and holds no traceback; returns that line."""

    def check(err: str, prog: str, *fragments: str) -> str:
        assert "Traceback" not in err, err
        lines = [line for line in err.splitlines() if line.strip()]
        assert lines, "nothing on stderr"
        last = lines[-1]
        assert last.startswith(prog) and ": error: " in last, err
        for fragment in fragments:
            assert fragment in last, (fragment, last)
        return last

    return check


@pytest.fixture
def keep_logging():
    """Put the root logger's handlers back after a test that ran a CLI's ``main`` in this process.

    ``repadapt-train`` (LeRobot's ``init_logging``) adds a handler on the sys.stderr of the moment,
    which pytest closes after the test; later tests' log records would then print tracebacks.
    """
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for handler in root.handlers:
        if handler not in handlers:
            root.removeHandler(handler)
    root.setLevel(level)
