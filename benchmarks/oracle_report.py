"""Success curves and the results table of oracle-state runs, for docs/results.md.

    python benchmarks/oracle_report.py RUNS_DIR docs/figures

Reads every RUNS_DIR/<Task>[-<variant>]-state-s<seed>/ (config.json, metrics.jsonl,
summary.json, eval.json) and prints a markdown table, one row per run (a run with task options,
e.g. `--task-options pull=true`, is named with them, and so is a learning rate other than the
preset's; the eval column adds a task's other
criteria, e.g. Cabinet `opened`); writes docs/figures/oracle_<Task>.png with the curves of every
run of the task.
"""

from __future__ import annotations

import glob
import json
import os
import sys

from mvp.rl.plots import plot_success, read_metrics


def _json(path: str) -> dict:
    with open(path) as f:
        return json.load(f)


def main(runs_dir: str, fig_dir: str) -> None:
    print(
        "| task | iterations | env steps | train success (last window) | eval success (95 % CI) "
        "| wall-clock | command |"
    )
    print("|---|---|---|---|---|---|---|")
    by_task: dict[str, list[tuple[str, str]]] = {}
    for run in sorted(glob.glob(os.path.join(runs_dir, "*-state-s*"))):
        rows = read_metrics(run)
        if not rows:
            continue
        cfg = _json(os.path.join(run, "config.json"))
        task, options = cfg["task"], " ".join(cfg.get("task_options", []))
        by_task.setdefault(task, []).append((os.path.basename(run), run))
        summary_path = os.path.join(run, "summary.json")
        eval_path = os.path.join(run, "eval.json")
        wall = sum(r["iteration_time"] for r in rows)
        ev = "–"
        if os.path.exists(eval_path):
            e = _json(eval_path)
            lo, hi = e["success_ci95"]
            ev = f"{e['success_rate']:.3f} ({lo:.2f}–{hi:.2f}, n={e['episodes']})"
            for k, c in e.get("criteria", {}).items():  # e.g. Cabinet `opened`
                ev += f"; {k} {c['rate']:.3f} ({c['ci95'][0]:.2f}–{c['ci95'][1]:.2f})"
        done = "" if os.path.exists(summary_path) else " (running)"
        cmd = f"mvp train --task {task} --obs state --seed {cfg['seed']}"
        label = f"{task} {options}".strip()
        if options:
            cmd += f" --task-options {options}"
        if cfg.get("learning_rate"):  # overrides the task preset
            cmd += f" --learning-rate {cfg['learning_rate']:g}"
            label += f" lr {cfg['learning_rate']:g}"
        print(
            f"| {label} | {rows[-1]['iteration']}{done} | {rows[-1]['env_steps']:,} | "
            f"{rows[-1]['success_rate']:.3f} | {ev} | {wall / 60:.1f} min | `{cmd}` |"
        )
    for task, runs in by_task.items():
        plot_success(runs, os.path.join(fig_dir, f"oracle_{task}.png"), title=f"{task} (state)")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
