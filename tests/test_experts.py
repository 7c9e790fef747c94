"""DAPG expert files: pickle and npz agree, a malicious pickle is refused unrun, errors name the file."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from dataset_tools.experts.dapg import DapgWeights, RestrictedUnpickler, load_dapg_weights
from dataset_tools.tasks import get_task

EXPERT_DIR = Path(os.environ["REPADAPT_EXPERT_DIR"])  # set by conftest.py


@pytest.mark.parametrize("name", ["door", "hammer"])
def test_pickle_and_npz_hold_the_same_weights(name):
    from_pickle = load_dapg_weights(EXPERT_DIR / f"{name}-v0.pickle")
    from_npz = load_dapg_weights(EXPERT_DIR / f"{name}_dapg.npz")
    for field in DapgWeights.__dataclass_fields__:
        np.testing.assert_allclose(getattr(from_pickle, field), getattr(from_npz, field), rtol=1e-6)


class _RunsCode:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_crafted_pickle_that_would_run_code_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"
    evil = tmp_path / "door-v0.pickle"
    evil.write_bytes(pickle.dumps(_RunsCode(marker)))
    with pytest.raises(pickle.UnpicklingError, match=r"refused to load posix\.system"):
        load_dapg_weights(evil)
    assert not marker.exists()


def test_restricted_getattr_admits_only_the_nonlinearity(tmp_path):
    payload = pickle.dumps(getattr)  # builtins.getattr is allowed, but only on the torch stand-in
    with pytest.raises(pickle.UnpicklingError, match="refused getattr"):
        RestrictedUnpickler(__import__("io").BytesIO(payload)).load()(os, "system")


def test_missing_expert_file_names_the_path_and_where_to_get_it(tmp_path):
    missing = tmp_path / "door-v0.pickle"
    with pytest.raises(FileNotFoundError, match=r"door-v0\.pickle does not exist.*aravindr93/hand_dapg"):
        load_dapg_weights(missing)


def test_corrupt_expert_file_names_the_path(tmp_path):
    bad = tmp_path / "door-v0.pickle"
    bad.write_bytes(b"not a pickle")
    with pytest.raises((ValueError, pickle.UnpicklingError), match="door-v0.pickle"):
        load_dapg_weights(bad)


def test_expert_dir_unset_says_where_to_get_the_file(monkeypatch):
    monkeypatch.delenv("REPADAPT_EXPERT_DIR")
    task = get_task("hammer")
    with pytest.raises(FileNotFoundError, match="hammer-v0.pickle.*REPADAPT_EXPERT_DIR"):
        task.resolve_expert_path(None)


def test_expert_path_may_be_the_directory_or_the_npz():
    task = get_task("door")
    assert task.resolve_expert_path(EXPERT_DIR) == EXPERT_DIR / "door-v0.pickle"
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    a = task.make_expert(env, expert_path=EXPERT_DIR / "door_dapg.npz").act(obs)
    b = task.make_expert(env, expert_path=EXPERT_DIR / "door-v0.pickle").act(obs)
    np.testing.assert_allclose(a, b, rtol=1e-5)
    env.close()
