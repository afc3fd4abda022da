"""How much do a run's PPO updates clip, and how far do they move the policy? For each run folder,
the median share of clipped samples per update and the median approximate KL over windows of
iterations (from its metrics.csv), to compare pixel runs with oracle-state runs at the same
learning rate (docs/notes/pixels-v1.md).

    python diagnostics/update_stats.py runs/FrankaReach-v1-state-s0 runs/FrankaReach-v1-pixels-s0
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics

WINDOWS = ((0, 50), (50, 100), (100, 150), (-50, None))


def window_medians(rows: list[dict[str, str]], key: str) -> list[float]:
    values = [float(r[key]) for r in rows]
    return [statistics.median(values[a:b]) for a, b in WINDOWS]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("runs", nargs="+", help="run folders (with metrics.csv)")
    args = p.parse_args()
    print("| run | lr | clipped share, it 1-50 / 51-100 / 101-150 / last 50 | approx KL, same |")
    print("|---|---|---|---|")
    for run in args.runs:
        with open(os.path.join(run, "metrics.csv")) as f:
            rows = list(csv.DictReader(f))
        clip = " / ".join(f"{v:.3f}" for v in window_medians(rows, "clip_fraction"))
        kl = " / ".join(f"{v:.4f}" for v in window_medians(rows, "approx_kl"))
        lr = float(rows[0]["learning_rate"])
        print(f"| {os.path.basename(os.path.normpath(run))} | {lr:.0e} | {clip} | {kl} |")


if __name__ == "__main__":
    main()
