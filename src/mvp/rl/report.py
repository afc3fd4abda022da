"""Success curves and the results table of oracle-state runs, for docs/results.md.

    mvp report oracle RUNS_DIR docs/figures [--records docs/runs] [--version 1]

Reads every RUNS_DIR/<Task>[-<variant>]-state[-<variant>]-s<seed>/ (a study's runs too;
config.json, metrics.jsonl, summary.json, eval.json, eval-sampled.json) and prints a markdown
table, one row per run. A run with task options (e.g. `--task-options pull=true`) is named with
them, and so are a learning rate or an iteration budget other than the preset's, the run it
started from (`--init-from`; its env steps count on from that run's), and PPO settings other
than the paper's (e.g. `--ppo.no-clip-value-loss`); the eval column adds a task's other
criteria (e.g. Cabinet `opened`) and, where `mvp eval --sample` ran, the success with sampled
actions; a run without summary.json (still running, or stopped before its budget) is marked
unfinished. Writes docs/figures/oracle_<Task>-v<version>.png with the curves of every run of
the task. Only runs of one task version are reported (`--version`, default the benchmark's): a
table or figure never mixes the rules of two versions.

With `--records DIR`, each run folder's record (`mvp.rl.records`: config, summary, eval and
curves, a few hundred kB) is written to DIR/<run>.json, and the records already in DIR whose run
folder is gone are reported and drawn too: the table and figures outlive the run folders.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import re

from mvp.envs.tasks import TASKS, VERSION
from mvp.rl.plots import plot_success
from mvp.rl.ppo import PPOConfig
from mvp.rl.presets import preset_normalize_value
from mvp.rl.records import config_version, load_record, make_record, record_rows, write_record

# <Task>[-<variant>]-state[-<variant>]-s<seed>: the names of `mvp train` runs made by hand and
# of a study's runs (e.g. KukaCabinet-v1-state-lrpreset-s1); not BC runs (bc-...).
_RUN_NAME = re.compile(rf"(?:{'|'.join(TASKS)})(-.+)?-state(-.+)?-s\d+")
_RECORD_NAME = re.compile(_RUN_NAME.pattern + r"(\.partial)?\.json")


def _runs(runs_dir: str, records_dir: str | None) -> dict[str, dict]:
    """name -> record (of the run folder where it is there, else the record file), by name."""
    runs: dict[str, dict] = {}
    if records_dir:
        for path in glob.glob(os.path.join(records_dir, "*.json")):
            # A records folder also holds other files (docs/runs: pixel and BC records, the
            # `.variants.json` lists of `mvp eval --variants`); a run record is named
            # <run>.json, or <run>.partial.json while its run is unfinished.
            if not _RECORD_NAME.fullmatch(os.path.basename(path)):
                continue
            record = load_record(path)
            runs[record["run"]] = record
    for run in glob.glob(os.path.join(runs_dir, "*")):
        name = os.path.basename(run)
        if not _RUN_NAME.fullmatch(name) or not os.path.isfile(os.path.join(run, "metrics.jsonl")):
            continue
        if records_dir:
            record = write_record(run, os.path.join(records_dir, f"{name}.json"))
        else:
            record = make_record(run)
        runs[name] = record
    return dict(sorted(runs.items()))


def _ppo_overrides(ppo: dict, task: str, version: int) -> list[tuple[str, str]]:
    """(label, command-line flag) of each PPO setting that differs from the task preset's (the
    paper's defaults, and the v1 Move and Cabinet critic: mvp.rl.presets; the learning rate is
    not a PPO setting: the task preset sets it, `--learning-rate` overrides it)."""
    out = []
    for field in dataclasses.fields(PPOConfig):
        name, default = field.name, field.default
        if name not in ppo:
            continue
        value = ppo[name]
        if name == "normalize_value":  # a preset (None in PPOConfig: the preset's)
            default = preset_normalize_value(task, version)
            value = default if value is None else value
        if isinstance(default, tuple):
            value = tuple(value)
        if value == default:
            continue
        flag = "--ppo." + name.replace("_", "-")
        if name == "normalize_value":
            out.append((f"{name}={value}", f"{flag} {value}"))
        elif isinstance(default, bool):
            out.append((f"{name}={value}", flag if value else flag.replace(".", ".no-", 1)))
        else:
            text = " ".join(map(str, value)) if isinstance(value, tuple) else f"{value:g}"
            out.append((f"{name}={text.replace(' ', ',')}", f"{flag} {text}"))
    return out


def _rate(rate: float, ci95: list[float], extra: str = "") -> str:
    """`0.500 (0.43–0.57<extra>)`: a success rate and its 95 % interval, as the table prints it."""
    return f"{rate:.3f} ({ci95[0]:.2f}–{ci95[1]:.2f}{extra})"


def oracle_report(
    runs_dir: str, fig_dir: str, records_dir: str | None = None, version: int = VERSION
) -> None:
    """Print the markdown table of the runs of `version` and write one figure per task."""
    print(
        "| task | version | iterations | env steps | train success (last window) "
        "| eval success (95 % CI) | wall-clock | command |"
    )
    print("|---|---|---|---|---|---|---|---|")
    by_task: dict[str, list[tuple[str, list[dict]]]] = {}
    for name, record in _runs(runs_dir, records_dir).items():
        cfg = record["config"]
        if config_version(cfg, name) != version:
            continue
        rows, e = record_rows(record), record["eval"]
        task, options = cfg["task"], " ".join(cfg["task_options"])
        by_task.setdefault(task, []).append((name, rows))
        wall = sum(r["iteration_time"] for r in rows)
        ev = "–"
        if e:
            ev = _rate(e["success_rate"], e["success_ci95"], f", n={e['episodes']}")
            for k, c in e.get("criteria", {}).items():  # e.g. Cabinet `opened`
                ev += f"; {k} {_rate(c['rate'], c['ci95'])}"
        sampled = record.get("eval_sampled")  # `mvp eval --sample`
        if sampled:
            ev += f"; sampled actions {_rate(sampled['success_rate'], sampled['success_ci95'])}"
        done = "" if record["summary"] is not None else " (unfinished)"
        cmd = f"mvp train --task {task} --task-version {version} --obs state --seed {cfg['seed']}"
        label = f"{task} {options}".strip()
        if options:
            cmd += f" --task-options {options}"
        if cfg.get("learning_rate"):  # overrides the task preset
            cmd += f" --learning-rate {cfg['learning_rate']:g}"
            label += f" lr {cfg['learning_rate']:g}"
        if cfg.get("iterations"):  # overrides the task preset's budget
            cmd += f" --iterations {cfg['iterations']}"
            label += f" iterations={cfg['iterations']}"
        if cfg.get("init_from"):  # a new run from another run's networks
            parent = os.path.basename(os.path.normpath(cfg["init_from"]))
            cmd += f" --init-from runs/{parent}"
            label += f" from {parent}"
        for text, flag in _ppo_overrides(cfg.get("ppo", {}), task, version):
            cmd += f" {flag}"
            label += f" {text}"
        print(
            f"| {label} | v{version} | {rows[-1]['iteration']}{done} | {rows[-1]['env_steps']:,} | "
            f"{rows[-1]['success_rate']:.3f} | {ev} | {wall / 60:.1f} min | `{cmd}` |"
        )
    for task, runs in by_task.items():
        path = os.path.join(fig_dir, f"oracle_{task}-v{version}.png")
        plot_success(runs, path, title=f"{task}-v{version} (state)")
