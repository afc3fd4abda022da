"""A study's report, as the paper made its figures: per task and encoder, the learning rate
with the best final success (the mean over seeds of each run's `mvp eval` success); its runs'
success-vs-env-steps curves with a band over seeds, one panel per task in the paper's 2 x 4
layout, one line per encoder; and aggregate scores over tasks with rliable (IQM, mean and
optimality gap, with stratified-bootstrap 95 % intervals, and performance profiles).

Sources: a study folder (`mvp study run`), or a folder of run records (`mvp.rl.records`, e.g.
docs/runs), grouped by what their configs say (task, encoder, learning rate, seed); or a study
(its file or folder) with the folder of its runs' records, where only that study's runs count.
One task version per report: a table or figure never mixes versions.

Writes OUT/report.md (the tables), OUT/report.json, OUT/curves.png and OUT/profiles.png.
"""

from __future__ import annotations

import glob
import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from mvp.envs.tasks import VERSION
from mvp.files import write_text_atomic
from mvp.imitation.bc import BCConfig
from mvp.machine import machine_label
from mvp.rl.config import config_from_dict
from mvp.rl.plots import plot_panels
from mvp.rl.presets import preset_learning_rate, preset_normalize_value
from mvp.rl.records import (
    RecordError,
    json_or_none,
    load_record,
    read_metrics,
    record_rows,
    write_record,
)
from mvp.runs.checkpoint import CheckpointError
from mvp.study.execute import finished, finished_record, load_manifest, record_path, records_for_ppo
from mvp.study.spec import StudyError, load_study


@dataclass
class Result:
    task: str
    version: int
    encoder: str
    demos: int | None
    learning_rate: float
    seed: int
    success: float | None
    """`mvp eval` success (None: not evaluated)."""
    ci95: list[float] | None
    source: str
    curve: list[dict[str, Any]] = field(default_factory=list, repr=False)
    """Per-iteration rows (env_steps, success_rate, ...) for PPO runs; empty for BC."""
    by_view: dict[str, Any] | None = None
    """The evaluation's success split by whether each point of interest began in the wrist
    image (`in_view_at_reset` of `mvp eval`; None where the evaluation has none)."""
    facts: dict[str, str] = field(default_factory=dict)
    """Where and how it ran, one value per SPLITS key ("unknown" where its record predates
    records saying so), for `--split-by`."""


def _commit(machine: dict[str, Any]) -> str:
    commit = machine.get("commit")
    return "unknown" if not commit else commit[:10] + ("+dirty" if "+dirty" in commit else "")


SPLITS: dict[str, Any] = {
    "cpu": lambda m, s: machine_label(m),
    "flags": lambda m, s: " ".join(m.get("cpu_flags") or ()) or "unknown",
    "precision": lambda m, s: s.get("encoder_precision") or ("none" if m else "unknown"),
    "commit": lambda m, s: _commit(m),
    "threads": lambda m, s: str(m.get("torch_threads", "unknown")),
    "torch": lambda m, s: str(m.get("torch", "unknown")),
    "mujoco": lambda m, s: str(m.get("mujoco", "unknown")),
}
"""What a table can be split by (`mvp study report --split-by`), from a run's summary: its
machine (`mvp.machine`: the CPU and its bf16 flag, the speed and numerics flags, the commit,
threads, versions) and the feature precision it used. A record from before summaries named
their machine says "unknown" (its precision is known where its summary gives it)."""


def run_facts(summary: dict[str, Any] | None) -> dict[str, str]:
    """A run summary's SPLITS values."""
    summary = summary or {}
    machine = summary.get("machine") or {}
    return {k: f(machine, summary) for k, f in SPLITS.items()}


def split_results(results: list[Result], split_by: Sequence[str]) -> list[Result]:
    """The results with their encoder labels extended by the `split_by` facts, so that runs
    that differ in them fall into separate rows, curves and aggregates."""
    unknown = [k for k in split_by if k not in SPLITS]
    if unknown:
        raise StudyError(f"cannot split by {', '.join(unknown)}; choose among: {', '.join(SPLITS)}")
    if not split_by:
        return results
    return [
        replace(
            r, encoder=r.encoder + " [" + ", ".join(f"{k} {r.facts[k]}" for k in split_by) + "]"
        )
        for r in results
    ]


def _rows(path: str) -> list[dict[str, Any]]:

    try:
        return read_metrics(path)
    except (OSError, ValueError):
        return []


def study_results(study_dir: str) -> list[Result]:
    """The runs of a study folder (evaluated or not)."""

    manifest = load_manifest(study_dir)
    out = []
    for r in manifest["runs"]:
        folder = os.path.join(study_dir, "runs", r["name"])
        if not os.path.isdir(folder):
            continue
        ev = json_or_none(os.path.join(folder, "eval.json"))
        method = manifest["definition"]["method"]
        lr = r["learning_rate"] or (
            preset_learning_rate(r["task"]) if method == "ppo" else BCConfig.learning_rate
        )
        out.append(
            Result(
                task=r["task"],
                version=r["version"],
                encoder=r["encoder"],
                demos=r["demos"],
                learning_rate=lr,
                seed=r["seed"],
                success=ev["success_rate"] if ev else None,
                ci95=ev["success_ci95"] if ev else None,
                source=folder,
                curve=_rows(folder) if method == "ppo" else [],
                by_view=ev.get("in_view_at_reset") if ev else None,
                facts=run_facts(json_or_none(os.path.join(folder, "summary.json"))),
            )
        )
    return out


def record_results(records_dir: str) -> list[Result]:
    """The PPO run records of a folder, labelled by their configs."""
    paths = sorted(glob.glob(os.path.join(records_dir, "*.json")))
    return [r for r in map(_record_result, paths) if r is not None]


def _record_result(path: str) -> Result | None:
    """A PPO run record's file as a Result (None: the file is not one)."""

    try:
        return _result_of_record(load_record(path), path)
    except (RecordError, CheckpointError, TypeError, KeyError):
        return None


def _result_of_record(record: dict[str, Any], path: str) -> Result:
    """A loaded PPO run record (from the file `path`) as a Result."""

    cfg = config_from_dict(record["config"])
    ev = record.get("eval")
    return Result(
        task=cfg.task,
        version=cfg.task_version,
        encoder=_encoder_label(cfg),
        demos=None,
        learning_rate=cfg.lr,
        seed=cfg.seed,
        success=ev["success_rate"] if ev else None,
        ci95=ev["success_ci95"] if ev else None,
        source=path,
        curve=record_rows(record),
        by_view=ev.get("in_view_at_reset") if ev else None,
        facts=run_facts(record.get("summary")),
    )


def study_record_results(study: str, records_dir: str) -> list[Result]:
    """The runs of a PPO study, its file or its folder, that `records_dir` holds the finished
    records of (<run name>.json, checked against the run's command as `mvp study run
    --records` checks them): the whole study's report where its runs were made on several
    machines, and no other run of the folder in it."""

    if os.path.isfile(os.path.join(study, "manifest.json")):
        manifest = load_manifest(study)
        records_for_ppo(manifest["definition"]["method"], study)
        runs = [
            (r["name"], r["train"], r["encoder"], r.get("record", r["name"]))
            for r in manifest["runs"]
        ]
    elif os.path.isfile(study):
        spec = load_study(study)
        records_for_ppo(spec.method, study)
        runs = [(r.name, r.train_argv(""), r.encoder_label, r.record_name) for r in spec.runs()]
    else:
        raise StudyError(f"no study file or study folder at {study}")
    out = []
    for name, train, label, record_name in runs:
        record = finished_record(records_dir, name, train, record_name)
        if record is not None:
            result = _result_of_record(record, record_path(records_dir, record_name))
            # the study's own label, as in the report of its folder (study_results)
            out.append(replace(result, encoder=label))
    return out


def write_study_records(study_dir: str, records_dir: str) -> list[str]:
    """Writes the record (`mvp.rl.records`) of each finished run of a PPO study folder into
    `records_dir` as <run name>.json, and returns their paths: records outlive the run
    folders, so the parts of a study run on several machines (`mvp study run --only`) can be
    reported together from one records folder."""

    manifest = load_manifest(study_dir)
    if manifest["definition"]["method"] != "ppo":
        raise StudyError(
            f"{study_dir} is a {manifest['definition']['method']} study: run records are written "
            "for PPO runs (a BC study's report.json holds its runs)"
        )
    os.makedirs(records_dir, exist_ok=True)
    paths = []
    for r in manifest["runs"]:
        folder = os.path.join(study_dir, "runs", r["name"])
        if finished(folder):
            paths.append(record_path(records_dir, r.get("record", r["name"])))
            write_record(folder, paths[-1])
    return paths


def _encoder_label(cfg: Any) -> str:
    if cfg.obs == "state":
        label = "state"
    else:
        label = cfg.encoder  # a registered name, or a file: named by its folder and name
        if os.path.sep in label:
            label = os.path.join(*label.split(os.path.sep)[-2:])
        if cfg.encoder_random:
            label += " (random)"
    if cfg.task_options:
        label += " " + " ".join(cfg.task_options)

    if cfg.ppo.normalize_value != preset_normalize_value(cfg.task, cfg.task_version):
        label += f" normalize-value={cfg.ppo.normalize_value}"
    if cfg.ppo.normalize_obs:
        label += " +normalize-obs"
    if cfg.ppo.critic_obs != "shared":  # a departure from the paper, named as such
        label += f" asymmetric-critic({cfg.ppo.critic_obs})"
    return label


def bootstrap_interval(values: list[float], resamples: int = 10000, seed: int = 0) -> list[float]:
    """95 % percentile bootstrap interval of the mean of `values` (the seeds of one setting)."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2:
        return [float(x.mean()), float(x.mean())] if len(x) else [0.0, 1.0]
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (resamples, len(x)))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return [float(lo), float(hi)]


def report(
    source: str,
    out: str,
    version: int | None = None,
    reps: int = 2000,
    records: str | None = None,
    split_by: Sequence[str] = (),
) -> dict:
    """Write the report of `source` (a study folder or a folder of records) into `out`; with
    `records`, of the study `source` (its folder or its file) from its runs' records there.
    `split_by`: SPLITS keys (machine, precision, commit, ...) whose values split the rows."""

    if reps < 1:
        raise StudyError(f"--reps must be at least 1 bootstrap resample, not {reps}")
    split_results([], split_by)  # unknown keys: an error before anything is read

    if records:
        results = study_record_results(source, records)
    elif os.path.isfile(source):
        raise StudyError(
            f"{source} is a study file: its report is made from its runs' records, so name "
            "the folder that holds them (--records DIR), or report its study folder"
        )
    elif os.path.isfile(os.path.join(source, "manifest.json")):
        results = study_results(source)
    elif os.path.isdir(source):
        results = record_results(source)
    else:
        raise StudyError(f"no study folder or records folder at {source}")
    version = VERSION if version is None else version
    results = split_results([r for r in results if r.version == version], split_by)
    evaluated = [r for r in results if r.success is not None]
    if not evaluated:
        raise StudyError(
            f"{source} holds no evaluated runs of task version {version} yet; run the study "
            "(`mvp study run`), or name another --version"
        )
    groups: dict[tuple, dict[float, list[Result]]] = {}
    for r in evaluated:
        groups.setdefault((r.task, r.encoder, r.demos), {}).setdefault(r.learning_rate, []).append(
            r
        )
    table = []
    best: dict[tuple, list[Result]] = {}
    for key, by_lr in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0]))):
        means = {lr: float(np.mean([r.success for r in rs])) for lr, rs in by_lr.items()}
        lr = max(sorted(means), key=lambda x: means[x])  # ties: the smaller rate
        runs = sorted(by_lr[lr], key=lambda r: r.seed)
        best[key] = runs
        rates = [float(r.success) for r in runs]  # type: ignore[arg-type]
        table.append(
            {
                "task": key[0],
                "encoder": key[1],
                "demos": key[2],
                "best_learning_rate": lr,
                "seeds": [r.seed for r in runs],
                "success": rates,
                "mean": float(np.mean(rates)),
                "ci95": bootstrap_interval(rates),
                "mean_by_learning_rate": {f"{k:g}": v for k, v in sorted(means.items())},
                "by_view": _by_view(runs),
            }
        )
    aggregates = _aggregates(best, reps)
    os.makedirs(out, exist_ok=True)
    curves = _curves(best, os.path.join(out, "curves.png"), version)
    profiles = _profiles(best, os.path.join(out, "profiles.png"), reps)
    data = {
        "source": source,
        "version": version,
        "split_by": list(split_by),
        "table": table,
        "aggregates": aggregates,
        "figures": [p for p in (curves, profiles) if p],
        "runs": [{k: v for k, v in asdict(r).items() if k != "curve"} for r in evaluated],
    }
    write_text_atomic(os.path.join(out, "report.json"), json.dumps(data, indent=2) + "\n")
    write_text_atomic(os.path.join(out, "report.md"), markdown(data))
    return data


def _by_view(runs: list[Result]) -> dict[str, dict[str, Any]]:
    """Per point of interest every run's evaluation splits by: the mean over the runs of the
    share of episodes that began with it in view, and of the success of those episodes and of
    the others (over the runs that had such episodes), with the episode counts summed."""
    if not runs or any(not r.by_view for r in runs):
        return {}
    points = set.intersection(*(set(r.by_view) for r in runs))  # type: ignore[arg-type]
    out: dict[str, dict[str, Any]] = {}
    for point in sorted(points):
        splits = [r.by_view[point] for r in runs]  # type: ignore[index]
        entry: dict[str, Any] = {"share": float(np.mean([s["share"] for s in splits]))}
        for key in ("in_view", "out_of_view"):
            rates = [s[key]["success_rate"] for s in splits if s[key]["success_rate"] is not None]
            entry[key] = {
                "episodes": int(sum(s[key]["episodes"] for s in splits)),
                "success_rate": float(np.mean(rates)) if rates else None,
            }
        out[point] = entry
    return out


def _setting(encoder: str, demos: int | None) -> str:
    return encoder if demos is None else f"{encoder}, {demos} demos"


def _score_matrix(best: dict[tuple, list[Result]]) -> dict[str, np.ndarray]:
    """Per encoder (and demo count): runs x tasks of eval success, the seeds every task has."""
    by_setting: dict[str, dict[str, dict[int, float]]] = {}
    for (task, enc, demos), runs in best.items():
        by_setting.setdefault(_setting(enc, demos), {})[task] = {
            r.seed: float(r.success)
            for r in runs  # type: ignore[arg-type]
        }
    out = {}
    for setting, tasks in by_setting.items():
        seeds = sorted(set.intersection(*(set(s) for s in tasks.values())))
        if seeds:
            names = sorted(tasks)
            out[setting] = np.array([[tasks[t][s] for t in names] for s in seeds])
    return out


def _aggregates(best: dict[tuple, list[Result]], reps: int) -> list[dict[str, Any]]:
    """rliable's IQM, mean and optimality gap over runs x tasks, with stratified-bootstrap
    95 % intervals, per encoder."""
    scores = _score_matrix(best)
    if not scores:
        return []
    try:
        from rliable import library as rly  # optional: the aggregates only
        from rliable import metrics  # as above
    except ImportError as err:
        raise StudyError("aggregate scores need rliable: pip install 'mvp[study]'") from err

    def aggregate(x: np.ndarray) -> np.ndarray:
        return np.array(
            [
                metrics.aggregate_iqm(x),
                metrics.aggregate_mean(x),
                metrics.aggregate_optimality_gap(x, gamma=1.0),
            ]
        )

    np.random.seed(0)  # rliable's bootstrap draws from numpy's global generator
    point, intervals = rly.get_interval_estimates(scores, aggregate, reps=reps)
    out = []
    for setting, matrix in scores.items():
        p, ci = point[setting], intervals[setting]
        out.append(
            {
                "encoder": setting,
                "runs": int(matrix.shape[0]),
                "tasks": int(matrix.shape[1]),
                **{
                    name: {"value": float(p[i]), "ci95": [float(ci[0, i]), float(ci[1, i])]}
                    for i, name in enumerate(("iqm", "mean", "optimality_gap"))
                },
            }
        )
    return out


def _curves(best: dict[tuple, list[Result]], path: str, version: int) -> str | None:

    tasks = sorted({task for task, _, _ in best})
    panels = []
    for task in tasks:
        runs = [
            (_setting(enc, demos), r.curve)
            for (t, enc, demos), rs in sorted(best.items(), key=lambda kv: str(kv[0]))
            if t == task
            for r in rs
            if r.curve
        ]
        if runs:
            panels.append((f"{task}-v{version}", runs))
    if not panels:
        return None
    plot_panels(panels, path, ncols=4)
    return path


def _profiles(best: dict[tuple, list[Result]], path: str, reps: int) -> str | None:
    scores = _score_matrix(best)
    if not scores:
        return None
    import matplotlib  # heavy: only when a figure is drawn
    from rliable import library as rly  # optional: the aggregates only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    taus = np.linspace(0.0, 1.0, 51)
    np.random.seed(0)
    profiles, cis = rly.create_performance_profile(scores, taus, reps=reps)
    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=120)
    for setting in scores:
        (line,) = ax.plot(taus, profiles[setting], label=setting)
        ax.fill_between(taus, cis[setting][0], cis[setting][1], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("success rate τ")
    ax.set_ylabel("fraction of runs with success > τ")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _estimate(value: float, ci95: list[float], seeds: int) -> str:
    """An estimate and its bootstrap interval in one cell, both to 3 decimals (at 2, seeds of
    one value, 0.065 and 0.065, read as 0.065 (0.07-0.07)); one seed has no interval
    (resampling one value gives it back)."""
    if seeds < 2:
        return f"{value:.3f} (one seed: no interval)"
    return f"{value:.3f} ({ci95[0]:.3f}–{ci95[1]:.3f})"


def markdown(data: dict[str, Any]) -> str:
    lines = [
        f"# Study report: {data['source']} (task version {data['version']})",
        "",
        "Per task and encoder, the learning rate with the best mean `mvp eval` success over seeds"
        " (95 % bootstrap interval over seeds).",
        "",
        "| task | encoder | demos | best lr | seeds | success per seed | mean (95 % CI) "
        "| mean by lr |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in data["table"]:
        by_lr = ", ".join(f"{k}: {v:.3f}" for k, v in row["mean_by_learning_rate"].items())
        lines.append(
            f"| {row['task']} | {row['encoder']} | {row['demos'] or '–'} | "
            f"{row['best_learning_rate']:g} | {len(row['seeds'])} | "
            + ", ".join(f"{v:.3f}" for v in row["success"])
            + f" | {_estimate(row['mean'], row['ci95'], len(row['seeds']))} | {by_lr} |"
        )
    split = [(row, p, v) for row in data["table"] for p, v in row.get("by_view", {}).items()]
    if split:
        lines += [
            "",
            "Success split by whether the point began in the wrist image (`mvp eval`; means over"
            " the seeds, episodes summed): a policy that fails where it began out of view fails"
            " at finding it, not at reading it.",
            "",
            "| task | encoder | point | share in view | success in view (episodes) "
            "| success out of view (episodes) |",
            "|---|---|---|---|---|---|",
        ]

        def cell(part: dict[str, Any]) -> str:
            rate = part["success_rate"]
            return f"{'–' if rate is None else f'{rate:.3f}'} ({part['episodes']})"

        for row, point, v in split:
            lines.append(
                f"| {row['task']} | {_setting(row['encoder'], row['demos'])} | {point} | "
                f"{v['share']:.3f} | "
                f"{cell(v['in_view'])} | {cell(v['out_of_view'])} |"
            )
    if data["aggregates"]:
        lines += [
            "",
            "Aggregates over tasks (rliable; stratified bootstrap 95 % intervals; the seeds "
            "every task has):",
            "",
            "| encoder | runs x tasks | IQM | mean | optimality gap |",
            "|---|---|---|---|---|",
        ]
        for a in data["aggregates"]:
            cells = [
                _estimate(a[k]["value"], a[k]["ci95"], a["runs"])
                for k in ("iqm", "mean", "optimality_gap")
            ]
            lines.append(
                f"| {a['encoder']} | {a['runs']} x {a['tasks']} | " + " | ".join(cells) + " |"
            )
    for fig in data["figures"]:
        lines += ["", f"![{os.path.basename(fig)}]({os.path.basename(fig)})"]
    return "\n".join(lines) + "\n"
