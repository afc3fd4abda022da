"""The results page's tables, written from the run records: `mvp report results`.

A manifest (docs/results.toml) says which records form which table and which columns it has;
each table stands in the page (docs/results.md) between two markers,

    <!-- results:ID -->
    | task | ... |
    <!-- /results:ID -->

and everything between them is written by the code: success per seed with its interval, the
mean over seeds with a bootstrap interval, criteria, env steps, wall-clock and time per
iteration, the machine, the command, the record files. Prose outside the markers is the
author's. `mvp report results --check` exits non-zero where the page differs from what the
records say (CI runs it), so a number on the page is never one copied by hand.

    [[table]]
    id = "oracle-v1"
    columns = ["task", "version", "seeds", "success", "mean", "criteria", "env_steps",
               "wall_clock", "machine", "command", "records"]
    [[table.rows]]
    label = "the paper's critic"          # the `setting` column's text
    records = ["FrankaReach-v1-state-s0", "FrankaReach-v1-state-s1"]   # files in `records`
    command = "mvp train --task FrankaReach --obs state --seed S"
    note = ""                              # appended to the records cell

Two other kinds of table read other records: `kind = "variants"` (a row per policy, its label
and the variants record `mvp eval --variants` wrote, docs/runs/<name>.json: a column per variant)
and `kind = "bc"` (a row per encoder and demo count of an imitation study's record, `encoder`
and `demos` naming the row, `tasks` the columns: each cell the mean success over its seeds with
its bootstrap interval, as the study's own report gives it).

A number in prose is an inline quote that says where it comes from, written and checked like
the tables, on the manifest's page and on the `pages` it lists (the README, say):

    reaches <!-- q mean FrankaReach-v1-pixels-maepixmc-lrpreset-s* -->0.420<!-- /q --> over 3 seeds

The words after `q` are a kind, its arguments, then the records it reads (names in `records`,
without .json; shell-style patterns, each matching at least one); the text up to `<!-- /q -->`
is written by the code (`QUOTE_KINDS`). Several records give a range "lo–hi" where a kind
reads one figure per record.
"""

from __future__ import annotations

import fnmatch
import json
import os
import re
import shlex
import statistics
from dataclasses import dataclass, field
from typing import Any

import tomllib

from mvp.files import write_text_atomic
from mvp.machine import machine_label
from mvp.rl.records import RecordError, load_record, record_rows
from mvp.study.report import bootstrap_interval
from mvp.study.spec import StudyError

COLUMNS: dict[str, str] = {
    "task": "task",
    "version": "version",
    "setting": "setting",
    "seeds": "seeds",
    "success": "eval success per seed (95 % CI)",
    "mean": "mean (95 % CI over seeds)",
    "criteria": "criteria (mean)",
    "in_view": "success with the point of interest in view at reset / out of view (episodes)",
    "train_success": "train success, last 10 iterations (mean)",
    "env_steps": "env steps",
    "wall_clock": "wall-clock per run",
    "machine": "machine",
    "precision": "features",
    "command": "command",
    "records": "records",
}
"""The columns a table may have, and their headers."""


@dataclass
class Row:
    label: str
    records: list[str]
    command: str = ""
    note: str = ""
    encoder: str = ""  # kind "bc": the study's encoder key
    demos: int = 0  # kind "bc": the demo count


@dataclass
class Table:
    id: str
    columns: list[str]
    rows: list[Row] = field(default_factory=list)
    kind: str = "runs"
    tasks: list[str] = field(default_factory=list)  # kind "bc": the task columns


KINDS = ("runs", "variants", "bc")
"""The kinds of table: run records, variants records, an imitation study's record."""


@dataclass
class Manifest:
    page: str
    records: str
    tables: list[Table]
    pages: list[str] = field(default_factory=list)
    """Other pages whose inline quotes are written from the records (the README)."""
    root: str = ""
    """The repository's folder, against which a `json` quote's file is found."""


def load_manifest(path: str) -> Manifest:
    """The results manifest (TOML), checked: columns, records and ids."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as err:
        raise StudyError(f"cannot read the results manifest {path}: {err}") from err
    except tomllib.TOMLDecodeError as err:
        raise StudyError(f"{path} is not valid TOML: {err}") from err
    base = os.path.dirname(os.path.abspath(path))
    root = os.path.dirname(base) if os.path.basename(base) == "docs" else base
    tables, seen = [], set()
    for t in data.get("table", []):
        tid = t.get("id", "")
        if not tid or tid in seen:
            raise StudyError(f"{path}: every [[table]] needs its own id (got {tid!r})")
        seen.add(tid)
        kind = t.get("kind", "runs")
        if kind not in KINDS:
            raise StudyError(f"{path}: table {tid}: unknown kind {kind!r}; choose among {KINDS}")
        if kind == "bc" and not t.get("tasks"):
            raise StudyError(f"{path}: table {tid}: a bc table names its task columns (tasks)")
        unknown = [c for c in t.get("columns", []) if c not in COLUMNS]
        if kind == "runs" and (unknown or not t.get("columns")):
            raise StudyError(
                f"{path}: table {tid}: unknown columns {unknown}; choose among "
                + ", ".join(COLUMNS)
            )
        rows = [
            Row(
                r.get("label", ""),
                list(r.get("records", [])),
                r.get("command", ""),
                r.get("note", ""),
                r.get("encoder", ""),
                int(r.get("demos", 0)),
            )
            for r in t.get("rows", [])
        ]
        if any(not r.records for r in rows):
            raise StudyError(f"{path}: table {tid}: every row names its records")
        if kind != "runs" and t.get("columns"):
            raise StudyError(
                f"{path}: table {tid}: a {kind} table has its own columns; remove `columns`"
            )
        if kind != "runs" and any(len(r.records) != 1 for r in rows):
            raise StudyError(f"{path}: table {tid}: each row of a {kind} table names one record")
        tables.append(Table(tid, list(t.get("columns", [])), rows, kind, list(t.get("tasks", []))))
    if "quote" in data:
        raise StudyError(
            f"{path}: [[quote]] entries are gone: quote a figure inline on its page, "
            "`<!-- q mean RECORD... -->0.420<!-- /q -->`, and list the page in `pages`"
        )
    page = os.path.realpath(os.path.join(root, data.get("page", "docs/results.md")))
    pages = [os.path.realpath(os.path.join(root, p)) for p in data.get("pages", [])]
    return Manifest(
        page=page,
        records=os.path.join(root, data.get("records", "docs/runs")),
        tables=tables,
        pages=[p for p in dict.fromkeys(pages) if p != page],
        root=root,
    )


# -- cells ----------------------------------------------------------------------------------------
def _steps(n: float) -> str:
    return f"{n / 1e6:.1f} M" if n >= 1e6 else f"{n / 1e3:.0f} k"


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.0f} min" if seconds >= 600 else f"{seconds / 60:.1f} min"


class _Run:
    """What the cells need of one record."""

    def __init__(self, name: str, record: dict[str, Any]):

        self.name = name
        self.config = record.get("config", {})
        self.summary = record.get("summary") or {}
        self.eval = record.get("eval")
        self.rows = record_rows(record)

    @property
    def seed(self) -> int:
        return int(self.config.get("seed", 0))

    @property
    def success(self) -> float | None:
        return None if self.eval is None else float(self.eval["success_rate"])

    @property
    def iteration_median(self) -> float | None:
        times = [r["iteration_time"] for r in self.rows if "iteration_time" in r]
        return statistics.median(times) if times else None


def _in_view(run: _Run) -> str:
    """A run's eval success split by whether each point of interest began in the wrist image,
    e.g. "goal 0.428 of 180 / 0.050 of 20"."""
    split = (run.eval or {}).get("in_view_at_reset")
    if not split:
        return "not recorded"
    parts = []
    for point, s in split.items():
        a, b = s.get("in_view", {}), s.get("out_of_view", {})
        side = [
            f"{x['success_rate']:.3f} of {x['episodes']}" if x.get("episodes") else "none"
            for x in (a, b)
        ]
        parts.append(f"{point} {side[0]} / {side[1]}")
    return ", ".join(parts)


def _cells(table: Table, row: Row, runs: list[_Run]) -> dict[str, str]:

    runs = sorted(runs, key=lambda r: r.seed)
    cfg = runs[0].config
    rates = [r.success for r in runs if r.success is not None]
    cells: dict[str, str] = {}
    cells["task"] = cfg.get("task", "")
    cells["setting"] = row.label or "–"
    versions = sorted({f"v{r.config.get('task_version')}" for r in runs})
    cells["version"] = ", ".join(versions)
    seeds = [r.seed for r in runs]
    cells["seeds"] = (
        f"{len(seeds)} (seed{'s' if len(seeds) > 1 else ''} " + ", ".join(map(str, seeds)) + ")"
    )
    per_seed = []
    for r in runs:
        if r.eval is None:
            per_seed.append("not evaluated")
            continue
        lo, hi = r.eval["success_ci95"]
        per_seed.append(f"{r.success:.3f} ({lo:.2f}–{hi:.2f})")
    cells["success"] = ", ".join(per_seed)
    if rates:
        mean = statistics.fmean(rates)
        if len(rates) > 1:
            lo, hi = bootstrap_interval(rates)
            cells["mean"] = f"**{mean:.3f}** ({lo:.3f}–{hi:.3f})"
        else:
            cells["mean"] = f"**{mean:.3f}** (one seed)"
    else:
        cells["mean"] = "–"
    names = sorted({k for r in runs if r.eval for k in (r.eval.get("criteria") or {})})
    crit = []
    for name in names:
        values = [
            r.eval["criteria"][name]["rate"]
            for r in runs
            if r.eval and name in r.eval.get("criteria", {})
        ]
        crit.append(f"{name} {statistics.fmean(values):.3f}")
    cells["criteria"] = ", ".join(crit) or "–"
    cells["in_view"] = "; ".join(_in_view(r) for r in runs)
    train = [m for m in (_last_mean(r, "success_rate", 10) for r in runs) if m is not None]
    cells["train_success"] = ", ".join(f"{t:.3f}" for t in train) or "–"
    steps = sorted(
        {
            int(r.summary.get("env_steps") or (r.rows[-1].get("env_steps", 0) if r.rows else 0))
            for r in runs
        }
    )
    cells["env_steps"] = ", ".join(_steps(s) for s in steps)
    walls = []
    for r in runs:
        wall = r.summary.get("wall_clock_s")
        median = r.iteration_median
        text = _minutes(wall) if wall else "–"
        if median:
            text += f" ({median:.2f} s per iteration, median)"
        walls.append(text)
    cells["wall_clock"] = "; ".join(walls)
    machines = []
    for r in runs:
        label = machine_label(r.summary.get("machine"))
        machines.append("not recorded" if label == "unknown" else label)
    cells["machine"] = ", ".join(dict.fromkeys(machines))
    precisions = [r.summary.get("encoder_precision") or "not recorded" for r in runs]
    cells["precision"] = ", ".join(dict.fromkeys(precisions))
    cells["command"] = f"`{row.command}`" if row.command else "–"
    files = [f"`docs/runs/{r.name}.json`" for r in runs]
    cells["records"] = ", ".join(files) + (f" {row.note}" if row.note else "")
    return cells


def _read_json(table: Table, records_dir: str, name: str) -> Any:
    import json

    path = os.path.join(records_dir, name + ".json")
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        raise StudyError(
            f"table {table.id}: no record {path}; name a file of {records_dir} (without .json)"
        ) from None
    except (OSError, ValueError) as err:
        raise StudyError(f"table {table.id}: {path} is not a readable record: {err}") from err


def _rate(rate: float, interval: Any) -> str:
    lo, hi = interval
    return f"{rate:.3f} ({lo:.2f}–{hi:.2f})"


def _variants_markdown(table: Table, records_dir: str) -> str:
    """A row per policy: its success under each variant (Wilson 95 % interval), its record."""
    records = [_read_json(table, records_dir, r.records[0]) for r in table.rows]
    names: list[str] = []
    for rec in records:
        if not isinstance(rec, list) or not all("variant" in v for v in rec):
            raise StudyError(f"table {table.id}: a variants record is a list of variants")
        names += [v["variant"] for v in rec if v["variant"] not in names]
    lines = [
        "| policy | " + " | ".join(names) + " | record |",
        "|" + "---|" * (len(names) + 2),
    ]
    for row, rec in zip(table.rows, records, strict=True):
        by = {v["variant"]: v for v in rec}
        cells = [
            _rate(by[n]["success_rate"], by[n]["success_ci95"]) if n in by else "–" for n in names
        ]
        episodes = sorted({v.get("episodes") for v in rec if v.get("episodes")})
        label = row.label + (f" ({episodes[0]} episodes per variant)" if len(episodes) == 1 else "")
        record = f"`docs/runs/{row.records[0]}.json`" + (f" {row.note}" if row.note else "")
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {record} |")
    return "\n".join(lines)


def _bc_markdown(table: Table, records_dir: str) -> str:
    """A row per encoder and demo count: mean success over seeds (bootstrap interval) per task."""
    lines = [
        "| input | demos | " + " | ".join(table.tasks) + " |",
        "|" + "---|" * (len(table.tasks) + 2),
    ]
    for row in table.rows:
        rec = _read_json(table, records_dir, row.records[0])
        cells = []
        for task in table.tasks:
            hit = [
                t
                for t in rec.get("table", [])
                if t.get("task") == task
                and t.get("encoder") == row.encoder
                and int(t.get("demos", -1)) == row.demos
            ]
            if len(hit) != 1:
                raise StudyError(
                    f"table {table.id}: {row.records[0]} has {len(hit)} rows for {task}, "
                    f"encoder {row.encoder!r}, {row.demos} demos (want one)"
                )
            cells.append(_rate(hit[0]["mean"], hit[0]["ci95"]))
        lines.append(f"| {row.label or row.encoder} | {row.demos} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table_markdown(table: Table, records_dir: str) -> str:
    """The table's markdown from the records."""
    if table.kind in ("variants", "bc"):
        try:
            if table.kind == "variants":
                return _variants_markdown(table, records_dir)
            return _bc_markdown(table, records_dir)
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            if isinstance(err, StudyError):
                raise
            raise StudyError(
                f"table {table.id}: a record lacks what a {table.kind} table reads "
                f"({type(err).__name__}: {err}); is it the record `mvp "
                + ("eval --variants" if table.kind == "variants" else "study report")
                + "` writes?"
            ) from err
    lines = [
        "| " + " | ".join(COLUMNS[c] for c in table.columns) + " |",
        "|" + "---|" * len(table.columns),
    ]
    for row in table.rows:
        runs = []
        for name in row.records:
            path = os.path.join(records_dir, name + ".json")
            if not os.path.exists(path):
                raise StudyError(
                    f"table {table.id}: no record {path}; name a file of {records_dir} "
                    "(without .json)"
                )
            try:
                runs.append(_Run(name, load_record(path)))
            except RecordError as err:
                raise StudyError(f"table {table.id}: {err}") from err
        cells = _cells(table, row, runs)
        lines.append("| " + " | ".join(cells[c] for c in table.columns) + " |")
    return "\n".join(lines)


def _markers(tid: str) -> tuple[str, str]:
    return f"<!-- results:{tid} -->", f"<!-- /results:{tid} -->"


QUOTE = re.compile(r"<!-- q (?P<spec>(?:(?!-->).)*?) -->(?P<text>(?:(?!<!-- /?q ).)*?)<!-- /q -->")
"""An inline quote: `<!-- q KIND ARGS... RECORDS... -->text<!-- /q -->`, on one line (its
text holds no other quote's marker)."""

MARKER = re.compile(r"<!-- /?q ")
"""Either marker of an inline quote: one left over once the quotes are taken is an error."""

QUOTE_KINDS: dict[str, str] = {
    "mean": "mean RECORDS: the mean eval success (0.420)",
    "success": "success RECORDS: each record's eval success, by seed (0.390, 0.455)",
    "range": "range RECORDS: the lowest and highest eval success (0.390–0.455)",
    "rate": "rate RECORD: one eval success with its 95 % interval (0.390 (0.33–0.46))",
    "successes": "successes RECORD: successful episodes of the evaluation (185 of 200)",
    "criterion": "criterion NAME RECORDS: an eval criterion's rate (held 0.870)",
    "last": "last METRIC N RECORDS: a training METRIC averaged over the last N iterations (0.31)",
    "reach": "reach METRIC X RECORDS: env steps (M) where a training METRIC first reaches X",
    "minutes": "minutes RECORDS: wall-clock minutes of the runs (63–113)",
    "json": "json FILE KEY... [%FORMAT]: a value of a JSON file (KEY: a/b/0, a/field=value&...; "
    "several keys: their lowest and highest; FORMAT: Python's, default %.3f)",
}
"""What an inline quote can say, and how it is written."""


def _spread(values: list[float], fmt: str) -> str:
    lo, hi = min(values), max(values)
    a, b = format(lo, fmt), format(hi, fmt)
    return a if a == b else f"{a}–{b}"


def _last_mean(run: _Run, metric: str, n: int) -> float | None:
    """The mean of the last `n` values of a training `metric` the run logged (an iteration in
    which no episode ended logs no success): the tables' and the quotes' one figure; None if
    it logged none."""
    last = [x[metric] for x in run.rows if metric in x][-n:]
    return statistics.fmean(last) if last else None


def _quoted_runs(patterns: list[str], records_dir: str) -> list[_Run]:
    """The run records the patterns match, each once (not `.partial` or `.variants` files:
    they are not finished run records)."""
    if not patterns:
        raise StudyError("names no records")
    names = sorted(
        n[: -len(".json")]
        for n in os.listdir(records_dir)
        if n.endswith(".json") and not n.endswith((".partial.json", ".variants.json"))
    )
    hits: dict[str, None] = {}
    for pattern in patterns:
        found = fnmatch.filter(names, pattern)
        if not found:
            raise StudyError(f"no run record in {records_dir} matches {pattern!r}")
        hits |= dict.fromkeys(found)
    runs = [_cached_run(os.path.join(records_dir, name + ".json"), name) for name in hits]
    return sorted(runs, key=lambda r: r.seed)


_RUNS: dict[tuple[str, int], _Run] = {}
"""Records read for quotes, by path and modification time (a page quotes each many times)."""


def _cached_run(path: str, name: str) -> _Run:
    key = (path, os.stat(path).st_mtime_ns)
    if key not in _RUNS:
        try:
            _RUNS[key] = _Run(name, load_record(path))
        except RecordError as err:
            raise StudyError(str(err)) from err
    return _RUNS[key]


def _evaluated(runs: list[_Run]) -> list[_Run]:
    missing = [r.name for r in runs if r.eval is None]
    if missing:
        raise StudyError(f"{', '.join(missing)} was not evaluated")
    return runs


def _one(runs: list[_Run]) -> _Run:
    if len(runs) != 1:
        raise StudyError(f"reads one record, and {len(runs)} match")
    return runs[0]


def _at(value: Any, key: str, path: str) -> Any:
    """`value`'s part at KEY (a/b/0, a/field=value&field=value)."""
    for part in key.split("/"):
        eq = "=" in part
        try:
            if eq:  # the list element whose fields equal the values
                want = [c.partition("=")[::2] for c in part.split("&")]
                hits = [v for v in value if all(str(v.get(k)) == w for k, w in want)]
            elif isinstance(value, list):
                value = value[int(part)]
            else:
                value = value[part]
        except (KeyError, IndexError, ValueError, TypeError, AttributeError):
            raise StudyError(f"{path} has no {key!r} (at {part!r})") from None
        if eq:
            if len(hits) != 1:
                raise StudyError(f"{path}: {len(hits)} elements with {part} (want one)")
            value = hits[0]
    return value


def _json_value(manifest: Manifest, args: list[str]) -> str:
    fmt = args.pop()[1:] if len(args) > 2 and args[-1].startswith("%") else ".3f"
    if len(args) < 2:
        raise StudyError(f"usage: {QUOTE_KINDS['json']}")
    path = os.path.join(manifest.root, args[0])
    try:
        with open(path) as f:
            data: Any = json.load(f)
    except (OSError, ValueError) as err:
        raise StudyError(f"cannot read {path}: {err}") from err
    values = [_at(data, key, path) for key in args[1:]]
    try:
        if len(values) > 1:
            return _spread([float(v) for v in values], fmt)
        if isinstance(values[0], list):
            return "–".join(format(v, fmt) for v in values[0])
        return format(values[0], fmt)
    except (TypeError, ValueError) as err:
        raise StudyError(f"{path}: {values!r} are not numbers for {fmt!r}") from err


def quote_text(spec: str, manifest: Manifest) -> str:
    """What the inline quote `spec` (its words after `q`) says, from the records."""
    try:
        words = shlex.split(spec)
    except ValueError as err:
        raise StudyError(f"cannot read it: {err}") from err
    if not words or words[0] not in QUOTE_KINDS:
        kinds = "; ".join(QUOTE_KINDS.values())
        raise StudyError(f"unknown kind {words[0] if words else ''!r}; the kinds: {kinds}")
    kind, args = words[0], words[1:]
    try:
        if kind == "json":
            return _json_value(manifest, args)
        return _record_quote(kind, args, manifest)
    except (KeyError, ValueError, TypeError) as err:
        if isinstance(err, StudyError):
            raise
        raise StudyError(
            f"cannot be read ({type(err).__name__}: {err}); usage: {QUOTE_KINDS[kind]}"
        ) from None


def _record_quote(kind: str, args: list[str], manifest: Manifest) -> str:
    takes = {"criterion": 1, "last": 2, "reach": 2}.get(kind, 0)
    own, patterns = args[:takes], args[takes:]
    if len(own) < takes:
        raise StudyError(f"usage: {QUOTE_KINDS[kind]}")
    runs = _quoted_runs(patterns, manifest.records)
    if kind == "mean":
        return f"{statistics.fmean(r.success for r in _evaluated(runs)):.3f}"
    if kind == "success":
        return ", ".join(f"{r.success:.3f}" for r in _evaluated(runs))
    if kind == "range":
        return _spread([r.success for r in _evaluated(runs)], ".3f")
    if kind == "rate":
        run = _one(_evaluated(runs))
        lo, hi = run.eval["success_ci95"]
        return f"{run.success:.3f} ({lo:.2f}–{hi:.2f})"
    if kind == "successes":
        run = _one(_evaluated(runs))
        n = int(run.eval["episodes"])
        return f"{round(run.success * n)} of {n}"
    if kind == "criterion":
        rates = []
        for r in _evaluated(runs):
            criteria = r.eval.get("criteria") or {}
            if own[0] not in criteria:
                raise StudyError(f"{r.name} has no criterion {own[0]!r} ({', '.join(criteria)})")
            rates.append(criteria[own[0]]["rate"])
        return _spread(rates, ".3f")
    if kind == "last":
        metric, n = own[0], int(own[1])
        if n < 1:
            raise StudyError(f"last {metric} {n}: average over at least 1 iteration")
        means = []
        for r in runs:
            mean = _last_mean(r, metric, n)
            if mean is None:
                raise StudyError(f"{r.name} logged no {metric}")
            means.append(mean)
        return _spread(means, ".2f")
    if kind == "reach":
        metric, level = own[0], float(own[1])
        steps = []
        for r in runs:
            hit = [
                x["env_steps"] for x in r.rows if "env_steps" in x and x.get(metric, -1) >= level
            ]
            if not hit:
                raise StudyError(f"{r.name}: {metric} never reaches {level:g}")
            steps.append(hit[0] / 1e6)
        return _spread(steps, ".2f")
    # minutes
    walls = []
    for r in runs:
        wall = r.summary.get("wall_clock_s")
        if not wall:
            raise StudyError(f"{r.name} has no wall-clock")
        walls.append(wall / 60)
    return _spread(walls, ".0f")


def _quote_page(manifest: Manifest, page: str, text: str) -> tuple[str, list[str]]:
    """`text` (of `page`) with every inline quote written from the records; and where the
    quotes that changed stand (page:line). A marker without its partner on its line (a quote
    split over two lines, a closing marker lost) is refused."""
    changed: list[str] = []
    out = []
    for number, line in enumerate(text.split("\n"), start=1):
        where = f"{os.path.relpath(page, manifest.root)}:{number}"

        def write(m: re.Match, where: str = where) -> str:
            try:
                now = quote_text(m["spec"], manifest)
            except StudyError as err:
                raise StudyError(f"{where}: the quote `{m['spec']}` {err}") from None
            if now != m["text"]:
                changed.append(where)
            return f"<!-- q {m['spec']} -->{now}<!-- /q -->"

        if MARKER.search(QUOTE.sub("", line)):
            raise StudyError(
                f"{where}: a quote's marker without its partner on the line; a quote is "
                "<!-- q KIND ... -->text<!-- /q --> on one line"
            )
        out.append(QUOTE.sub(write, line))
    return "\n".join(out), changed


def render_page(manifest: Manifest, text: str) -> str:
    """The page `text` with every table of the manifest written between its markers."""
    for table in manifest.tables:
        begin, end = _markers(table.id)
        if text.count(begin) != 1 or text.count(end) != 1:
            raise StudyError(
                f"{manifest.page} needs the markers {begin} and {end} once each (the table "
                f"{table.id} goes between them)"
            )
        head, rest = text.split(begin)
        _, tail = rest.split(end)
        body = table_markdown(table, manifest.records)
        text = f"{head}{begin}\n{body}\n{end}{tail}"
    return text


def write_results(manifest_path: str, check: bool = False) -> tuple[bool, list[str]]:
    """Write (or with `check`, compare) the page's tables and the quotes of every page; returns
    (whether the pages were up to date, the ids of the tables and the page:line of the quotes
    that differed)."""
    manifest = load_manifest(manifest_path)
    pages = {}
    for page in (manifest.page, *manifest.pages):
        try:
            with open(page) as f:
                pages[page] = f.read()
        except OSError as err:
            raise StudyError(f"cannot read {page}: {err}") from err
    stale: list[str] = []
    new = {}
    for page, old in pages.items():
        new[page], changed = _quote_page(manifest, page, old)
        stale += changed
    text = new[manifest.page]
    new[manifest.page] = render_page(manifest, text)
    for table in manifest.tables:
        begin, end = _markers(table.id)
        if text.split(begin)[1].split(end)[0] != new[manifest.page].split(begin)[1].split(end)[0]:
            stale.append(table.id)
    if not check:
        for page, old in pages.items():
            if new[page] != old:
                write_text_atomic(page, new[page])
    return all(pages[p] == new[p] for p in pages), stale
