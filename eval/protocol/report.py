"""``report.md`` with the paper's Tables 3-6 in its layout (mean ± std over seeds), and the plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from eval.protocol import paper
from eval.protocol.config import METHODS

TABLE_METHODS = [
    "repadapt",
    "repadapt_finetune",
    "bc_finetune",
    "bc_review",
    "joint",
    "act_finetune",
    "ppo_finetune",
    "expert",
]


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


def _methods(results: dict[str, Any]) -> list[str]:
    present = {m for s in results["seeds"].values() for m in s["methods"]}
    return [m for m in TABLE_METHODS if m in present]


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


def write_report(results: dict[str, Any], out: Path, plots: dict[str, str]) -> Path:
    cfg = results["config"]
    source, target = cfg["source_task"], cfg["target_task"]
    methods = _methods(results)
    seeds = list(results["seeds"])
    lines = [
        f"# repadapt-experiment: {source} → {target}",
        "",
        f"Seeds {', '.join(seeds)}; {cfg['source_episodes']} source and {cfg['target_episodes']} target "
        f"demonstrations per seed (expert noise {cfg['expert_noise']}); {cfg['eval_episodes']} evaluation "
        f"episodes per policy and task; preset `{cfg['preset']}`; λ = {cfg['review_prob']}; "
        f"{cfg['source_steps']} source and {cfg['adapt_steps']} adaptation steps at batch "
        f"{cfg['batch_size']}. "
        "Numbers are mean ± std over seeds. The paper's figures (Sensors 2022) stand beside ours where it "
        "reports the same row.",
        "",
        f"## Table 3: source task ({source}) before adaptation",
        "",
        "| method | success % | return | paper: success % | paper: return |",
        "| --- | --- | --- | --- | --- |",
    ]
    p3 = paper.SOURCE.get(source, {})
    paper_key = {"repadapt": "proposed", "repadapt_finetune": "proposed", "ppo_finetune": "ppo"}
    for m in methods:
        if not _collect(results, m, ("source_before", "success_rate")):
            continue
        ref = p3.get(paper_key.get(m, ""), None)
        lines.append(
            f"| {METHODS[m].label} | {_ms(_collect(results, m, ('source_before', 'success_rate')), 100)} | "
            f"{_ms(_collect(results, m, ('source_before', 'return_mean')))} | "
            f"{ref[0] if ref else '—'} | {f'{ref[1]:.2f} ± {ref[2]:.2f}' if ref else '—'} |"
        )
    p4 = paper.TARGET.get(target, {})
    paper_key4 = {
        "repadapt": "proposed",
        "repadapt_finetune": "proposed_finetune",
        "ppo_finetune": "ppo_finetune",
    }
    lines += [
        "",
        f"## Table 4: target task ({target}) after adaptation",
        "",
        "| method | success % | return | paper: success % | paper: return |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m in methods:
        ref = p4.get(paper_key4.get(m, ""), None)
        lines.append(
            f"| {METHODS[m].label} | {_ms(_collect(results, m, ('target_after', 'success_rate')), 100)} | "
            f"{_ms(_collect(results, m, ('target_after', 'return_mean')))} | "
            f"{ref[0] if ref else '—'} | {f'{ref[1]:.2f} ± {ref[2]:.2f}' if ref else '—'} |"
        )
    p5 = paper.DETERIORATION.get(source, {})
    lines += [
        "",
        f"## Table 5: source task ({source}) after adaptation: deterioration",
        "",
        "Deterioration = source success before minus after adaptation, in points (lower is better).",
        "",
        "| method | source success after % | deterioration (points) | paper: deterioration |",
        "| --- | --- | --- | --- |",
    ]
    for m in methods:
        ref = p5.get(paper_key4.get(m, ""), None)
        lines.append(
            f"| {METHODS[m].label} | {_ms(_collect(results, m, ('source_after', 'success_rate')), 100)} | "
            f"{_ms(_collect(results, m, ('deterioration_points',)))} | {ref if ref is not None else '—'} |"
        )
    p6 = paper.EPOCH_SECONDS.get(cfg.get("pair", ""), paper.EPOCH_SECONDS.get(results.get("pair", ""), {}))
    lines += [
        "",
        "## Table 6: training time of adaptation",
        "",
        "Seconds per epoch over the adaptation (merged) dataset, and the adaptation's total wall time, "
        "on this machine's 2 CPU cores (the paper: a GTX 1080 Ti). ACT runs through lerobot-train; PPO's "
        "time is for its environment-step budget, not epochs.",
        "",
        "| method | s / epoch | adaptation wall s | paper: s / epoch |",
        "| --- | --- | --- | --- |",
    ]
    for m in methods:
        if m == "expert":
            continue
        ref = p6.get(paper_key4.get(m, ""), None)
        lines.append(
            f"| {METHODS[m].label} | {_ms(_collect(results, m, ('adapt', 's_per_epoch')), digits=3)} | "
            f"{_ms(_collect(results, m, ('adapt', 'train_s')))} | {ref if ref is not None else '—'} |"
        )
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
    tmp = path.with_suffix(".md.tmp")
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
            ax.plot(steps, values.mean(0), style, color=colour, label=f"{METHODS[m].label}: {role}")
            drew = True
    if not drew:
        plt.close(fig)
        return False
    ax.set_xlabel("adaptation step")
    ax.set_ylabel("success %")
    ax.set_ylim(-5, 105)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def write_outputs(results: dict[str, Any], out: Path) -> None:
    import shutil

    plots: dict[str, str] = {}
    if plot_curves(results, out / "figure3_adaptation.png"):
        plots["curve"] = "figure3_adaptation.png"
    tsne = [
        s["methods"]["repadapt"]["embedding"]["plot"]
        for s in results["seeds"].values()
        if "embedding" in s["methods"].get("repadapt", {})
    ]
    if tsne:
        shutil.copy(tsne[0], out / "figure7_tsne.png")
        plots["tsne"] = "figure7_tsne.png"
    results["summary"] = summary_table(results)
    from eval.protocol.stages import write_json_atomic

    write_json_atomic(out / "results.json", results)
    write_report(results, out, plots)
