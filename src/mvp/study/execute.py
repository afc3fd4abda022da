"""Running a study: its grid as ordinary run folders under one study folder, locally or on a
SLURM cluster (through submitit), resumable at any point.

    STUDY_DIR/
        manifest.json        the study's definition, its hash, and every run's commands
        runs/<run name>/     an ordinary `mvp train` / `mvp bc train` run folder
        demos/<task>/        (BC) the demonstrations of a task, shared by its runs
        attempts/<run>.json  failed attempts of a run (exit status, the end of its stderr)
        logs/<run>.log       each run's stdout and stderr
        slurm/               submitit's job files (slurm executor)
        superseded/<time>/   what an earlier definition that learned nothing left (`prepare`)

A run is finished when its folder holds summary.json and eval.json. `mvp study run` skips
finished runs, resumes killed ones from their checkpoints (`mvp train --resume`; a BC run,
minutes long, restarts), retries a run that failed once and marks it failed after a second
failure. A run killed by a signal (the study stopped, a preemption) has not failed: it is
resumed on the next `mvp study run` (or, under SLURM, by submitit's requeue). A run whose
process crashed (SIGSEGV, SIGBUS, SIGABRT, SIGILL, SIGFPE: e.g. a fault in the OpenGL driver)
is a failed attempt, recorded with the signal's name and retried at once. Run one at a time,
a BC study's runs share processes (RUNS_PER_PROCESS); a failure in such a process is the
attempt of the run it left unfinished. A study folder holds one definition: running another
study file into it is refused while it holds anything a run learned (a checkpoint, a finished
run, demonstrations); a folder whose runs all failed or never started (wrong `args`, say) is
taken over by the new definition, what the old one left kept in superseded/<time>/. With a
records folder (`--records`, PPO studies) a run whose record is there counts as done where its
folder is gone, and each run finished writes its record there: a study carried across machines
by its records (`recorded`).
"""

from __future__ import annotations

import contextlib
import fcntl
import fnmatch
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from typing import Any

from mvp.files import write_text_atomic
from mvp.imitation.demos import DemoError, held_episodes
from mvp.rl.config import TrainConfig, config_from_dict
from mvp.rl.records import load_record, write_record
from mvp.runs.lock import FolderLock, writes_folder
from mvp.study.spec import Run, Study, StudyError

MANIFEST = "manifest.json"
PARENT_ENV = "MVP_STUDY_PARENT"
"""The pid of the study process, for its runs' processes (mvp.cli.batch): they stop when it
dies."""
MAX_ATTEMPTS = 2
"""A run is tried at most this many times (a first failure is retried once)."""


# -- the study folder --------------------------------------------------------------------------
def run_dir(study_dir: str, run: Run) -> str:
    return os.path.join(study_dir, "runs", run.name)


def demos_dir(study_dir: str, run: Run) -> str:
    return os.path.join(study_dir, "demos", f"{run.task}-v{run.version}")


def prepare(study: Study, study_dir: str) -> list[Run]:
    """Write (or check) the manifest; refuse a folder that holds another study definition."""
    path = os.path.join(study_dir, MANIFEST)
    runs = study.runs()
    manifest = {
        "study": study.name,
        "definition_hash": study.definition_hash(),
        "definition": json.loads(json.dumps(study.definition())),  # tuples as lists
        "runs": [
            {
                "name": r.name,
                "task": r.task,
                "version": r.version,
                "encoder": r.encoder_label,
                "demos": r.demos,
                "learning_rate": r.learning_rate,
                "seed": r.seed,
                "record": r.record_name,
                "train": r.train_argv(run_dir(study_dir, r), demos_dir(study_dir, r)),
                "eval": r.eval_argv(run_dir(study_dir, r)),
            }
            for r in runs
        ],
    }
    if os.path.isfile(path):
        with open(path) as f:
            old = json.load(f)
        if old.get("definition_hash") == manifest["definition_hash"]:
            # the same runs; where their records are found may have changed ([records])
            if [r.get("record", r["name"]) for r in old.get("runs", [])] != [
                r["record"] for r in manifest["runs"]
            ]:
                write_text_atomic(path, json.dumps(manifest, indent=2) + "\n")
            return runs
        changed = sorted(
            k
            for k in set(old.get("definition", {})) | set(manifest["definition"])
            if old.get("definition", {}).get(k) != manifest["definition"].get(k)
        )
        what = ", ".join(changed) or "the file"
        held = _learned(study_dir)
        if held:
            raise StudyError(
                f"{study_dir} holds the runs of another definition of study "
                f"{old.get('study')!r} (changed: {what}; it holds {held[0]}"
                f"{f' and {len(held) - 1} more' if len(held) > 1 else ''}); its runs would be "
                "mixed with this one's: run it into another folder (--out)"
            )
        # Nothing learned is held (every run of the old definition failed or never started, as
        # when a study's args were wrong): this definition takes the folder over; the old
        # manifest, logs and failed attempts are kept aside, not lost. Not while one of its
        # runs is still being written (a SLURM job of the old definition, say).
        if os.path.isdir(os.path.join(study_dir, "slurm")):
            raise StudyError(
                f"{study_dir} holds only unfinished runs of another definition of study "
                f"{old.get('study')!r} (changed: {what}), and SLURM jobs of it (slurm/): cancel "
                "them and remove slurm/ to run this definition in it, or run it into another "
                "folder (--out)"
            )
        runs_dir = os.path.join(study_dir, "runs")
        for name in sorted(os.listdir(runs_dir)) if os.path.isdir(runs_dir) else ():
            # refused, naming the writer, where a run of the old definition is being written
            FolderLock(os.path.join(runs_dir, name), "mvp study run").release()
        stamp = time.strftime("%Y%m%d-%H%M%S")
        aside = os.path.join(study_dir, SUPERSEDED, stamp)
        k = 1
        while os.path.exists(aside):
            k += 1
            aside = os.path.join(study_dir, SUPERSEDED, f"{stamp}-{k}")
        os.makedirs(aside)
        # the manifest last: until it goes, the folder is still the old definition's
        for name in ("logs", "attempts", "runs", MANIFEST):
            if os.path.exists(os.path.join(study_dir, name)):
                os.replace(os.path.join(study_dir, name), os.path.join(aside, name))
        print(
            f"mvp: {study_dir} held only unfinished runs of another definition of study "
            f"{old.get('study')!r} (changed: {what}) and no checkpoint, result or "
            f"demonstration: this definition runs in it; the old manifest, logs and failed "
            f"attempts are kept in {aside}",
            file=sys.stderr,
        )
    os.makedirs(study_dir, exist_ok=True)
    write_text_atomic(path, json.dumps(manifest, indent=2) + "\n")
    return runs


SUPERSEDED = "superseded"
"""Where a study folder keeps what an earlier definition left when a new definition takes it
over (only when the earlier one holds nothing learned: `_learned`)."""


def _learned(study_dir: str) -> list[str]:
    """What a study folder holds that a run learned or collected: run checkpoints, finished
    runs' files, demonstrations (paths relative to the folder)."""
    held = []
    runs_dir = os.path.join(study_dir, "runs")
    for name in sorted(os.listdir(runs_dir)) if os.path.isdir(runs_dir) else ():
        for f in ("checkpoint.pt", "summary.json", "eval.json"):
            if os.path.exists(os.path.join(runs_dir, name, f)):
                held.append(os.path.join("runs", name, f))
    demos = os.path.join(study_dir, "demos")
    for root, _, files in os.walk(demos):
        held += [
            os.path.relpath(os.path.join(root, f), study_dir)
            for f in files
            if not f.startswith(".")
        ]
    return held


def load_manifest(study_dir: str) -> dict[str, Any]:
    path = os.path.join(study_dir, MANIFEST)
    if not os.path.isfile(path):
        raise StudyError(f"{study_dir} is not a study folder (no {MANIFEST}); run `mvp study run`")
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise StudyError(
            f"{path} is not a readable study manifest ({err}); it is written by `mvp study "
            "run`: restore it, or run the study into a new --out folder"
        ) from None


def finished(folder: str) -> bool:
    return all(os.path.isfile(os.path.join(folder, n)) for n in ("summary.json", "eval.json"))


def _attempts_path(study_dir: str, name: str) -> str:
    return os.path.join(study_dir, "attempts", f"{name}.json")


def attempts(study_dir: str, name: str) -> list[dict[str, Any]]:
    path = _attempts_path(study_dir, name)
    if not os.path.isfile(path):
        return []
    with open(path) as f:
        return json.load(f)


def state(study_dir: str, name: str) -> str:
    """finished, failed, started (a checkpoint, not finished) or pending."""
    folder = os.path.join(study_dir, "runs", name)
    if finished(folder):
        return "finished"
    if len(attempts(study_dir, name)) >= MAX_ATTEMPTS:
        return "failed"
    if os.path.isfile(os.path.join(folder, "checkpoint.pt")):
        return "started"
    return "pending"


# -- one run ---------------------------------------------------------------------------------
Job = tuple[str, list[list[str]]]
"""A run's log and the `mvp` commands that bring it to finished."""


def _mvp(jobs: Sequence[Job]) -> int:
    """Run the jobs' `mvp` commands one after the other in one new process, each job's output
    appended to its log; the exit status (negative: killed by that signal). The process stops
    at the first failing command."""
    for log, _ in jobs:
        os.makedirs(os.path.dirname(log), exist_ok=True)
    with open(jobs[0][0], "a") as out:
        # No preexec_fn: between fork and exec in a process with threads (the local
        # executor's pool) it can deadlock; the child asks for its own parent-death signal.
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mvp.cli.batch",
                json.dumps([[log, argvs] for log, argvs in jobs]),
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, PARENT_ENV: str(os.getpid())},
        )
        try:
            return proc.wait()
        except BaseException:
            proc.terminate()
            proc.wait()
            raise


@contextlib.contextmanager
def _locked(path: str) -> Iterator[None]:
    """An exclusive lock on `path` (fcntl), e.g. so that one job collects a task's demos while
    the others wait for them."""

    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class Interrupted(Exception):
    """A run's process was killed by a signal: not a failure of the run."""


def log_path(study_dir: str, run: Run) -> str:
    return os.path.join(study_dir, "logs", f"{run.name}.log")


def run_one(study_dir: str, run: Run) -> str:
    """One attempt to bring a run to finished: start, resume or restart it, then evaluate it.
    Returns its state afterwards ("interrupted" when a signal killed its process); a failure
    is recorded (attempts/) and raised as RunFailed."""
    current = state(study_dir, run.name)
    if current in ("finished", "failed"):
        return current
    try:
        if run.study.method == "bc":
            demos = demos_dir(study_dir, run)
            with _locked(os.path.join(study_dir, "demos", f".{run.task}.lock")):
                if not _demos_complete(demos, run.study.bc.collect):
                    _step(study_dir, run, [run.demos_argv(demos)])
        _step(study_dir, run, _plan(study_dir, run, collected=True))
    except Interrupted:
        return "interrupted"
    return state(study_dir, run.name)


def _plan(study_dir: str, run: Run, collected: bool) -> list[list[str]]:
    """The commands that bring an unfinished run to finished (`collected`: its demos are there
    or collected before; else a BC run whose demos are incomplete collects them first)."""
    folder = run_dir(study_dir, run)
    steps: list[list[str]] = []
    if run.study.method == "bc":
        demos = demos_dir(study_dir, run)
        if not collected and not _demos_complete(demos, run.study.bc.collect):
            steps.append(run.demos_argv(demos))
        if not os.path.isfile(os.path.join(folder, "summary.json")):
            shutil.rmtree(folder, ignore_errors=True)  # a killed BC run restarts (minutes)
            steps.append(run.train_argv(folder, demos))
    elif not os.path.isfile(os.path.join(folder, "summary.json")):
        has_checkpoint = os.path.isfile(os.path.join(folder, "checkpoint.pt"))
        if not has_checkpoint and os.path.isdir(folder):
            shutil.rmtree(folder)  # killed before its first checkpoint: nothing to keep
        steps.append(run.resume_argv(folder) if has_checkpoint else run.train_argv(folder))
    steps.append(run.eval_argv(folder))
    return steps


RUNS_PER_PROCESS = 16
"""A BC study run by one local worker runs up to this many runs one after the other in one
process: a BC run takes seconds to a minute, an interpreter start with torch, timm and MuJoCo
about 4 s on 2 cores (about 6 of the 72 minutes of a 96-run table in one process each)."""


def _run_group(study_dir: str, runs: Sequence[Run]) -> None:
    """One attempt at `runs` in one process. If it fails, the failure is the attempt of the
    first run it left unfinished (raised as for run_one); the runs before it are finished, the
    ones after it untouched."""
    collected: set[str] = set()
    jobs: list[Job] = []
    for run in runs:
        demos = demos_dir(study_dir, run)
        jobs.append((log_path(study_dir, run), _plan(study_dir, run, collected=demos in collected)))
        collected.add(demos)
    code = _mvp(jobs)
    for run, (log, argvs) in zip(runs, jobs, strict=True):
        if state(study_dir, run.name) != "finished":
            _outcome(study_dir, run, argvs, log, code or 1)
            return


def _demos_complete(folder: str, episodes: int) -> bool:
    """Whether a task's demo folder holds its episodes already (read from the shards' headers
    here: no `mvp demos collect` process per run once they are there). The folder is the
    study's own, so its setup is the study's (the manifest's hash guards the definition)."""

    try:
        return held_episodes(folder) >= episodes
    except DemoError:  # an unreadable shard: `mvp demos collect` says what to do
        return False


CRASH_SIGNALS = ("SIGSEGV", "SIGBUS", "SIGABRT", "SIGILL", "SIGFPE")
"""Signals by which a run's own process crashes (not a stop from outside): failed attempts."""


def _step(study_dir: str, run: Run, argvs: list[list[str]]) -> None:
    log = log_path(study_dir, run)
    code = _mvp([(log, argvs)])
    if code:
        _outcome(study_dir, run, argvs, log, code)


def _outcome(study_dir: str, run: Run, argvs: list[list[str]], log: str, code: int) -> None:
    """A run's process ended with status `code` (non-zero): Interrupted if a signal from outside
    stopped it, else the failed attempt recorded and RunFailed."""
    killed_by = _signal_name(-code) if code < 0 else None
    crashed = killed_by in CRASH_SIGNALS
    if killed_by and not crashed:
        raise Interrupted(run.name)
    tail = ""
    with contextlib.suppress(OSError), open(log) as f:
        tail = "".join(f.readlines()[-20:])
    record = attempts(study_dir, run.name)
    record.append(
        {
            "commands": [["mvp", *a] for a in argvs],
            "exit_status": code,
            **({"signal": killed_by} if crashed else {}),
            "time": time.time(),
            "log_tail": tail,
        }
    )
    write_text_atomic(_attempts_path(study_dir, run.name), json.dumps(record, indent=2))
    how = f"crashed ({killed_by})" if crashed else f"exited with status {code}"
    raise RunFailed(f"{run.name}: {how} (see {log})")


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class RunFailed(Exception):
    """A run's command exited with an error (recorded in attempts/)."""


# -- executors ---------------------------------------------------------------------------------
def select_runs(runs: Sequence[Run], only: Sequence[str]) -> list[Run]:
    """The runs whose names match one of the shell patterns `only` (all runs when it is
    empty); a pattern that matches no run is refused with the run names."""
    if not only:
        return list(runs)
    names = [r.name for r in runs]
    unmatched = [p for p in only if not any(fnmatch.fnmatchcase(n, p) for n in names)]
    if unmatched:
        raise StudyError(
            f"--only {' '.join(unmatched)} matches none of the study's runs: " + ", ".join(names)
        )
    return [r for r in runs if any(fnmatch.fnmatchcase(r.name, p) for p in only)]


def recorded(
    records_dir: str, name: str, train_argv: Sequence[str], record: str | None = None
) -> bool:
    """Whether `records_dir` holds the finished (evaluated) record of the PPO run `name`
    (started by `mvp` + `train_argv`; its record named `record`, default `name`);
    finished_record's checks."""
    return finished_record(records_dir, name, train_argv, record) is not None


def finished_record(
    records_dir: str, name: str, train_argv: Sequence[str], record_name: str | None = None
) -> dict[str, Any] | None:
    """The finished (evaluated) record of the PPO run `name` (started by `mvp` +
    `train_argv`) in `records_dir`, record_path's name (`record_name`, default the run's: a
    study's `[records]` entry names others; a `.partial.json` is not finished), or None. A
    record whose config is not the one the study's command gives the run (any setting but
    where it ran and how it logged, _UNCHECKED; an encoder file by its name, the folder being
    the machine's) is refused: it would stand in for a run that was never made."""
    import tyro  # the command-line parser only to compare a record's config

    path = record_path(records_dir, record_name or name)
    if not os.path.exists(path):
        return None
    record = load_record(path)
    want = _comparable(tyro.cli(TrainConfig, args=list(train_argv[1:])))
    got = _comparable(config_from_dict(record.get("config", {}), path))
    wrong = {k: (got.get(k), v) for k, v in want.items() if got.get(k) != v}
    if wrong:
        raise StudyError(
            f"{path} is the record of another run than this study's {name} ("
            + ", ".join(f"{k} {g!r}, the study's {v!r}" for k, (g, v) in wrong.items())
            + "): move it out of the records folder, or give another --records folder"
        )
    return record if record.get("eval") else None  # not evaluated: the study runs it


_UNCHECKED = (
    "run_dir",
    "resume",
    "device",
    "checkpoint_every",
    "tensorboard",
    "progress",
    "rollout_threads",
    "renderer",
)
"""Run settings a record need not share with the study's command: where and on what it ran,
how it logged, which renderer drew its (the same) frames: none changes what was learned."""


def _comparable(cfg: Any) -> dict[str, Any]:
    """A TrainConfig as flat settings (ppo.* flattened), encoder files by their file names."""

    flat = {k: v for k, v in asdict(cfg).items() if k not in _UNCHECKED and k != "ppo"}
    flat |= {f"ppo.{k}": v for k, v in asdict(cfg.ppo).items()}
    for name in ("encoder", "encoder_path", "init_from"):
        if os.sep in flat[name]:
            flat[name] = os.path.basename(flat[name])
    return flat


@writes_folder("study_dir", "mvp study run")
def run_study(
    study: Study,
    study_dir: str,
    parallel: int | None = None,
    executor: str | None = None,
    only: Sequence[str] = (),
    records: str | None = None,
) -> dict[str, str]:
    """Run every run that is not finished or failed (of those `only` selects: select_runs);
    returns run name -> state for every run of the study.

    `records`: a folder of run records (PPO studies). A run whose finished record is there
    (`recorded`) counts as done, state "recorded", even where its folder is gone, and each
    run that finishes here has its record written there at once: a study carried across
    machines whose run folders do not survive, the records kept (e.g. in a repository). One
    process writes the study folder at a time (mvp.runs.lock)."""
    if records:
        records_for_ppo(study.method, f"study {study.name!r}")
    runs = prepare(study, study_dir)
    kind = executor or study.executor.kind

    def now(r: Run) -> str:
        current = state(study_dir, r.name)
        if (
            records
            and current != "finished"
            and recorded(records, r.name, r.train_argv(""), r.record_name)
        ):
            return "recorded"
        return current

    before = {r.name: now(r) for r in runs}  # every record checked before anything runs
    selected = select_runs(runs, only)
    todo = [r for r in selected if before[r.name] not in ("finished", "failed", "recorded")]
    if records:  # finished here before, without --records
        for r in runs:
            if before[r.name] == "finished" and not os.path.exists(
                record_path(records, r.record_name)
            ):
                _write_record(study_dir, r, records)
    if kind == "slurm":
        submit_slurm(study, study_dir, todo)
        return {r.name: now(r) for r in runs}
    workers = parallel or study.executor.parallel
    if study.method == "bc" and workers == 1:
        _run_grouped(study_dir, todo)
        return {r.name: now(r) for r in runs}

    def one(r: Run) -> str:
        result = _loop(study_dir, r)
        if records and result == "finished":
            _write_record(study_dir, r, records)
        return result

    with ThreadPoolExecutor(max_workers=workers) as pool:
        for run, result in zip(todo, pool.map(one, todo), strict=True):
            print(f"{run.name}: {result}", flush=True)
    return {r.name: now(r) for r in runs}


def record_path(records: str, name: str) -> str:
    """Where a study's run `name` has its record in a records folder."""
    return os.path.join(records, f"{name}.json")


def _write_record(study_dir: str, run: Run, records: str) -> None:

    os.makedirs(records, exist_ok=True)
    write_record(run_dir(study_dir, run), record_path(records, run.record_name))


def records_for_ppo(method: str, what: str) -> None:
    """Refuses --records for a study (`what`) that is not a PPO one."""
    if method != "ppo":
        raise StudyError(
            f"--records is for PPO studies; {what} is a {method} study (its report.json holds "
            "its runs)"
        )


def _run_grouped(study_dir: str, todo: Sequence[Run]) -> None:
    """The runs in order, RUNS_PER_PROCESS to a process; a failed run is retried in the next
    process (at most MAX_ATTEMPTS tries), an interrupted one is left for the next study run."""
    pending, stopped = list(todo), set()
    while pending:
        group = pending[:RUNS_PER_PROCESS]
        try:
            _run_group(study_dir, group)
        except Interrupted as err:
            stopped.add(err.args[0])
        except RunFailed:
            pass
        for run in group:
            now = "interrupted" if run.name in stopped else state(study_dir, run.name)
            if now in ("finished", "failed", "interrupted"):
                print(f"{run.name}: {now}", flush=True)
        pending = [
            r
            for r in pending
            if r.name not in stopped and state(study_dir, r.name) not in ("finished", "failed")
        ]


def _loop(study_dir: str, run: Run) -> str:
    """Attempts until the run is finished, failed (twice) or interrupted."""
    for _ in range(MAX_ATTEMPTS):
        try:
            return run_one(study_dir, run)
        except RunFailed:
            continue
    return state(study_dir, run.name)


class SlurmJob:
    """One run as a submitit job; on preemption or time-out submitit requeues it, and the
    requeued job resumes the run from its last checkpoint."""

    def __init__(self, study_dir: str, run: Run):
        self.study_dir, self.run = study_dir, run

    def __call__(self) -> str:
        return _loop(self.study_dir, self.run)

    def checkpoint(self) -> Any:  # submitit's hook: requeue the same job
        import submitit  # optional: the SLURM executor only

        return submitit.helpers.DelayedSubmission(SlurmJob(self.study_dir, self.run))


def slurm_executor(study: Study, study_dir: str, cluster: str | None = None) -> Any:
    """submitit's executor for the study (`cluster`: submitit's "slurm", "local" or "debug";
    None: slurm where sbatch exists)."""
    try:
        import submitit  # optional: the SLURM executor only
    except ImportError as err:
        raise StudyError("the slurm executor needs submitit: pip install 'mvp[study]'") from err
    s = study.executor.slurm
    ex = submitit.AutoExecutor(folder=os.path.join(study_dir, "slurm", "%j"), cluster=cluster)
    params: dict[str, Any] = {
        "timeout_min": s.time_min,
        "name": f"mvp-{study.name}",
        "slurm_array_parallelism": s.array_parallelism,
        "gpus_per_node": s.gpus,
        "cpus_per_task": s.cpus,
    }
    if s.partition:
        params["slurm_partition"] = s.partition
    if s.account:
        params["slurm_account"] = s.account
    if s.mem_gb:
        params["mem_gb"] = s.mem_gb
    ex.update_parameters(**params)
    return ex


def submit_slurm(
    study: Study, study_dir: str, runs: Sequence[Run], cluster: str | None = None
) -> list[Any]:
    """One job per run, submitted as a job array; returns submitit's jobs."""
    ex = slurm_executor(study, study_dir, cluster)
    jobs = []
    with ex.batch():
        for run in runs:
            jobs.append(ex.submit(SlurmJob(study_dir, run)))
    for run, job in zip(runs, jobs, strict=True):
        print(f"{run.name}: submitted as job {job.job_id}", flush=True)
    return jobs


# -- status ------------------------------------------------------------------------------------
def status(study_dir: str, records: str | None = None) -> list[dict[str, Any]]:
    """Per run: name, state, iterations or steps logged, last logged success; `records`: a
    folder of run records, whose runs not finished here are `recorded` (run_study)."""
    manifest = load_manifest(study_dir)
    if records:
        records_for_ppo(manifest["definition"]["method"], study_dir)
    rows = []
    for r in manifest["runs"]:
        name = r["name"]
        current = state(study_dir, name)
        if (
            records
            and current != "finished"
            and recorded(records, name, r["train"], r.get("record", name))
        ):
            current = "recorded"
        folder = os.path.join(study_dir, "runs", name)
        progress, success = 0, None
        metrics = os.path.join(folder, "metrics.jsonl")
        if os.path.isfile(metrics):
            with open(metrics) as f:
                lines = [line for line in f if line.strip()]
            if lines:
                with contextlib.suppress(json.JSONDecodeError):
                    last = json.loads(lines[-1])
                    progress = int(last.get("iteration", last.get("step", 0)))
                    success = last.get("success_rate")
        rows.append(
            {
                "run": name,
                "state": current,
                "progress": progress,
                "train_success": success,
                "failures": len(attempts(study_dir, name)),
            }
        )
    return rows
