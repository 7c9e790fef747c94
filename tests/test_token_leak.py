"""A Hub token in the environment (``HF_TOKEN``) never lands in a log, metrics file, report, Rerun
recording, checkpoint or dataset: the whole pipeline runs with a sentinel token, then every file it
wrote (binary ones too) and everything it printed or logged is searched for it."""

from __future__ import annotations

import logging
import sys
import uuid

import pytest

from dataset_tools.cli import main as data_main
from eval.cli import main as eval_main
from eval.protocol.cli import main as experiment_main
from policies.repadapt import train_fast

pytestmark = pytest.mark.usefixtures("keep_logging")


def test_the_hub_token_appears_in_no_output(fake_hub, tmp_path, monkeypatch, capfd, caplog):
    token = f"hf_SENTINEL{uuid.uuid4().hex}"
    monkeypatch.setenv("HF_TOKEN", token)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf_home"))
    monkeypatch.chdir(tmp_path)
    caplog.set_level(logging.INFO)
    data = tmp_path / "data"

    assert (
        data_main(
            ["record", "--task=pendulum", "--num_episodes=2", "--repo_id=tester/leak", f"--root={data}"]
        )
        == 0
    )
    assert data_main(["push", "--repo_id=tester/leak", f"--root={data}"]) == 0
    assert any(token in header for header in fake_hub.authorizations)  # the token was really used
    assert data_main(["pull", "--repo_id=tester/leak", f"--root={tmp_path / 'pulled'}"]) == 0
    assert (
        data_main(["push", "--repo_id=tester/leak", f"--root={data}", f"--remote={tmp_path / 'remote'}"]) == 0
    )

    run = tmp_path / "run"
    monkeypatch.setattr(
        sys,
        "argv",
        ["repadapt-train", "--policy.type=repadapt", "--policy.device=cpu", "--policy.push_to_hub=false",
         "--dataset.repo_id=tester/leak", f"--dataset.root={data}", f"--output_dir={run}", "--steps=4",
         "--batch_size=16", "--save_freq=2", "--log_freq=1"],
    )  # fmt: skip
    train_fast.main()
    checkpoint = run / "checkpoints" / "last" / "pretrained_model"
    assert (checkpoint / "model.safetensors").is_file()

    metrics, rrd = tmp_path / "metrics.json", tmp_path / "rollouts.rrd"
    argv = [f"--policy.path={checkpoint}", "--task=pendulum", "--num_episodes=2", "--batch_size=2"]
    argv += [f"--output={metrics}", f"--rerun={rrd}", "--rerun_episodes=1", "--progress=false"]
    assert eval_main(argv) == 0
    assert rrd.stat().st_size > 1000

    out = tmp_path / "experiment"  # bc_review: train, adapt, evaluate with Rerun, report (no slow t-SNE)
    tiny = [f"--output_dir={out}", "--seeds=[0]", "--source_episodes=1", "--target_episodes=1"]
    tiny += [
        "--eval_episodes=2",
        "--source_steps=4",
        "--adapt_steps=4",
        "--batch_size=16",
        "--rerun_episodes=1",
    ]
    tiny += ["--eval_batch_size=2", "--jobs=1", "--methods=[bc_review]"]
    assert experiment_main(tiny) == 0
    assert (out / "report.md").is_file() and list(out.rglob("*.rrd"))

    captured = capfd.readouterr()
    forms = [token.encode(), token.encode("utf-16-le")]
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert len(files) > 50  # datasets, checkpoints, metrics, recordings, report, stage records
    leaks = [str(p) for p in files for form in forms if form in p.read_bytes()]
    assert not leaks, leaks
    for text in (captured.out, captured.err, caplog.text):
        assert token not in text
