"""Success-rate curves over env steps from runs' metrics.jsonl, one line per run (or the mean and
range over seeds when runs share a label); a run is its folder, its record file
(`mvp.rl.records`) or its rows already read. A success-rate plot also draws, in the run's
colour, each task criterion the runs log (`criterion/<name>`, e.g. Pick's `held`), one line
style per criterion; the legend names each run once and each criterion's style once. Runs given
as folders or records must share one task version (rows already read carry none to check)."""

from __future__ import annotations

import collections
import os
from collections.abc import Sequence

import numpy as np

from mvp.rl.records import read_metrics, run_version

# A run to draw: its folder or record file, or its per-iteration rows already read.
Run = str | os.PathLike | Sequence[dict]

_CRITERION_STYLES = ("--", ":", "-.")


def _colours(labels: Sequence[str]) -> dict[str, tuple]:
    """One colour per label, the same in every panel: the default cycle's 10 colours, and past
    10 labels tab20's 20, which keep them apart (its dark shades first, then its light ones)."""
    import matplotlib  # heavy: only when a figure is drawn

    unique = list(dict.fromkeys(labels))
    if len(unique) > 10:
        tab20 = matplotlib.colormaps["tab20"]
        return {label: tab20(2 * (i % 20) % 20 + (i % 20) // 10) for i, label in enumerate(unique)}
    tab10 = matplotlib.colormaps["tab10"]
    return {label: tab10(i) for i, label in enumerate(unique)}


def _draw(
    ax, runs: Sequence[tuple[str, Run]], key: str, title: str, colours: dict[str, tuple]
) -> list[str]:
    from matplotlib.lines import Line2D  # as above

    groups: dict[str, list[list[dict]]] = collections.defaultdict(list)
    for label, run in runs:
        is_path = isinstance(run, str | os.PathLike)
        groups[label].append(read_metrics(os.fspath(run)) if is_path else list(run))
    labels = []
    handles: list = []  # the legend: one solid line per run, then one grey line per criterion
    styles: dict[str, str] = {}
    for label, group in groups.items():
        n = min(len(rows) for rows in group)
        steps = np.array([r["env_steps"] for r in group[0][:n]]) / 1e6
        name = f"{label} (n={len(group)})" if len(group) > 1 else label
        keys = [(key, name, "-")]
        if key == "success_rate":  # criteria every row of every run of the group logs
            logged = set.intersection(*(set(r) for rows in group for r in rows[:n]))
            for k in sorted(k for k in logged if k.startswith("criterion/")):
                criterion = k.split("/", 1)[1]
                style = styles.setdefault(
                    criterion, _CRITERION_STYLES[len(styles) % len(_CRITERION_STYLES)]
                )
                keys.append((k, f"{name}: {criterion}", style))
        colour = colours[label]
        for k, text, style in keys:
            values = np.array([[r[k] for r in rows[:n]] for rows in group])
            (line,) = ax.plot(steps, values.mean(0), style, color=colour, label=text)
            if k == key:  # the run's own curve
                handles.append(line)
            if len(group) > 1:
                ax.fill_between(steps, values.min(0), values.max(0), color=colour, alpha=0.2)
            labels.append(text)
    handles += [Line2D([], [], color="grey", linestyle=st, label=c) for c, st in styles.items()]
    ax.set_xlabel("env steps (M)")
    ax.set_ylabel(key.replace("_", " "))
    if key == "success_rate":
        ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    if len(handles) > 6:  # beside the axes, where it hides no curve
        ax.legend(
            handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False
        )
    else:
        ax.legend(handles=handles, loc="best", fontsize=8)
    return labels


def plot_panels(
    panels: Sequence[tuple[str, Sequence[tuple[str, Run]]]],
    out: str,
    key: str = "success_rate",
    ncols: int = 0,
) -> list[list[str]]:
    """One panel per (title, runs), side by side (`ncols`: in rows of that many, e.g. the
    paper's 2 x 4 grid of tasks); in each, runs sharing a label are drawn as their mean and
    min-max band over env steps, a label in one colour across the panels. Returns each panel's
    curve labels."""
    versions: dict[int, str] = {}
    for _, runs in panels:
        for _, run in runs:
            if isinstance(run, str | os.PathLike):
                version = run_version(os.fspath(run))
                if version is not None:
                    versions.setdefault(version, os.fspath(run))
    if len(versions) > 1:
        named = ", ".join(f"{path} (v{v})" for v, path in sorted(versions.items()))
        raise ValueError(f"a figure never mixes task versions: {named}; draw each on its own")
    import matplotlib  # heavy: only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    cols = min(ncols or len(panels), len(panels))
    rows = -(-len(panels) // cols)
    fig, grid = plt.subplots(rows, cols, figsize=(5 * cols, 3.5 * rows), dpi=120, squeeze=False)
    axes = list(grid.flat)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    colours = _colours([label for _, runs in panels for label, _ in runs])
    labels = [
        _draw(ax, runs, key, title, colours)
        for ax, (title, runs) in zip(axes, panels, strict=False)
    ]
    if any(len(ax.get_legend().legend_handles) > 6 for ax in axes[: len(panels)]):
        fig.set_size_inches(fig.get_figwidth() + 3.0, fig.get_figheight())
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return labels


def plot_success(
    runs: Sequence[tuple[str, Run]], out: str, title: str = "", key: str = "success_rate"
) -> list[str]:
    """`runs`: (label, run) pairs, a run its folder, record file or rows; runs sharing a label
    are drawn as mean and min-max band. Returns the curve labels."""
    return plot_panels([(title, runs)], out, key)[0]
