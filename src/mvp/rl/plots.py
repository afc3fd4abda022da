"""Success-rate curves over env steps from runs' metrics.jsonl, one line per run (or the mean and
range over seeds when runs share a label)."""

from __future__ import annotations

import collections
import json
import os
from collections.abc import Sequence

import numpy as np


def read_metrics(run_dir: str) -> list[dict]:
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def _draw(ax, runs: Sequence[tuple[str, str]], key: str, title: str) -> None:
    groups: dict[str, list[list[dict]]] = collections.defaultdict(list)
    for label, run_dir in runs:
        groups[label].append(read_metrics(run_dir))
    for label, group in groups.items():
        n = min(len(rows) for rows in group)
        steps = np.array([r["env_steps"] for r in group[0][:n]]) / 1e6
        values = np.array([[r[key] for r in rows[:n]] for rows in group])
        ax.plot(
            steps, values.mean(0), label=f"{label} (n={len(group)})" if len(group) > 1 else label
        )
        if len(group) > 1:
            ax.fill_between(steps, values.min(0), values.max(0), alpha=0.2)
    ax.set_xlabel("env steps (M)")
    ax.set_ylabel(key.replace("_", " "))
    if key == "success_rate":
        ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="lower right" if key == "success_rate" else "upper left", fontsize=8)


def plot_panels(
    panels: Sequence[tuple[str, Sequence[tuple[str, str]]]], out: str, key: str = "success_rate"
) -> None:
    """One panel per (title, runs) side by side; in each, runs sharing a label are drawn as
    their mean and min-max band over env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.5), dpi=120, squeeze=False)
    for ax, (title, runs) in zip(axes[0], panels, strict=True):
        _draw(ax, runs, key, title)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def plot_success(
    runs: Sequence[tuple[str, str]], out: str, title: str = "", key: str = "success_rate"
) -> None:
    """`runs`: (label, run_dir) pairs; runs sharing a label are drawn as mean and min-max band."""
    plot_panels([(title, runs)], out, key)
