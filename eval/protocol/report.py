"""``report.md`` with the paper's Tables 3-6 in its layout (mean ± std over seeds), and the plots."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from eval.protocol import paper
from eval.protocol.config import LAMBDA_PREFIX, get_method, lambda_variant_of

TABLE_METHODS = [
    "repadapt",
    "repadapt_paper",
    "repadapt_cosine",
    "repadapt_light_adversarial",
    "repadapt_averaged",
    "repadapt_finetune",
    "no_contrastive",
    "no_adversarial",
    "bc_finetune",
    "bc_review",
    "joint",
    "act_finetune",
    "ppo_finetune",
    "expert",
]
# Our rows that stand for a row of the paper's tables.
PAPER_ROW = {
    "repadapt": "proposed",
    "repadapt_paper": "proposed",
    "repadapt_finetune": "proposed_finetune",
    "ppo_finetune": "ppo_finetune",
}
PAPER_SOURCE_ROW = {"repadapt": "proposed", "repadapt_paper": "proposed", "ppo_finetune": "ppo"}


def _collect(results: dict[str, Any], method: str, path: tuple[str, ...]) -> list[float]:
    values = []
    for seed in results["seeds"].values():
        node: Any = seed["methods"].get(method)
        for key in path:
            node = node.get(key) if isinstance(node, dict) else None
        if node is not None:
            values.append(float(node))
    return values


def _ms(values: list[float], scale: float = 1.0, digits: int = 1) -> str:
    if not values:
        return "—"
    arr = np.asarray(values) * scale
    return f"{arr.mean():.{digits}f} ± {arr.std():.{digits}f}"


def _lambda_of(name: str) -> float | None:
    return get_method(name).review_prob if name.startswith(LAMBDA_PREFIX) else None


def _methods(results: dict[str, Any]) -> list[str]:
    present = {m for s in results["seeds"].values() for m in s["methods"]}
    sweep = sorted((m for m in present if m.startswith(LAMBDA_PREFIX)), key=_lambda_of)
    ordered = []
    for m in TABLE_METHODS:  # each method, then itself at other λ
        variants = sorted(
            (v for v in present if lambda_variant_of(v) == m), key=lambda v: get_method(v).review_prob
        )
        ordered += ([m] if m in present else []) + variants
    return ordered + sweep


def summary_table(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per method: mean/std over seeds of each headline number (also stored in results.json)."""
    rows = {}
    for m in _methods(results):
        rows[m] = {}
        for name, path, scale in (
            ("source_success_before", ("source_before", "success_rate"), 100),
            ("source_return_before", ("source_before", "return_mean"), 1),
            ("target_success_after", ("target_after", "success_rate"), 100),
            ("target_return_after", ("target_after", "return_mean"), 1),
            ("source_success_after", ("source_after", "success_rate"), 100),
            ("source_return_after", ("source_after", "return_mean"), 1),
            ("deterioration_points", ("deterioration_points",), 1),
            ("adapt_s_per_epoch", ("adapt", "s_per_epoch"), 1),
            ("adapt_train_s", ("adapt", "train_s"), 1),
        ):
            v = np.asarray(_collect(results, m, path)) * scale
            rows[m][name] = {"mean": float(v.mean()), "std": float(v.std()), "n": len(v)} if len(v) else None
    return rows


def _label(results: dict[str, Any], method: str) -> str:
    """The method's label, with its number of seeds where it ran on fewer than the others."""
    n, total = sum(method in s["methods"] for s in results["seeds"].values()), len(results["seeds"])
    return get_method(method).label + (f" ({n} of {total} seeds)" if n < total else "")


def _paper_cells(table: dict[str, Any], method: str, rows: dict[str, str]) -> list[str]:
    """The paper's success % and return ± std for the row that ``method`` stands for, or dashes."""
    ref = table.get(rows.get(method, ""))
    return [str(ref[0]), f"{ref[1]:.2f} ± {ref[2]:.2f}"] if ref else ["—", "—"]


def _table(results: dict[str, Any], methods: list[str], header: list[str], cells) -> list[str]:
    """A markdown table: one row per method, ``cells(method)`` its cells after the label (None: skip)."""
    lines = ["| method | " + " | ".join(header) + " |", "|" + " --- |" * (len(header) + 1)]
    for m in methods:
        row = cells(m)
        if row is not None:
            lines.append(f"| {_label(results, m)} | " + " | ".join(row) + " |")
    return lines


def _paper_tables(results: dict[str, Any], methods: list[str]) -> list[str]:
    """Tables 3-6 of the paper, our methods' rows with the paper's figures beside them."""
    cfg = results["config"]
    source, target = cfg["source_task"], cfg["target_task"]

    def get(m: str, *path: str) -> list[float]:
        return _collect(results, m, path)

    p3, p4 = paper.SOURCE.get(source, {}), paper.TARGET.get(target, {})
    p5 = paper.DETERIORATION.get(source, {})
    p6 = paper.EPOCH_SECONDS.get(results.get("pair", ""), {})
    success_return = ["success %", "return", "paper: success %", "paper: return"]
    lines = [f"## Table 3: source task ({source}) before adaptation", ""]
    lines += _table(
        results,
        methods,
        success_return,
        lambda m: (
            [
                _ms(get(m, "source_before", "success_rate"), 100),
                _ms(get(m, "source_before", "return_mean")),
                *_paper_cells(p3, m, PAPER_SOURCE_ROW),
            ]
            if get(m, "source_before", "success_rate")
            else None
        ),
    )
    lines += ["", f"## Table 4: target task ({target}) after adaptation", ""]
    lines += _table(
        results,
        methods,
        success_return,
        lambda m: [
            _ms(get(m, "target_after", "success_rate"), 100),
            _ms(get(m, "target_after", "return_mean")),
            *_paper_cells(p4, m, PAPER_ROW),
        ],
    )
    lines += [
        "",
        f"## Table 5: source task ({source}) after adaptation: deterioration",
        "",
        "Deterioration = source success before minus after adaptation, in points (lower is better).",
        "",
    ]
    lines += _table(
        results,
        methods,
        ["source success after %", "deterioration (points)", "paper: deterioration"],
        lambda m: [
            _ms(get(m, "source_after", "success_rate"), 100),
            _ms(get(m, "deterioration_points")),
            str(p5.get(PAPER_ROW.get(m, ""), "—")),
        ],
    )
    lines += [
        "",
        "## Table 6: training time of adaptation",
        "",
        "Seconds per epoch over the adaptation (merged) dataset, and the adaptation's total wall time, "
        "on this machine's 2 CPU cores (the paper: a GTX 1080 Ti). ACT runs through lerobot-train; PPO's "
        "time is for its environment-step budget, not epochs.",
        "",
    ]
    lines += _table(
        results,
        [m for m in methods if m != "expert"],
        ["s / epoch", "adaptation wall s", "paper: s / epoch"],
        lambda m: [
            _ms(get(m, "adapt", "s_per_epoch"), digits=3),
            _ms(get(m, "adapt", "train_s")),
            str(p6.get(PAPER_ROW.get(m, ""), "—")),
        ],
    )
    return lines


def lambda_sweep(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Target success and source deterioration per λ of the agent (section 4.2's trade-off)."""
    cfg = results["config"]
    by_lambda = {0.0: "repadapt_finetune", float(cfg["review_prob"]): "repadapt"}
    for m in _methods(results):
        if m.startswith(LAMBDA_PREFIX):
            by_lambda[_lambda_of(m)] = m
    rows = []
    for lam, m in sorted(by_lambda.items()):
        target = _collect(results, m, ("target_after", "success_rate"))
        drop = _collect(results, m, ("deterioration_points",))
        if target and drop:
            rows.append(
                {
                    "lambda": lam,
                    "method": m,
                    "seeds": len(target),
                    "target_success_mean": 100 * float(np.mean(target)),
                    "target_success_std": 100 * float(np.std(target)),
                    "deterioration_mean": float(np.mean(drop)),
                    "deterioration_std": float(np.std(drop)),
                }
            )
    return rows


def _lambda_section(results: dict[str, Any], plots: dict[str, str]) -> list[str]:
    rows = lambda_sweep(results)
    if len(rows) < 3:
        return []
    lines = [
        "",
        "## λ sweep: target success against source deterioration",
        "",
        "The agent from the same source checkpoint, adapted with each λ (the probability of a review "
        "iteration, Algorithm 2); λ = 0 is fine-tuning.",
        "",
        "| λ | seeds | target success % | source deterioration (points) |",
        "| --- | --- | --- | --- |",
    ]
    lines += [
        f"| {r['lambda']:g} | {r['seeds']} | {r['target_success_mean']:.1f} ± "
        f"{r['target_success_std']:.1f} | {r['deterioration_mean']:.1f} ± {r['deterioration_std']:.1f} |"
        for r in rows
    ]
    if "lambda" in plots:
        lines += ["", f"![λ sweep]({plots['lambda']})"]
    return lines


def plot_lambda_sweep(results: dict[str, Any], path: Path) -> bool:
    rows = lambda_sweep(results)
    if len(rows) < 3:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.8), dpi=120)
    x = [r["deterioration_mean"] for r in rows]
    y = [r["target_success_mean"] for r in rows]
    ax.errorbar(
        x,
        y,
        xerr=[r["deterioration_std"] for r in rows],
        yerr=[r["target_success_std"] for r in rows],
        fmt="o-",
        capsize=3,
    )
    for r, xi, yi in zip(rows, x, y, strict=True):
        ax.annotate(f"λ={r['lambda']:g}", (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=8)
    ax.set_xlabel("source deterioration (points, lower is better)")
    ax.set_ylabel("target success %")
    ax.set_ylim(-5, 105)
    fig.tight_layout()
    _save_figure(fig, path)
    return True


def _save_figure(fig, path: Path) -> None:
    """Write a figure through a temporary file, so a killed run never leaves a truncated PNG."""
    import matplotlib.pyplot as plt

    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    os.replace(tmp, path)


def write_report(results: dict[str, Any], out: Path, plots: dict[str, str]) -> Path:
    cfg = results["config"]
    methods = _methods(results)
    seeds = list(results["seeds"])
    lines = [
        f"# repadapt-experiment: {cfg['source_task']} → {cfg['target_task']}",
        "",
        f"Seeds {', '.join(seeds)}; {cfg['source_episodes']} source and {cfg['target_episodes']} target "
        f"demonstrations per seed (expert noise {cfg['expert_noise']}); {cfg['eval_episodes']} evaluation "
        f"episodes per policy and task; preset `{cfg['preset']}`; λ = {cfg['review_prob']}; "
        f"{cfg['source_steps']} source and {cfg['adapt_steps']} adaptation steps at batch "
        f"{cfg['batch_size']}. "
        "Numbers are mean ± std over seeds. The paper's figures (Sensors 2022) stand beside ours where it "
        "reports the same row (for the agent with our defaults and with the paper's losses alike).",
        "",
        *_paper_tables(results, methods),
        *_lambda_section(results, plots),
    ]
    emb = [
        s["methods"]["repadapt"].get("embedding")
        for s in results["seeds"].values()
        if "repadapt" in s["methods"]
    ]
    emb = [e for e in emb if e]
    if emb:
        lines += [
            "",
            "## Figure 7: task embeddings after adaptation",
            "",
            f"Silhouette score (cosine) of the embeddings labelled by task: "
            f"{_ms([e['silhouette_cosine'] for e in emb], digits=3)}; linear-probe accuracy of the task "
            f"from z (5-fold): {_ms([100 * e['linear_probe_accuracy'] for e in emb])} %.",
            "",
        ]
        if "tsne" in plots:
            lines.append(f"![t-SNE of task embeddings]({plots['tsne']})")
    if "curve" in plots:
        lines += [
            "",
            "## Figure 3: success during adaptation",
            "",
            f"Source and target success ({cfg['curve_episodes']} episodes each) of adaptation checkpoints "
            f"every {cfg['curve_every']} steps, mean over seeds.",
            "",
            f"![adaptation curves]({plots['curve']})",
        ]
    stage_s = results.get("stage_wall_s", {})
    by_kind: dict[str, float] = {}
    for name, wall in stage_s.items():
        parts = name.split("/")
        kind = parts[1] if len(parts) > 1 else name
        by_kind[kind] = by_kind.get(kind, 0.0) + wall
    lines += ["", "## Time of each stage", "", "| stage kind | total wall s (all seeds) |", "| --- | --- |"]
    lines += [f"| {k} | {v:.1f} |" for k, v in sorted(by_kind.items())]
    lines += [f"| **all stages** | {sum(by_kind.values()):.1f} |", ""]
    run = results.get("this_run", {})
    lines += [
        f"Stage times add up the seeds, which ran {cfg.get('jobs', 1)} at a time in parallel processes. "
        f"The command's own wall time: {run.get('wall_s', float('nan')):.0f} s "
        f"({len(run.get('stages_run', []))} stages run, "
        f"{run.get('stages_skipped', 0)} resumed from earlier runs).",
        "",
    ]
    ppo_budget = cfg.get("ppo_steps")
    if "ppo_finetune" in methods:
        lines += [
            f"PPO's budget: {ppo_budget} environment steps on the source, then {ppo_budget} on the target "
            "(stable-baselines3 defaults)."
        ]
    if "act_finetune" in methods:
        lines += [f"ACT's budget: {cfg['act_steps']} lerobot-train steps per stage."]
    lines += ["", f"Versions: {results.get('versions')}", ""]
    path = out / "report.md"
    tmp = path.with_name(f".report.md.tmp-{os.getpid()}")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path


def plot_curves(results: dict[str, Any], path: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=120)
    drew = False
    for m, style in (("repadapt", "-"), ("repadapt_finetune", "--")):
        curves = [
            s["methods"][m]["curve"]
            for s in results["seeds"].values()
            if m in s["methods"] and "curve" in s["methods"][m]
        ]
        if not curves:
            continue
        steps = [row["step"] for row in curves[0]]
        for role, colour in (("source", "tab:blue"), ("target", "tab:orange")):
            values = np.array([[row[role] for row in c] for c in curves]) * 100
            ax.plot(steps, values.mean(0), style, color=colour, label=f"{get_method(m).label}: {role}")
            drew = True
    if not drew:
        plt.close(fig)
        return False
    ax.set_xlabel("adaptation step")
    ax.set_ylabel("success %")
    ax.set_ylim(-5, 105)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save_figure(fig, path)
    return True


def write_outputs(results: dict[str, Any], out: Path) -> None:
    import shutil

    plots: dict[str, str] = {}
    if plot_curves(results, out / "figure3_adaptation.png"):
        plots["curve"] = "figure3_adaptation.png"
    if plot_lambda_sweep(results, out / "lambda_sweep.png"):
        plots["lambda"] = "lambda_sweep.png"
    tsne = [
        s["methods"]["repadapt"]["embedding"]["plot"]
        for s in results["seeds"].values()
        if "embedding" in s["methods"].get("repadapt", {})
    ]
    if tsne:
        tmp = out / f".figure7_tsne.png.tmp-{os.getpid()}"
        shutil.copy(tsne[0], tmp)
        os.replace(tmp, out / "figure7_tsne.png")
        plots["tsne"] = "figure7_tsne.png"
    results["summary"] = summary_table(results)
    from eval.protocol.stages import write_json_atomic

    write_json_atomic(out / "results.json", results)
    write_report(results, out, plots)
