"""Curves and table of the MAE-vs-random sweep (benchmarks/mae_vs_random.sh), for docs/results.md.

    python benchmarks/mae_vs_random_report.py RUNS_DIR docs/figures

Reads RUNS_DIR/<Task>-<mae|random>-s<seed>/ and writes docs/figures/mae_vs_random_success.png
and mae_vs_random_return.png (one panel per task, mean and min-max over seeds); prints a
markdown table: per task and encoder, the seeds, env steps, the final training success and
return (mean over the last 10 iterations, then over seeds, with the per-seed values).
"""

from __future__ import annotations

import glob
import os
import sys

import numpy as np

from mvp.rl.plots import plot_panels
from mvp.rl.records import read_metrics

LABELS = {"mae": "MAE (ours), frozen", "random": "random weights, frozen"}


def _runs(runs_dir: str) -> dict[str, dict[str, list[str]]]:
    found: dict[str, dict[str, list[str]]] = {}
    for run in sorted(glob.glob(os.path.join(runs_dir, "*-*-s*"))):
        if not os.path.exists(os.path.join(run, "summary.json")):
            continue  # only finished runs
        task, kind, _ = os.path.basename(run).split("-")
        found.setdefault(task, {}).setdefault(kind, []).append(run)
    return found


def main(runs_dir: str, fig_dir: str) -> None:
    found = _runs(runs_dir)
    panels = [
        (task, [(LABELS[k], r) for k in ("mae", "random") for r in kinds.get(k, [])])
        for task, kinds in sorted(found.items())
    ]
    for key, name in (("success_rate", "success"), ("episode_return", "return")):
        plot_panels(panels, os.path.join(fig_dir, f"mae_vs_random_{name}.png"), key)
    print("| task | encoder | seeds | env steps | final success | final return (per seed) |")
    print("|---|---|---|---|---|---|")
    for task, kinds in sorted(found.items()):
        for kind in ("mae", "random"):
            runs = kinds.get(kind, [])
            if not runs:
                continue
            rows = [read_metrics(r) for r in runs]
            succ = [np.mean([x["success_rate"] for x in r[-10:]]) for r in rows]
            ret = [np.mean([x["episode_return"] for x in r[-10:]]) for r in rows]
            per_seed = ", ".join(f"{v:.1f}" for v in ret)
            print(
                f"| {task} | {LABELS[kind]} | {len(runs)} | {rows[0][-1]['env_steps']:,} | "
                f"{np.mean(succ):.3f} | {np.mean(ret):.1f} ({per_seed}) |"
            )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
