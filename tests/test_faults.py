"""Faults (issue 7): runs killed at random moments resume without loss; NaN stops; one run per output.

The kill tests run the real console commands in subprocesses on small recorded datasets and
SIGKILL them at a few seeded random moments (a seeded number of checkpoints or finished stages
in, plus a seeded random delay), then start them again as a user would.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import torch
from safetensors.torch import load_file

from dataset_tools.merge import merge_datasets
from policies.repadapt import train_fast
from policies.repadapt.checkpointing import NonFiniteLossError, check_finite_weights

VENV_BIN = Path(sys.executable).parent
COMMON = [
    "--policy.device=cpu",
    "--policy.push_to_hub=false",
    "--wandb.enable=false",
    "--env_eval_freq=0",
    "--num_workers=0",
    "--log_freq=0",
    "--policy.hidden_dim=64",
]
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
RUN_TIMEOUT_S = 180

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def data(recorded, tmp_path_factory):
    pendulum, cartpole = recorded("pendulum", 2), recorded("cartpole", 1, seed=50)
    merged = tmp_path_factory.mktemp("faults") / "merged"
    merge_datasets(
        ["local/pendulum", "local/cartpole"], [pendulum, cartpole], "local/merged", merged, progress=False
    )
    return {"pendulum": pendulum, "merged": merged}


def dataset_args(data: dict, name: str) -> list[str]:
    return [f"--dataset.repo_id=local/{name}", f"--dataset.root={data[name]}"]


def run_in_process(monkeypatch, args: list[str]) -> None:
    """The repadapt-train console entry point, in this process."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(sys, "argv", ["repadapt-train", *COMMON, *args])
    train_fast.main()


def resume_args(out: Path) -> list[str]:
    return ["--resume=true", f"--config_path={out}/checkpoints/last/pretrained_model/train_config.json"]


def dead_pid() -> int:
    """The id of a process that has exited (what a killed writer leaves in its partial names)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def last_step(out: Path) -> int:
    """Step of the checkpoint ``last`` names (0 when there is none yet)."""
    try:
        return int(os.readlink(out / "checkpoints" / "last"))
    except (FileNotFoundError, ValueError):
        return 0


def assert_complete_checkpoint(checkpoint: Path) -> None:
    """Everything --resume reads is there and loads."""
    step = json.loads((checkpoint / "training_state" / "training_step.json").read_text())["step"]
    assert step == int(checkpoint.resolve().name)
    assert load_file(checkpoint / "pretrained_model" / "model.safetensors")
    assert load_file(checkpoint / "training_state" / "optimizer_state.safetensors")
    assert (checkpoint / "training_state" / "rng_state.safetensors").is_file()
    assert (checkpoint / "pretrained_model" / "train_config.json").is_file()


def assert_same_tensors(a: Path, b: Path) -> None:
    x, y = load_file(a), load_file(b)
    assert x.keys() == y.keys()
    different = [k for k in x if not torch.equal(x[k], y[k])]
    assert not different, f"{different} differ between {a} and {b}"


def assert_same_final_state(a: Path, b: Path) -> None:
    """Bit for bit the same weights and optimizer state in the last checkpoints of two runs."""
    for part in ("pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors"):
        assert_same_tensors(a / "checkpoints" / "last" / part, b / "checkpoints" / "last" / part)


def hidden_leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in (out / "checkpoints").iterdir() if p.name.startswith("."))


# --- repadapt-train ----------------------------------------------------------------------------


def test_repadapt_train_killed_at_random_moments_ends_with_the_uninterrupted_weights(
    data, tmp_path, monkeypatch
):
    """Algorithm 2 (sampler, review draws, noise copies): 3 SIGKILLs, resumes, bit-exact weights."""
    run_in_process(
        monkeypatch,
        [
            "--policy.type=repadapt",
            *dataset_args(data, "pendulum"),
            f"--output_dir={tmp_path / 'source'}",
            "--steps=20",
            "--batch_size=32",
        ],
    )
    source = tmp_path / "source" / "checkpoints" / "last" / "pretrained_model"
    flags = [
        f"--policy.path={source}",
        "--policy.review_prob=0.5",
        *dataset_args(data, "merged"),
        "--steps=300",
        "--batch_size=16",
        "--save_freq=10",
        "--seed=5",
    ]
    run_in_process(monkeypatch, [*flags, f"--output_dir={tmp_path / 'whole'}"])

    out = tmp_path / "killed"
    exe = str(VENV_BIN / "repadapt-train")
    rng = random.Random(7)
    for kill in range(3):
        start = last_step(out)
        resume = start > 0
        args = resume_args(out) if resume else [*flags, f"--output_dir={out}"]
        kill_at = start + 10 * rng.randint(1, 7)  # a checkpoint, then up to 50 ms more
        delay = rng.uniform(0.0, 0.05)
        with (tmp_path / f"run{kill}.log").open("w") as log:
            proc = subprocess.Popen([exe, *COMMON, *args], stdout=log, stderr=subprocess.STDOUT, env=ENV)
            deadline = time.monotonic() + RUN_TIMEOUT_S
            while last_step(out) < kill_at and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.002)
            time.sleep(delay)
            proc.send_signal(signal.SIGKILL)
            assert proc.wait() == -signal.SIGKILL, (tmp_path / f"run{kill}.log").read_text()[-3000:]
        assert last_step(out) >= kill_at
        assert_complete_checkpoint(out / "checkpoints" / "last")

    result = subprocess.run(
        [exe, *COMMON, *resume_args(out)], capture_output=True, text=True, env=ENV, timeout=RUN_TIMEOUT_S
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert last_step(out) == 300
    assert_same_final_state(tmp_path / "whole", out)
    names = lambda p: sorted(c.name for c in (p / "checkpoints").iterdir())  # noqa: E731
    assert names(out) == names(tmp_path / "whole")
    assert hidden_leftovers(out) == []


def test_a_kill_while_a_checkpoint_is_written_leaves_the_previous_one_to_resume(data, tmp_path, monkeypatch):
    """Algorithm 1. The states a kill can leave mid-write, made exactly (two at once): a
    half-written step dir (``.000060.partial-PID``), and a complete step dir (000040) that
    ``last`` does not name yet, its new link (``.last.tmp-PID``) not swapped in. Resuming from
    ``last`` (000020) redoes 000040 and 000060 and ends bit-exact, with nothing left over."""
    out = tmp_path / "run"
    flags = [
        "--policy.type=repadapt",
        *dataset_args(data, "pendulum"),
        f"--output_dir={out}",
        "--steps=60",
        "--batch_size=32",
        "--save_freq=20",
        "--seed=3",
    ]
    run_in_process(monkeypatch, flags)
    whole = tmp_path / "whole"
    shutil.copytree(out / "checkpoints" / "000060", whole / "checkpoints" / "000060")
    (whole / "checkpoints" / "last").symlink_to("000060")

    checkpoints, pid = out / "checkpoints", dead_pid()
    partial = checkpoints / f".000060.partial-{pid}"
    os.replace(checkpoints / "000060", partial)
    weights = partial / "pretrained_model" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    shutil.rmtree(partial / "training_state")
    (checkpoints / f".last.tmp-{pid}").symlink_to("000040")
    (checkpoints / "last").unlink()
    (checkpoints / "last").symlink_to("000020")

    run_in_process(monkeypatch, resume_args(out))
    assert last_step(out) == 60
    assert_complete_checkpoint(checkpoints / "last")
    assert_same_final_state(whole, out)
    assert sorted(p.name for p in checkpoints.iterdir()) == ["000020", "000040", "000060", "last"]


def test_a_run_killed_before_its_first_checkpoint_starts_over(data, tmp_path, monkeypatch):
    out = tmp_path / "run"
    partial = out / "checkpoints" / f".000010.partial-{dead_pid()}" / "pretrained_model"
    partial.mkdir(parents=True)
    (partial / "model.safetensors").write_bytes(b"\x00" * 10)
    flags = [
        "--policy.type=repadapt",
        *dataset_args(data, "pendulum"),
        f"--output_dir={out}",
        "--steps=10",
        "--batch_size=32",
    ]
    run_in_process(monkeypatch, flags)
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["000010", "last"]
    assert_complete_checkpoint(out / "checkpoints" / "last")


def test_an_output_dir_with_a_real_checkpoint_is_still_refused_without_resume(
    data, tmp_path, monkeypatch, capsys
):
    out = tmp_path / "run"
    flags = [
        "--policy.type=repadapt",
        *dataset_args(data, "pendulum"),
        f"--output_dir={out}",
        "--steps=5",
        "--batch_size=32",
    ]
    run_in_process(monkeypatch, flags)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        run_in_process(monkeypatch, flags)
    assert exit_info.value.code == 1
    assert f"repadapt-train: error: Output directory {out} already exists and resume is False" in (
        capsys.readouterr().err
    )
    assert_complete_checkpoint(out / "checkpoints" / "last")


def test_a_non_finite_loss_stops_naming_the_step_and_keeps_the_last_good_checkpoint(
    data, tmp_path, monkeypatch, capsys
):
    out = tmp_path / "run"
    flags = [
        "--policy.type=repadapt",
        *dataset_args(data, "pendulum"),
        f"--output_dir={out}",
        "--steps=300",
        "--batch_size=32",
        "--save_freq=1",
        "--seed=1",
        "--policy.optimizer_lr=100",  # one Adam step moves every weight by ~100: step 2 overflows
    ]
    with pytest.raises(SystemExit) as exit_info:
        run_in_process(monkeypatch, flags)
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    found = re.search(r"repadapt-train: error: the loss is (nan|inf) at step (\d+) \(loss_E=", err)
    assert found, err
    step = int(found.group(2))
    kept = step - 1
    assert kept >= 1, f"diverged at step {step}, before any checkpoint"
    assert f"the last good checkpoint is kept: {out}/checkpoints/last -> {kept:06d}" in err
    assert "training stopped before that step's update" in err
    assert last_step(out) == kept
    assert_complete_checkpoint(out / "checkpoints" / "last")
    weights = load_file(out / "checkpoints" / "last" / "pretrained_model" / "model.safetensors")
    assert all(torch.isfinite(w).all() for w in weights.values())
    assert hidden_leftovers(out) == []


def test_non_finite_weights_are_never_checkpointed(tmp_path):
    net = torch.nn.Linear(2, 2)
    with torch.no_grad():
        net.weight[0, 0] = float("nan")
    with pytest.raises(NonFiniteLossError, match=r"the weights \['weight'\] hold NaN/inf after step 7"):
        check_finite_weights(net, 7, tmp_path)
    check_finite_weights(torch.nn.Linear(2, 2), 7, tmp_path)  # finite: no error


@pytest.mark.slow
def test_lerobot_train_killed_after_a_checkpoint_resumes_a_repadapt_run(data, tmp_path):
    """lerobot-train itself on a repadapt policy: SIGKILL after its first checkpoint, --resume=true."""
    out = tmp_path / "run"
    exe = str(VENV_BIN / "lerobot-train")
    args = [
        "--policy.type=repadapt",
        *dataset_args(data, "pendulum"),
        f"--output_dir={out}",
        "--steps=60",
        "--batch_size=16",
        "--save_freq=20",
    ]
    with (tmp_path / "first.log").open("w") as log:
        proc = subprocess.Popen([exe, *COMMON, *args], stdout=log, stderr=subprocess.STDOUT, env=ENV)
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while last_step(out) < 20 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait() == -signal.SIGKILL, (tmp_path / "first.log").read_text()[-3000:]
    assert 20 <= last_step(out) < 60
    result = subprocess.run(
        [exe, *COMMON, *resume_args(out)], capture_output=True, text=True, env=ENV, timeout=RUN_TIMEOUT_S
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert last_step(out) == 60
    assert_complete_checkpoint(out / "checkpoints" / "last")


# --- repadapt-experiment -----------------------------------------------------------------------

SMALL = dict(
    pair="pendulum-cartpole",
    seeds=[0, 1],
    source_episodes=2,
    target_episodes=2,
    eval_episodes=4,
    source_steps=40,
    adapt_steps=40,
    batch_size=64,
    curve_every=20,
    curve_episodes=2,
    methods=["bc_review"],
    rerun_episodes=0,
    eval_batch_size=2,
    jobs=2,
)
# What a stage result holds besides its outcome: where files went (and times, keys ending in _s).
NOT_OUTCOME = {"checkpoint", "source_root", "target_root", "merged_root", "s_per_epoch"}
HOLD_LOCK = """
import sys, time
from pathlib import Path
from eval.protocol.lock import output_lock
try:
    with output_lock(Path(sys.argv[1])):
        print("held", flush=True)
        time.sleep(float(sys.argv[2]))
except RuntimeError as err:
    print("refused", err, flush=True)
"""


def cli_flags(cfg: dict) -> list[str]:
    return [f"--{k}={json.dumps(v) if isinstance(v, list) else v}" for k, v in cfg.items()]


def stage_records(out: Path) -> dict[str, tuple[int, bytes]]:
    """Every finished stage's record: name -> (mtime in ns, content)."""
    records = out / "stages"
    if not records.is_dir():
        return {}
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in records.glob("*.json")}


def gone(proc: psutil.Process) -> bool:
    try:
        return proc.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def assert_whole_outputs(out: Path) -> None:
    """results.json and report.md, where they exist, are complete (written atomically)."""
    if (out / "results.json").exists():
        json.loads((out / "results.json").read_text())
    if (out / "report.md").exists():
        assert (out / "report.md").read_text().startswith("# repadapt-experiment")


def assert_same_outcome(mine: dict, theirs: dict, where: str) -> None:
    assert mine.keys() == theirs.keys(), where
    for key, value in theirs.items():
        if key == "checkpoint":
            for name in ("model.safetensors",):
                assert_same_tensors(Path(mine[key]) / name, Path(value) / name)
        elif isinstance(value, dict):
            assert_same_outcome(mine[key], value, f"{where}.{key}")
        elif key not in NOT_OUTCOME and not key.endswith("_s"):
            assert mine[key] == value, f"{where}.{key}: {mine[key]!r} after kills, {value!r} uninterrupted"


def test_experiment_killed_at_random_stages_resumes_without_redoing_or_losing_work(tmp_path, capsys):
    """SIGKILL ``repadapt-experiment`` (2 seeds in parallel worker processes) 3 times at seeded
    random stages, start the same command again each time: the workers die with it, finished
    stages are never redone or rewritten, and the outcome equals an uninterrupted run's."""
    from eval.protocol.cli import main
    from eval.protocol.config import ExperimentConfig
    from eval.protocol.runner import run_experiment

    whole = tmp_path / "whole"
    run_experiment(
        ExperimentConfig(output_dir=str(whole), **{**SMALL, "seeds": [0], "jobs": 1}), progress=False
    )

    out = tmp_path / "killed"
    command = [str(VENV_BIN / "repadapt-experiment"), *cli_flags(SMALL), f"--output_dir={out}"]
    rng = random.Random(11)
    kill_after = sorted(rng.sample(range(1, 10), 3))  # of the 12 stages (2 seeds x 6)
    before_each_run: list[dict] = []
    for i, threshold in enumerate(kill_after):
        if len(stage_records(out)) >= 10:  # an earlier run overshot: too little is left to kill in
            break
        before_each_run.append(stage_records(out))
        delay = rng.uniform(0.0, 0.1)
        with (tmp_path / f"run{i}.log").open("w") as log:
            proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=ENV)
            deadline = time.monotonic() + RUN_TIMEOUT_S
            # at least one stage of this run first, so its seed workers are up when it is killed;
            # at most 10, so a fast machine cannot finish the whole experiment before the kill
            target = min(max(threshold, len(before_each_run[-1]) + 1), 10)
            while len(stage_records(out)) < target and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            time.sleep(delay)
            assert proc.poll() is None, "finished before its kill: " + (tmp_path / f"run{i}.log").read_text()
            # freeze the whole tree (SIGSTOP) so the checks below see it exactly as it is killed
            experiment = psutil.Process(proc.pid)
            experiment.suspend()
            workers = experiment.children(recursive=True)
            for worker in workers:
                with contextlib.suppress(psutil.NoSuchProcess):
                    worker.suspend()
            if i == 0:  # a second run on the same output meanwhile is refused, naming this one
                assert main([*cli_flags(SMALL), f"--output_dir={out}"]) == 1
                err = capsys.readouterr().err
                assert f"is in use by another repadapt-experiment (pid {proc.pid} on " in err, err
            proc.send_signal(signal.SIGKILL)
            assert proc.wait() == -signal.SIGKILL, (tmp_path / f"run{i}.log").read_text()[-3000:]
            for worker in workers:  # let them run on: they must notice the lost parent and exit
                with contextlib.suppress(psutil.NoSuchProcess):
                    worker.resume()
        assert workers, "the seeds ran in worker processes"
        deadline = time.monotonic() + 15
        while not all(gone(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert all(gone(w) for w in workers), "worker processes outlived the killed experiment"
        assert_whole_outputs(out)
        for earlier in before_each_run:  # nothing finished before was redone or rewritten
            now = stage_records(out)
            assert all(now[name] == record for name, record in earlier.items())

    assert len(before_each_run) >= 2, "killed at least twice"
    before_last = stage_records(out)
    result = subprocess.run(command, capture_output=True, text=True, env=ENV, timeout=RUN_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "repadapt-experiment: pendulum-cartpole done" in result.stdout
    now = stage_records(out)
    assert all(now[name] == record for name, record in before_last.items())
    results = json.loads((out / "results.json").read_text())
    ran = {f"{name.replace('/', '__')}.json" for name in results["this_run"]["stages_run"]}
    assert ran == set(now) - set(before_last), "the last run redid finished stages"
    assert len(now) == 12 and set(results["seeds"]) == {"0", "1"}
    assert (out / "report.md").read_text().startswith("# repadapt-experiment")

    uninterrupted = json.loads((whole / "results.json").read_text())["seeds"]["0"]
    assert_same_outcome(results["seeds"]["0"], uninterrupted, "seed0")


def hold_lock(out: Path, seconds: float) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(out), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_experiment_on_the_same_output_is_refused_naming_the_first(tmp_path, capsys):
    from eval.protocol.cli import main

    holder = hold_lock(tmp_path, 60)
    try:
        assert main([*cli_flags({**SMALL, "seeds": [0]}), f"--output_dir={tmp_path}"]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"repadapt-experiment: error: --output_dir={tmp_path} is in use by another ")
        assert f"(pid {holder.pid} on {os.uname().nodename}, started " in err
        assert not (tmp_path / "settings.json").exists() and not (tmp_path / "stages").exists()
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_of_a_killed_experiment_is_taken_over(tmp_path):
    from eval.protocol.lock import output_lock

    holder = hold_lock(tmp_path, 60)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert json.loads((tmp_path / ".lock").read_text())["pid"] == holder.pid  # left behind, not held
    with output_lock(tmp_path):
        assert json.loads((tmp_path / ".lock").read_text())["pid"] == os.getpid()
    assert not (tmp_path / ".lock").exists()


def test_of_runs_started_at_once_on_one_output_exactly_one_gets_it(tmp_path):
    racers = [
        subprocess.Popen(
            [sys.executable, "-c", HOLD_LOCK, str(tmp_path), "4"], stdout=subprocess.PIPE, text=True
        )
        for _ in range(4)
    ]
    outcomes = sorted(p.communicate(timeout=60)[0].split()[0] for p in racers)
    assert outcomes == ["held", "refused", "refused", "refused"]
