"""Run records: one small JSON file per run with what its results need — the resolved config,
summary, evaluations (deterministic, and sampled where `mvp eval --sample` ran) and per-iteration
curves (success, criteria, return, length, reward terms, entropy, value loss, KL, iteration
time) — so tables and figures can be remade once the run folder (checkpoints, TensorBoard logs)
is gone. `read_metrics` reads a record as it reads a run folder."""

from __future__ import annotations

import json
import os
from typing import Any

from mvp.errors import UserError
from mvp.files import write_text_atomic

RECORD_FORMAT = 2
"""2: every config names its task version (format 1's records of earlier runs did not)."""
# Curves a record keeps: enough for docs/results.md's tables and figures, and the entropy (the
# policy's action std), value loss and KL that a diagnosis of a stalled run starts from. The
# policy loss, clip fraction and timings other than the iteration's stay in metrics.jsonl.
RECORD_KEYS = (
    "iteration",
    "env_steps",
    "success_rate",
    "episode_return",
    "episode_length",
    "entropy",
    "value_loss",
    "approx_kl",
    "iteration_time",
)
RECORD_PREFIXES = ("criterion/", "reward/")
EVAL_KEYS = frozenset({"success_rate", "success_ci95"})
"""What every report reads of a record's evaluation (`mvp eval`'s eval.json)."""


class RecordError(UserError, ValueError):
    """A run record that cannot be read."""


def read_metrics(path: str) -> list[dict[str, Any]]:
    """Per-iteration rows of a run folder (its metrics.jsonl) or of a run record file (.json)."""
    if path.endswith(".json") and os.path.isfile(path):
        return record_rows(load_record(path))
    with open(os.path.join(path, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def config_version(config: dict[str, Any], where: str) -> int:
    """The task version a stored run config names (a RecordError for a config without one)."""
    if "task_version" not in config:
        raise RecordError(
            f"{where}: its config names no task version; it was written by an mvp from before "
            "task versions (0.1.0 development), which this one does not read: train the run "
            "afresh"
        )
    return int(config["task_version"])


def run_version(path: str) -> int | None:
    """The task version of a run folder or record file (None: a folder without config.json,
    e.g. metrics alone)."""
    if path.endswith(".json") and os.path.isfile(path):
        return config_version(load_record(path)["config"], path)
    config = json_or_none(os.path.join(path, "config.json"))
    return None if config is None else config_version(config, path)


def json_or_none(path: str) -> dict[str, Any] | None:
    """The JSON file at `path`, or None where there is none (a run's summary, eval, ...)."""
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def _short(value: Any) -> Any:
    # 6 significant digits: below every figure docs/results.md quotes, a third of the size.
    return float(f"{value:.6g}") if isinstance(value, float) else value


def make_record(run_dir: str) -> dict[str, Any]:
    """The record of a run folder: config.json, summary.json and eval.json when present, and the
    kept curves as columns (None where a row lacks a key, e.g. a criterion added mid-run)."""
    rows = read_metrics(run_dir)
    if not rows:
        raise RecordError(f"{run_dir}: metrics.jsonl has no rows; nothing to record")
    kept = (k for row in rows for k in row if k in RECORD_KEYS or k.startswith(RECORD_PREFIXES))
    keys = list(dict.fromkeys(kept))  # first-logged order
    config = json_or_none(os.path.join(run_dir, "config.json"))
    if config is None:
        raise RecordError(f"{run_dir}: no config.json; is this a run folder of `mvp train`?")
    return {
        "format": RECORD_FORMAT,
        "run": os.path.basename(os.path.normpath(run_dir)),
        "config": config,
        "summary": json_or_none(os.path.join(run_dir, "summary.json")),
        "eval": json_or_none(os.path.join(run_dir, "eval.json")),
        # `mvp eval --sample`: the same evaluation with sampled actions
        "eval_sampled": json_or_none(os.path.join(run_dir, "eval-sampled.json")),
        "metrics": {k: [_short(r.get(k)) for r in rows] for k in keys},
    }


def write_record(run_dir: str, path: str) -> dict[str, Any]:
    """Writes `run_dir`'s record to `path` (atomically) and returns it."""
    record = make_record(run_dir)
    write_text_atomic(path, json.dumps(record, separators=(",", ":")) + "\n")
    return record


def load_record(path: str) -> dict[str, Any]:
    try:
        with open(path) as f:
            record = json.load(f)
    except json.JSONDecodeError as err:
        raise RecordError(
            f"{path} is not a run record (bad JSON: {err}); remake it with "
            "mvp report oracle RUNS_DIR FIG_DIR --records DIR"
        ) from err
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        raise RecordError(
            f"{path} is not a run record of format {RECORD_FORMAT} (found "
            f"{record.get('format') if isinstance(record, dict) else type(record).__name__!r})"
        )
    columns = record.get("metrics", {})
    lengths = {len(v) for v in columns.values()}
    if not columns or len(lengths) != 1:
        raise RecordError(f"{path}: its metrics columns are missing or of unequal lengths")
    for key in ("eval", "eval_sampled"):
        ev = record.get(key)
        if ev is not None and not (isinstance(ev, dict) and ev.keys() >= EVAL_KEYS):
            raise RecordError(
                f"{path}: its {key!r} is not an evaluation (it needs "
                f"{', '.join(sorted(EVAL_KEYS))}); was the file edited by hand? Remake it from "
                "its run folder (`mvp study report STUDY_DIR --records DIR`, or "
                "mvp.rl.records.write_record)"
            )
    return record


def record_rows(record: dict[str, Any]) -> list[dict[str, Any]]:
    """The record's curves as per-iteration rows, without the keys a row did not log."""
    columns = record["metrics"]
    n = len(next(iter(columns.values())))
    return [{k: v[i] for k, v in columns.items() if v[i] is not None} for i in range(n)]
