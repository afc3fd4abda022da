"""`mvp study run|status|report`: the paper's protocol (tasks x encoders x learning rates x
seeds) from one study file, locally or on SLURM (docs/study.md)."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Any, Literal

from tyro.conf import Positional

from mvp.runs.checks import check_numbers


def _default_dir(study: str) -> str:
    from mvp.study.spec import load_study

    return os.path.join("runs", f"study-{load_study(study).name}")


@dataclass
class StudyRunConfig:
    """Run every run of a study that is not finished (finished ones are skipped, killed ones
    resumed, failed ones retried once)."""

    study: Positional[str]
    """The study file (TOML; docs/study.md)."""
    out: str = ""
    """Study folder; default runs/study-<name>."""
    executor: Literal["", "local", "slurm"] = ""
    """Override the study file's executor."""
    parallel: int = 0
    """Local executor: runs at once (0: the study file's)."""
    partition: str = ""
    """SLURM partition (default: the study file's [executor.slurm])."""
    account: str = ""
    """SLURM account (default: the study file's)."""
    gpus: int = -1
    """GPUs per job (-1: the study file's)."""
    time_min: int = 0
    """Job time limit in minutes (0: the study file's); a run past it is requeued and resumed."""
    only: tuple[str, ...] = ()
    """Run only the runs whose names match one of these shell patterns (quoted), e.g.
    `'KukaCabinet-*-s1' 'FrankaPick-*'`; the others are left as they are (their names:
    `mvp study status`, or the error a pattern that matches none gives)."""
    records: str = ""
    """A folder of run records (PPO studies): a run whose record <run name>.json (or the name
    the study file's `[records]` gives it) is there is done, even where its run folder is gone,
    and each run finished here writes its record there: a study carried across machines, e.g.
    `--records docs/runs`."""

    def __post_init__(self) -> None:
        check_numbers(self, non_negative=("parallel", "time_min"))
        if self.gpus < -1:
            raise ValueError(
                f"--gpus must be a count >= 0 (or -1: the study file's), not {self.gpus}"
            )


def check_flags(study: Any, study_dir: str) -> None:
    """Refuse a study any of whose runs' commands would be refused on its flags (an unknown
    flag in `args`, a value of the wrong type), before the first run starts and before the
    study folder is written: the fixed file then runs into the same folder."""
    from mvp.cli import flag_error
    from mvp.study.execute import demos_dir, run_dir
    from mvp.study.spec import StudyError

    errors: dict[str, list[str]] = {}
    runs = study.runs()
    for r in runs:
        folder = run_dir(study_dir, r)
        for argv in (r.train_argv(folder, demos_dir(study_dir, r)), r.eval_argv(folder)):
            error = flag_error(argv)
            if error:
                errors.setdefault(error, []).append(r.name)
    if errors:
        lines = [
            f"{error} ({len(names)} of {len(runs)} runs: {', '.join(names[:3])}"
            + (", ..." if len(names) > 3 else "")
            + ")"
            for error, names in errors.items()
        ]
        raise StudyError(
            f"study {study.name!r}: its runs' commands would be refused; nothing was run. "
            + " | ".join(lines)
        )


def main_run(cfg: StudyRunConfig) -> None:
    import dataclasses

    from mvp.study.execute import run_study
    from mvp.study.spec import load_study

    study = load_study(cfg.study)
    slurm = {
        k: v
        for k, v, unset in (
            ("partition", cfg.partition, ""),
            ("account", cfg.account, ""),
            ("gpus", cfg.gpus, -1),
            ("time_min", cfg.time_min, 0),
        )
        if v != unset
    }
    if slurm:  # the command line over the study file (not part of the study's definition)
        executor = dataclasses.replace(
            study.executor, slurm=dataclasses.replace(study.executor.slurm, **slurm)
        )
        study = dataclasses.replace(study, executor=executor)
    out = cfg.out or _default_dir(cfg.study)
    check_flags(study, out)
    states = run_study(
        study, out, cfg.parallel or None, cfg.executor or None, cfg.only, cfg.records or None
    )
    counts: dict[str, int] = {}
    for s in states.values():
        counts[s] = counts.get(s, 0) + 1
    print(f"{out}: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    failed = sorted(name for name, s in states.items() if s == "failed")
    if failed:
        print(
            f"mvp study run: {len(failed)} run(s) failed ({', '.join(failed[:5])}"
            + (", ..." if len(failed) > 5 else "")
            + f"); their logs: `mvp study status {out}`",
            file=sys.stderr,
        )
        raise SystemExit(1)


@dataclass
class StudyStatusConfig:
    """Each run of a study folder: its state, progress and last training success."""

    study_dir: Positional[str]
    """Study folder (`mvp study run --out`)."""
    records: str = ""
    """A folder of run records (`mvp study run --records`): runs recorded there, not finished
    here, show as `recorded`."""


def main_status(cfg: StudyStatusConfig) -> None:
    from mvp.study.execute import status

    rows = status(cfg.study_dir, cfg.records or None)
    print("| run | state | iterations / steps | train success | failures |")
    print("|---|---|---|---|---|")
    for r in rows:
        success = "–" if r["train_success"] is None else f"{r['train_success']:.3f}"
        print(f"| {r['run']} | {r['state']} | {r['progress']} | {success} | {r['failures']} |")
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["state"]] = counts.get(r["state"], 0) + 1
    print(", ".join(f"{n} {s}" for s, n in sorted(counts.items())))


@dataclass
class StudyReportConfig:
    """Best learning rate per task and encoder, curves with a band over seeds, rliable
    aggregates; from a study folder or a folder of run records (e.g. docs/runs)."""

    source: Positional[str]
    """Study folder, or a folder of run records; with --records, a study folder or file."""
    out: str = ""
    """Where report.md, report.json and the figures go; default SOURCE/report."""
    version: int = -1
    """Task version to report (-1: the benchmark's)."""
    reps: int = 2000
    """Bootstrap resamples (at least 1)."""
    records: str = ""
    """The folder of the study's run records (PPO studies, as `mvp study run --records`): a
    study folder's finished runs write theirs there first; the report is then the study's runs
    recorded there, made on this machine or another, and no other run of that folder. SOURCE
    may then be the study file itself."""
    split_by: tuple[str, ...] = ()
    """Split the rows by where and how the runs ran: cpu (the CPU model and whether it has
    native bf16), flags (its speed and numerics flags), precision (the encoder's features:
    fp32, bf16), commit, threads, torch, mujoco; e.g. `--split-by cpu precision`. Runs whose
    records predate these facts say "unknown"."""


def _report_dir(source: str) -> str:
    if os.path.isfile(source):  # a study file: beside its study folder's default
        return os.path.join(_default_dir(source), "report")
    return os.path.join(source, "report")


def main_report(cfg: StudyReportConfig) -> None:
    from mvp.study.report import report, write_study_records

    if cfg.records and os.path.isdir(cfg.source):
        paths = write_study_records(cfg.source, cfg.records)
        print(f"wrote {len(paths)} run records into {cfg.records}")
    out = cfg.out or _report_dir(cfg.source)
    version = None if cfg.version == -1 else cfg.version
    data = report(
        cfg.source, out, version, cfg.reps, records=cfg.records or None, split_by=cfg.split_by
    )
    with open(os.path.join(out, "report.md")) as f:
        print(f.read(), end="")
    print(f"wrote {out}/report.md, report.json" + "".join(f", {p}" for p in data["figures"]))
