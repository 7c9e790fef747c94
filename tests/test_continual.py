"""repadapt-continual: a tiny real sequence (outputs, seeds, resume), the metrics, λ = 0, flag errors."""

from __future__ import annotations

import json

import pytest
import torch

from eval.protocol.continual import ContinualConfig, continual_metrics, main, run_continual

TASKS = ["pendulum", "cartpole", "window-open"]


def tiny(out, **kw) -> ContinualConfig:
    args = dict(
        tasks=TASKS,
        output_dir=str(out),
        demos=1,
        first_steps=20,
        adapt_steps=20,
        batch_size=32,
        eval_episodes=2,
        after_episodes=1,
        track_episodes=1,
        eval_batch_size=2,
        jobs=1,
    )
    return ContinualConfig(**{**args, **kw})


@pytest.fixture(scope="module")
def run(tmp_path_factory, one_torch_thread):
    out = tmp_path_factory.mktemp("continual") / "run"
    first = run_continual(tiny(out))
    return out, first


def test_outputs(run):
    out, results = run
    assert {"results.json", "report.md", "continual.png"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "results.json").read_text())["methods"].keys() == {
        "repadapt",
        "repadapt_per_task",
        "finetune",
        "joint",
    }
    for name in ("repadapt", "repadapt_per_task", "finetune"):
        r = results["methods"][name]
        assert [row["task"] for row in r["tasks"]] == TASKS
        assert r["average_forgetting"] == pytest.approx(
            continual_metrics([t["after"] for t in r["tasks"]], [t["final"] for t in r["tasks"]])[
                "average_forgetting"
            ]
        )
        assert r["tasks"][0]["after_episodes"] == 1 and r["tasks"][-1]["after_episodes"] == 2
        assert set(r["track"][1]) == {"pendulum"}  # after task 2, task 1 was tracked
    assert results["methods"]["repadapt"]["review_prob"] == 0.1
    assert results["methods"]["finetune"]["review_prob"] == 0.0
    for name, schedule in (("repadapt", "shared"), ("repadapt_per_task", "per_task")):
        assert results["methods"][name]["review_schedule"] == schedule
        last = json.loads((out / "stages" / f"{name}__adapt__02-window-open.json").read_text())
        config = json.loads((out / last["result"]["checkpoint"] / "config.json").read_text())
        assert config["review_schedule"] == schedule and config["review_prob"] == 0.1
    assert results["methods"]["joint"]["steps"] == 20 + 2 * 20
    report = (out / "report.md").read_text()
    assert "Continual World" in report and "| 3 | window-open |" in report


def test_evaluation_seeds_are_not_demonstration_seeds(run):
    out, _ = run
    demo = {
        s
        for p in (out / "stages").glob("data__0*.json")
        for s in json.loads(p.read_text())["result"]["seeds"]
    }
    evals = list((out / "work").rglob("metrics.json"))
    assert demo and evals
    for path in evals:
        seeds = {row["seed"] for row in json.loads(path.read_text())["episodes"]}
        assert seeds and not seeds & demo


def test_rerun_skips_every_stage(run):
    out, first = run
    again = run_continual(tiny(out))
    assert again["this_run"]["stages_run"] == []
    assert again["this_run"]["stages_skipped"] == len(first["this_run"]["stages_run"])
    assert again["methods"]["repadapt"]["tasks"] == first["methods"]["repadapt"]["tasks"]


def test_rerun_with_other_settings_is_refused(run, capsys):
    out, _ = run
    argv = [f"--tasks=[{','.join(TASKS)}]", f"--output_dir={out}", "--demos=1", "--adapt_steps=21"]
    assert main(argv) == 1
    assert "--adapt_steps" in capsys.readouterr().err


def test_output_lock(tmp_path, capsys):
    from eval.protocol.lock import output_lock

    with output_lock(tmp_path):
        assert main([f"--output_dir={tmp_path}", "--tasks=[pendulum,cartpole]"]) == 1
    assert "in use" in capsys.readouterr().err


def test_forgetting_arithmetic():
    m = continual_metrics(after=[1.0, 0.9, 0.8, 0.6], final=[0.5, 0.9, 1.0, 0.6])
    assert m["average_final_success"] == pytest.approx(0.75)
    assert m["average_after_success"] == pytest.approx(0.825)
    assert m["forgetting"] == pytest.approx([0.5, 0.0, -0.2, 0.0])
    assert m["average_forgetting"] == pytest.approx((0.5 + 0.0 - 0.2) / 3)  # first N - 1 tasks
    with pytest.raises(ValueError, match="as many"):
        continual_metrics([1.0], [1.0, 0.5])


def test_lambda_zero_learns_from_the_new_task_only():
    """Fine-tuning (λ = 0) never reviews, and the earlier tasks' actions never reach a gradient."""
    from policies.repadapt.algorithms import StepBatch, algorithm2_branch, algorithm2_target_step
    from policies.repadapt.networks import RepAdaptNetworks

    torch.manual_seed(0)
    assert not any(algorithm2_branch(0.0) for _ in range(2000))
    nets = RepAdaptNetworks(5, 2, 8, 16, 1, True)
    n = 12
    is_source = torch.arange(n) < 8  # 8 samples of known tasks, 4 of the new one
    base = StepBatch(
        torch.randn(n, 5), torch.randn(n, 2), torch.ones(n, 5), torch.ones(n, 2), is_source.long()
    )

    def grads(batch):
        nets.zero_grad()
        torch.manual_seed(1)
        algorithm2_target_step(nets, batch, is_source, 0.1, 1.0, True).total.backward()
        return [p.grad.clone() if p.grad is not None else torch.zeros_like(p) for p in nets.parameters()]

    def changed(field):
        values = getattr(base, field).clone()
        values[is_source] = torch.randn_like(values[is_source]) * 5
        return StepBatch(**{**vars(base), field: values})

    same = grads(base)
    for a, b in zip(same, grads(changed("action")), strict=True):
        assert torch.equal(a, b)  # old actions: no effect at all
    # old states enter as stop-gradient negatives of the contrastive term only
    assert any(not torch.equal(a, b) for a, b in zip(same, grads(changed("state")), strict=True))


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["--tasks=[pendulum]"], "--tasks"),
        (["--tasks=[pendulum,pendulum]"], "--tasks"),
        (["--tasks=[pendulum,no-such-task]"], "--tasks"),
        (["--methods=[repadapt,ewc]"], "--methods"),
        (["--review_prob=1.5"], "--review_prob"),
        (["--adapt_steps=0"], "--adapt_steps"),
        (["--after_episodes=-1"], "--after_episodes"),
        (["--eval_batch_size=0"], "--eval_batch_size"),
        (["--seed=-1"], "--seed"),
    ],
)
def test_flag_errors(argv, flag, capsys, tmp_path):
    assert main([f"--output_dir={tmp_path}", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("repadapt-continual: error:") and flag in err
