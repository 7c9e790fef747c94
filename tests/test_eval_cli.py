"""repadapt-eval's command line: flags, the summary, compare, and a clear message for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_eval_support import rename_checkpoint_task, save_repadapt_checkpoint

from eval.cli import EXIT_BAD_INPUT, main

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def checkpoint(recorded, tmp_path_factory):
    return save_repadapt_checkpoint(
        recorded("pendulum", 2), tmp_path_factory.mktemp("ckpt") / "pretrained_model"
    )


def _fails_with(capsys, argv: list[str], *fragments: str) -> str:
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("repadapt-eval: error: "), err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err
    return err


def test_cli_writes_metrics_and_prints_a_one_line_summary(tmp_path, capsys):
    out = tmp_path / "sub" / "metrics.json"
    argv = [
        "--policy.path=expert:pendulum",
        "--task=pendulum",
        "--num_episodes=2",
        "--seed=5",
        "--batch_size=1",
        f"--output={out}",
        "--progress=false",
    ]
    assert main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and "success 100.0% (2/2)" in lines[0] and str(out) in lines[0]
    metrics = json.loads(out.read_text())
    assert [e["seed"] for e in metrics["episodes"]] == [5, 6] and metrics["policy"][
        "name"
    ] == "expert:pendulum"


def test_run_dir_of_a_training_resolves_to_its_last_checkpoint(checkpoint, tmp_path, capsys):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "last").symlink_to(checkpoint.parent)
    argv = [
        f"--policy.path={run}",
        "--task=pendulum",
        "--num_episodes=1",
        "--batch_size=1",
        f"--output={tmp_path / 'm.json'}",
        "--progress=false",
    ]
    assert main(argv) == 0
    assert json.loads((tmp_path / "m.json").read_text())["policy"]["path"].endswith("pretrained_model")


def test_missing_checkpoint_names_the_flag_and_path(tmp_path, capsys):
    _fails_with(
        capsys,
        [f"--policy.path={tmp_path / 'nope'}", "--task=pendulum"],
        f"--policy.path={tmp_path / 'nope'} does not exist",
    )


def test_directory_without_config_is_not_a_lerobot_policy(tmp_path, capsys):
    (tmp_path / "model.safetensors").write_bytes(b"")
    _fails_with(
        capsys, [f"--policy.path={tmp_path}", "--task=pendulum"], "is not a LeRobot policy checkpoint"
    )


def test_config_json_of_something_else_is_refused(tmp_path, capsys):
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "bert"}))
    _fails_with(capsys, [f"--policy.path={tmp_path}", "--task=pendulum"], "is not a LeRobot policy config")


def test_corrupt_weights_are_reported_not_traced_back(checkpoint, tmp_path, capsys):
    bad = tmp_path / "pretrained_model"
    rename_checkpoint_task(checkpoint, bad, "pendulum")
    (bad / "model.safetensors").write_bytes(b"not safetensors")
    _fails_with(capsys, [f"--policy.path={bad}", "--task=pendulum"], "could not load the LeRobot policy")


def test_policy_that_does_not_know_the_task_is_refused(checkpoint, capsys):
    _fails_with(
        capsys,
        [f"--policy.path={checkpoint}", "--task=door"],
        "knows the tasks ['pendulum'], not --task=door",
    )


def test_state_dimension_mismatch_is_refused(checkpoint, tmp_path, capsys):
    wrong = rename_checkpoint_task(checkpoint, tmp_path / "pretrained_model", "cartpole")  # 3 dims, not 4
    _fails_with(capsys, [f"--policy.path={wrong}", "--task=cartpole"], "state/action dims (3, 1)", "(4, 1)")


def test_expert_of_another_sized_task_is_refused(capsys):
    _fails_with(capsys, ["--policy.path=expert:door", "--task=hammer"], "--policy.path=expert:door", "hammer")


def test_unknown_task_is_refused(capsys):
    _fails_with(capsys, ["--policy.path=expert:pendulum", "--task=flying"], "--task=flying", "unknown task")


def test_unwritable_output_is_refused_before_any_episode(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    _fails_with(
        capsys,
        ["--policy.path=expert:pendulum", "--task=pendulum", f"--output={blocker}/m.json"],
        f"--output={blocker}/m.json is not writable",
    )


def test_missing_task_flag_is_refused(capsys):
    _fails_with(capsys, ["--policy.path=expert:pendulum"], "--task is required")


def test_compare_metrics_files_reports_the_deterioration(tmp_path, capsys):
    def write(name: str, successes: int, ret: float) -> Path:
        path = tmp_path / name
        path.write_text(json.dumps({"task": "door", "success_rate": successes / 10, "return_mean": ret}))
        return path

    out = tmp_path / "deterioration.json"
    argv = [
        "compare",
        f"--before={write('b.json', 10, 200.0)}",
        f"--after={write('a.json', 6, 150.0)}",
        f"--output={out}",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "deterioration 40.0 points, 40.0% relative" in printed
    result = json.loads(out.read_text())
    assert result["success_points"] == pytest.approx(40.0) and result["return_drop"] == pytest.approx(50.0)


def test_compare_of_two_tasks_is_refused(tmp_path, capsys):
    for name, task in (("b.json", "door"), ("a.json", "hammer")):
        (tmp_path / name).write_text(json.dumps({"task": task, "success_rate": 1.0, "return_mean": 1.0}))
    _fails_with(
        capsys,
        ["compare", f"--before={tmp_path / 'b.json'}", f"--after={tmp_path / 'a.json'}"],
        "compare one task",
    )


def test_compare_evaluates_checkpoints_on_the_fly_with_the_same_seeds(capsys):
    argv = [
        "compare",
        "--before=expert:pendulum",
        "--after=expert:pendulum",
        "--task=pendulum",
        "--num_episodes=1",
        "--batch_size=1",
        "--progress=false",
    ]
    assert main(argv) == 0
    assert "deterioration 0.0 points" in capsys.readouterr().out


def test_module_entry_point_exits_non_zero_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "eval.cli", f"--policy.path={tmp_path / 'nope'}", "--task=pendulum"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == EXIT_BAD_INPUT
    assert "does not exist" in proc.stderr and "Traceback" not in proc.stderr


def test_checkpoint_from_repadapt_train_evaluates_end_to_end(recorded, tmp_path, monkeypatch, capsys):
    from policies.repadapt.train_fast import main as train_main

    root = recorded("pendulum", 2)
    run = tmp_path / "run"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "repadapt-train",
            "--policy.type=repadapt",
            "--dataset.repo_id=local/pendulum",
            f"--dataset.root={root}",
            "--steps=20",
            "--batch_size=64",
            f"--output_dir={run}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--wandb.enable=false",
            "--log_freq=0",
        ],
    )
    train_main()
    out = tmp_path / "metrics.json"
    argv = [
        f"--policy.path={run}/checkpoints/last/pretrained_model",
        "--task=pendulum",
        "--num_episodes=2",
        "--batch_size=2",
        f"--output={out}",
        "--progress=false",
    ]
    assert main(argv) == 0
    metrics = json.loads(out.read_text())
    assert metrics["policy"]["type"] == "repadapt" and metrics["num_episodes"] == 2
    assert [e["seed"] for e in metrics["episodes"]] == [1000, 1001]  # the demonstrations used seeds 0, 1


def test_a_flag_that_does_not_parse_is_a_message_not_a_traceback(capsys):
    _fails_with(
        capsys,
        ["--policy.path=expert:pendulum", "--task=pendulum", "--num_episodes=many"],
        "num_episodes",
        "many",
    )
