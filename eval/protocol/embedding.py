"""The paper's Figure 7: task embeddings of source and target states after adaptation, by t-SNE.

Besides the picture, two numbers for how well E separates the tasks without being told which
task a state belongs to: the silhouette score of the embeddings labelled by task (cosine
distance, the geometry L_E trains), and the 5-fold accuracy of a linear probe predicting the task.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

MAX_STATES_PER_TASK = 300


def embed_dataset_states(
    checkpoint: str, merged_root: str, seed: int
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Embeddings z of (up to 300 per task) states of the merged dataset, their task labels, names."""
    import torch

    from dataset_tools.dataset_io import load_frames
    from policies.repadapt.modeling_repadapt import RepAdaptPolicy

    policy = RepAdaptPolicy.from_pretrained(checkpoint)
    policy.eval()
    frames = load_frames("local/merged", merged_root)
    rng = np.random.default_rng(seed)
    names = sorted(set(frames.task))
    zs, labels = [], []
    tasks = np.array(frames.task)
    for label, name in enumerate(names):
        idx = np.flatnonzero(tasks == name)
        idx = rng.choice(idx, size=min(len(idx), MAX_STATES_PER_TASK), replace=False)
        with torch.no_grad():
            z = policy.embed(torch.as_tensor(frames.state[idx]), [name] * len(idx)).cpu().numpy()
        zs.append(z)
        labels.append(np.full(len(idx), label))
    return np.concatenate(zs), np.concatenate(labels), names


def separation(z: np.ndarray, labels: np.ndarray, seed: int) -> dict[str, float]:
    from sklearn.linear_model import LogisticRegression
    from sklearn.metrics import silhouette_score
    from sklearn.model_selection import cross_val_score

    probe = LogisticRegression(max_iter=2000)
    accuracy = cross_val_score(probe, z, labels, cv=5).mean()
    return {
        "silhouette_cosine": float(silhouette_score(z, labels, metric="cosine")),
        "linear_probe_accuracy": float(accuracy),
    }


def tsne_plot(z: np.ndarray, labels: np.ndarray, names: list[str], seed: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.manifold import TSNE

    xy = TSNE(n_components=2, random_state=seed, init="pca", perplexity=30).fit_transform(z)
    fig, ax = plt.subplots(figsize=(5, 4.5), dpi=120)
    for label, name in enumerate(names):
        sel = labels == label
        ax.scatter(xy[sel, 0], xy[sel, 1], s=5, alpha=0.6, label=name)
    ax.set_title("Task embeddings after adaptation (t-SNE)")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(markerscale=3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def embedding_stage(run, checkpoint: str, data: dict[str, Any]) -> dict[str, Any]:
    def compute(work: Path) -> dict[str, Any]:
        z, labels, names = embed_dataset_states(checkpoint, data["merged_root"], run.seed)
        plot = work / "tsne.png"
        tsne_plot(z, labels, names, run.seed, plot)
        return {
            **separation(z, labels, run.seed),
            "plot": str(plot),
            "states_per_task": int(len(z) // len(names)),
        }

    return run.stage("embedding/repadapt", compute)
