"""repadapt-experiment end to end on tiny sizes: outputs, resuming, the output lock, bad flags."""

from __future__ import annotations

import json
import os

import pytest
from safetensors.torch import load_file

from eval.protocol.cli import main
from eval.protocol.config import ExperimentConfig
from eval.protocol.runner import run_experiment

TINY = dict(
    pair="pendulum-cartpole",
    seeds=[0],
    source_episodes=2,
    target_episodes=2,
    eval_episodes=4,
    source_steps=40,
    adapt_steps=40,
    batch_size=64,
    curve_every=20,
    curve_episodes=2,
    methods=["repadapt", "repadapt_finetune", "bc_review", "expert"],
    rerun_episodes=1,
    eval_batch_size=2,
    jobs=1,
)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiment")
    results = run_experiment(ExperimentConfig(output_dir=str(out), **TINY), progress=False)
    return out, results


def test_experiment_writes_results_report_plots_and_recordings(finished):
    out, results = finished
    saved = json.loads((out / "results.json").read_text())
    seed = saved["seeds"]["0"]
    assert set(seed["methods"]) == {"repadapt", "repadapt_finetune", "bc_review", "expert"}
    agent = seed["methods"]["repadapt"]
    assert agent["source_before"]["num_episodes"] == 4 and agent["target_after"]["task"] == "cartpole"
    assert "deterioration_points" in agent and agent["adapt"]["review_prob"] == 0.1
    assert seed["methods"]["repadapt_finetune"]["adapt"]["review_prob"] == 0.0
    assert [row["step"] for row in agent["curve"]] == [0, 20, 40]
    assert 0 <= agent["embedding"]["linear_probe_accuracy"] <= 1
    assert saved["summary"]["expert"]["target_success_after"]["mean"] == 100.0
    report = (out / "report.md").read_text()
    for heading in ("Table 3", "Table 4", "Table 5", "Table 6", "Figure 3", "Figure 7"):
        assert heading in report
    assert "| Expert | 100.0 ± 0.0 |" in report
    assert (out / "figure3_adaptation.png").stat().st_size > 1000
    assert (out / "figure7_tsne.png").stat().st_size > 1000
    assert agent["target_after"]["rerun"] and os.path.exists(agent["target_after"]["rerun"])


def test_demonstration_and_evaluation_seeds_never_overlap(finished):
    out, _ = finished
    from policies.repadapt.task_spec import read_task_specs

    saved = json.loads((out / "results.json").read_text())
    data = saved["seeds"]["0"]["data"]
    demo = {
        s
        for root in (data["source_root"], data["target_root"])
        for spec in read_task_specs(root).values()
        for s in spec.seeds
    }
    metrics = json.loads((out / "work/seed0/eval/repadapt/cartpole/metrics.json").read_text())
    assert demo.isdisjoint(e["seed"] for e in metrics["episodes"])


def test_same_command_again_resumes_without_redoing_anything(finished):
    out, _ = finished
    again = run_experiment(ExperimentConfig(output_dir=str(out), **TINY), progress=False)
    assert again["this_run"]["stages_run"] == []
    assert again["this_run"]["stages_skipped"] > 10


# The output lock (one run per --output_dir, killed holders) is tested in test_faults.py.


@pytest.mark.parametrize(
    "flag, message",
    [
        ("--pair=pendulum-hammer", "--pair='pendulum-hammer': choose pendulum-cartpole, window, door-hammer"),
        ("--pair=pendulum:pendulum", "source and target must differ"),
        ("--review_prob=1.5", "--review_prob must lie in [0, 1], got 1.5"),
        ("--methods=[magic]", "--methods: unknown ['magic']"),
        ("--eval_episodes=0", "--eval_episodes must be >= 1"),
        ("--preset=fast", "--preset must be one of default, paper"),
        ("--lambdas=[0.2,2]", "--lambdas must lie in [0, 1], got [2.0]"),
        ("--methods=[repadapt_lambda7]", "--methods: unknown ['repadapt_lambda7']"),
        ("--methods=[bc_review_lambda2]", "--methods: unknown ['bc_review_lambda2']"),
    ],
)
def test_bad_flags_give_one_line_errors(flag, message, tmp_path, capsys):
    assert main([flag, f"--output_dir={tmp_path / 'x'}"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_resuming_with_other_settings_is_refused_naming_them(finished):
    out, _ = finished
    changed = {**TINY, "adapt_steps": 41}
    with pytest.raises(ValueError, match=r"other settings \(--adapt_steps: 40 there, 41 now\)"):
        run_experiment(ExperimentConfig(output_dir=str(out), **changed), progress=False)


def test_a_lambda_sweep_and_the_paper_preset_resume_into_the_same_report(finished):
    out, _ = finished
    more = {
        **TINY,
        "methods": [
            *TINY["methods"],
            "repadapt_paper",
            "repadapt_cosine",
            "repadapt_averaged",
            "bc_review_lambda0.5",
        ],
        "lambdas": [0.5],
    }
    results = run_experiment(ExperimentConfig(output_dir=str(out), **more), progress=False)
    ran = results["this_run"]["stages_run"]
    new = ("lambda0.5", "paper", "cosine", "averaged")  # bc_review_lambda0.5 reuses bc_review's source
    assert ran and all(any(k in stage for k in new) for stage in ran), ran
    averaged = next((out / "work/seed0/adapt/repadapt_averaged").rglob("model.safetensors"))
    assert json.loads((averaged.parent / "config.json").read_text())["ema_decay"] == 0.999
    assert int(load_file(averaged)["averaged.n_averaged"]) == TINY["source_steps"] + TINY["adapt_steps"]
    adapted = out / "work/seed0/adapt/repadapt_cosine"
    cosine = json.loads(next(adapted.rglob("train_config.json")).read_text())
    assert cosine["policy"]["lr_schedule"] == "cosine" and cosine["scheduler"]["num_warmup_steps"] == 0
    methods = results["seeds"]["0"]["methods"]
    assert methods["repadapt_lambda0.5"]["adapt"]["review_prob"] == 0.5
    assert methods["bc_review_lambda0.5"]["adapt"]["review_prob"] == 0.5
    assert methods["repadapt_paper"]["adapt"]["review_prob"] == 0.1
    paper_cfg = json.loads(next((out / "work/seed0/train/paper").rglob("config.json")).read_text())
    assert paper_cfg["bc_weight"] == 0.0 and paper_cfg["discriminator_input"] == "action"
    report = (out / "report.md").read_text()
    assert "## λ sweep" in report and "| 0.5 | 1 |" in report
    assert "| Agent, the paper's losses as written (preset paper) + review |" in report
    table3 = report.split("## Table 3")[1].split("## Table 4")[0]
    bc, bc_half = "| Behaviour cloning + review (λ) |", "| Behaviour cloning + review, λ = 0.5 |"
    assert table3.index(bc) < table3.index(bc_half)
    assert (out / "lambda_sweep.png").stat().st_size > 1000


def test_a_resumed_run_with_fewer_methods_keeps_the_earlier_ones_in_the_report(finished):
    out, first = finished
    fewer = {**TINY, "methods": ["expert"]}
    results = run_experiment(ExperimentConfig(output_dir=str(out), **fewer), progress=False)
    assert results["this_run"]["stages_run"] == []
    kept = json.loads((out / "results.json").read_text())["seeds"]["0"]["methods"]
    assert set(first["seeds"]["0"]["methods"]) <= set(kept)
    assert kept["repadapt"]["target_after"] == first["seeds"]["0"]["methods"]["repadapt"]["target_after"]
    assert "| Agent + repetition adaptation (ours) |" in (out / "report.md").read_text()


def test_report_only_writes_the_finished_methods_and_runs_nothing(finished, tmp_path):
    out, _ = finished
    more = {**TINY, "methods": [*TINY["methods"], "bc_finetune"], "ablation_seeds": [0], "report_only": True}
    results = run_experiment(ExperimentConfig(output_dir=str(out), **more), progress=False)
    assert results["this_run"]["stages_run"] == []
    assert "bc_finetune" not in results["seeds"]["0"]["methods"]
    assert "repadapt" in json.loads((out / "results.json").read_text())["seeds"]["0"]["methods"]
    (out / "stages" / "seed0__eval__curve__repadapt_finetune__40__cartpole.json").unlink()
    results = run_experiment(ExperimentConfig(output_dir=str(out), **more), progress=False)
    finetune = results["seeds"]["0"]["methods"]["repadapt_finetune"]
    assert "curve" not in finetune and finetune["target_after"]["task"] == "cartpole"
    with pytest.raises(FileNotFoundError, match=r"--report_only: .* holds no experiment"):
        run_experiment(ExperimentConfig(output_dir=str(tmp_path / "none"), **more), progress=False)


def test_ablations_run_on_the_ablation_seeds_only(tmp_path):
    cfg = {
        **TINY,
        "seeds": [0, 1],
        "methods": ["bc_review", "no_adversarial"],
        "lambdas": [0.5],
        "ablation_seeds": [1],
        "rerun_episodes": 0,
    }
    results = run_experiment(ExperimentConfig(output_dir=str(tmp_path), **cfg), progress=False)
    seeds = results["seeds"]
    assert set(seeds["0"]["methods"]) == {"bc_review"}
    assert set(seeds["1"]["methods"]) == {"bc_review", "no_adversarial", "repadapt_lambda0.5"}
    records = {p.name for p in (tmp_path / "stages").iterdir()}
    assert not any(r.startswith("seed0__") and ("no_adversarial" in r or "lambda" in r) for r in records)
    assert {"seed1__adapt__no_adversarial.json", "seed1__adapt__repadapt_lambda0.5.json"} <= records
    from eval.protocol.report import lambda_sweep

    rows = lambda_sweep(json.loads((tmp_path / "results.json").read_text()))
    assert [(r["lambda"], r["seeds"]) for r in rows] == [(0.5, 1)]  # its one seed
