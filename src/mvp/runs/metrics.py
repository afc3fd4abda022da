"""The metrics log of a run: metrics.jsonl (every key of every row), metrics.csv (the first
row's columns) and TensorBoard (run_dir/tb, when torch's writer is available).

Rows carry an index (`iteration` for PPO, `step` for MAE) and an x-axis for TensorBoard
(`env_steps` for PPO, `step` for MAE). A resumed run first drops the rows its killed session
logged after the checkpoint it resumes from, since it logs those again; a last line cut short
by a kill is dropped with them.
"""

from __future__ import annotations

import csv
import io
import json
import os
from typing import Any

from mvp.files import write_text_atomic

JSONL = "metrics.jsonl"
CSV = "metrics.csv"


class MetricsLog:
    """Append rows to a run folder's metrics files (rank 0 only).

    `index`: the key that numbers the rows; `x`: the TensorBoard step key; `resume_from`: the
    index value and the x value of the checkpoint a resumed run continues from (None: a run
    from its start)."""

    def __init__(
        self,
        run_dir: str,
        index: str,
        x: str,
        tensorboard: bool = True,
        resume_from: tuple[float, float] | None = None,
    ):
        self.index, self.x = index, x
        if resume_from is not None:
            drop_rows_after(run_dir, index, resume_from[0])
        self.jsonl = open(os.path.join(run_dir, JSONL), "a")  # noqa: SIM115  (closed in close())
        self.csv_path = os.path.join(run_dir, CSV)
        self.csv_fields: list[str] | None = None
        self.tb: Any = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter  # heavy: only with --tensorboard

                purge = None if resume_from is None else int(resume_from[1]) + 1
                self.tb = SummaryWriter(os.path.join(run_dir, "tb"), purge_step=purge)
            except ImportError:
                self.tb = None

    def log(self, row: dict[str, float]) -> None:
        self.jsonl.write(json.dumps(row) + "\n")
        self.jsonl.flush()
        new = not os.path.exists(self.csv_path) or os.path.getsize(self.csv_path) == 0
        if self.csv_fields is None:
            # A resumed run keeps the columns of the file it appends to (metrics.jsonl has all).
            self.csv_fields = list(row) if new else _csv_header(self.csv_path)
        with open(self.csv_path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.csv_fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self.tb is not None:
            for k, v in row.items():
                if k != self.index and v is not None:  # (None: not measured at this row)
                    self.tb.add_scalar(k, v, int(row[self.x]))

    def close(self) -> None:
        self.jsonl.close()
        if self.tb is not None:
            self.tb.close()


def last_row(run_dir: str, index: str, value: float) -> dict[str, float]:
    """The metrics row whose `index` is `value` ({} if there is none)."""
    path = os.path.join(run_dir, JSONL)
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip() and _index_of(line, index) == value]
    return rows[-1] if rows else {}


def _csv_header(path: str) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f))


def drop_rows_after(run_dir: str, index: str, value: float) -> None:
    """Keep only the metrics rows whose `index` is <= `value` (files rewritten atomically); a
    line that does not parse (cut short by a kill) is dropped too."""
    jsonl_path = os.path.join(run_dir, JSONL)
    if os.path.exists(jsonl_path):
        with open(jsonl_path) as f:
            lines = [line for line in f if line.strip()]
        kept = [line for line in lines if _index_of(line, index) <= value]
        if len(kept) < len(lines) or (kept and not kept[-1].endswith("\n")):
            write_text_atomic(jsonl_path, "".join(line.rstrip("\n") + "\n" for line in kept))
    csv_path = os.path.join(run_dir, CSV)
    if os.path.exists(csv_path):
        with open(csv_path, newline="") as f:
            rows = [r for r in csv.reader(f) if r]
        if len(rows) > 1:
            column = rows[0].index(index)
            kept_rows = [rows[0]] + [r for r in rows[1:] if _csv_index(r, column) <= value]
            if len(kept_rows) < len(rows):
                buffer = io.StringIO()
                csv.writer(buffer).writerows(kept_rows)
                write_text_atomic(csv_path, buffer.getvalue())


def _index_of(line: str, index: str) -> float:
    try:
        return float(json.loads(line)[index])
    except (ValueError, KeyError, TypeError):
        return float("inf")  # a half-written or foreign line: dropped


def _csv_index(row: list[str], column: int) -> float:
    try:
        return float(row[column])
    except (ValueError, IndexError):
        return float("inf")
