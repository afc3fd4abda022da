"""The results page's tables are written from the run records (mvp.study.results): the project's
own page matches its records, and a table is rebuilt, checked and refused as it should be."""

from __future__ import annotations

import json
import pathlib
import statistics

import pytest

from mvp.cli import main
from mvp.study.results import write_results
from mvp.study.spec import StudyError

REPO = pathlib.Path(__file__).resolve().parents[2]


def test_the_results_page_says_what_its_records_say() -> None:
    same, stale = write_results(str(REPO / "docs" / "results.toml"), check=True)
    assert same, f"run `mvp report results`: the tables {stale} differ from docs/runs"


def _record(path: pathlib.Path, seed: int, success: float, machine: dict | None = None) -> None:
    from mvp.rl.records import RECORD_FORMAT

    summary = {"env_steps": 8192, "wall_clock_s": 90.0} | ({"machine": machine} if machine else {})
    record = {
        "format": RECORD_FORMAT,
        "run": path.stem,
        "config": {"task": "FrankaReach", "task_version": 1, "seed": seed},
        "summary": summary,
        "eval": {
            "success_rate": success,
            "success_ci95": [success - 0.05, success + 0.05],
            "criteria": {"once": {"rate": success + 0.1, "ci95": [0, 1]}},
        },
        "metrics": {
            "iteration": [1, 2],
            "env_steps": [4096, 8192],
            "success_rate": [0.1, 0.3],
            "iteration_time": [2.0, 4.0],
        },
    }
    path.write_text(json.dumps(record))


def test_a_table_is_written_between_its_markers_and_checked(tmp_path, capsys) -> None:
    (tmp_path / "runs").mkdir()
    _record(tmp_path / "runs" / "a-s0.json", 0, 0.5, {"cpu": "Test CPU", "cpu_flags": ["avx2"]})
    _record(tmp_path / "runs" / "a-s1.json", 1, 0.7)
    manifest = tmp_path / "results.toml"
    manifest.write_text(
        'page = "page.md"\nrecords = "runs"\n[[table]]\nid = "t"\n'
        'columns = ["task", "seeds", "success", "mean", "criteria", "train_success", '
        '"env_steps", "wall_clock", "machine", "command", "records"]\n'
        '[[table.rows]]\nrecords = ["a-s0", "a-s1"]\ncommand = "mvp train --seed S"\n'
    )
    page = tmp_path / "page.md"
    page.write_text("# Results\n\nProse.\n\n<!-- results:t -->\nold\n<!-- /results:t -->\n\nEnd.\n")
    assert write_results(str(manifest), check=True) == (False, ["t"])
    assert "old" in page.read_text()  # --check writes nothing
    assert write_results(str(manifest)) == (False, ["t"])
    text = page.read_text()
    assert text.startswith("# Results\n\nProse.\n\n<!-- results:t -->\n| task | seeds |")
    assert text.endswith("<!-- /results:t -->\n\nEnd.\n")
    row = text.splitlines()[7]
    assert row.startswith("| FrankaReach | 2 (seeds 0, 1) | 0.500 (0.45–0.55), 0.700 (0.65–0.75) ")
    assert "| **0.600** (0.500–0.700) | once 0.700 | 0.200, 0.200 | 8 k |" in row
    assert "1.5 min (3.00 s per iteration, median)" in row
    assert "| Test CPU, not recorded | `mvp train --seed S` |" in row
    assert write_results(str(manifest), check=True) == (True, [])
    # The command: --check exits 1 naming the table when a record changes.
    _record(tmp_path / "runs" / "a-s1.json", 1, 0.9)
    with pytest.raises(SystemExit):
        main(["report", "results", "--manifest", str(manifest), "--check"])
    assert "(and quoted figures) t differ from what the records" in capsys.readouterr().err
    page.write_text("no markers here\n")
    with pytest.raises(StudyError, match="needs the markers <!-- results:t --> and"):
        write_results(str(manifest))
    manifest.write_text('[[table]]\nid = "t"\ncolumns = ["colour"]\n')
    with pytest.raises(StudyError, match="unknown columns \\['colour'\\]; choose among task"):
        write_results(str(manifest))


def test_the_in_view_column_splits_each_seed_by_where_the_goal_began(tmp_path) -> None:
    from mvp.study.results import Row, Table, table_markdown

    _record(tmp_path / "a-s0.json", 0, 0.5)
    _record(tmp_path / "a-s1.json", 1, 0.7)
    record = json.loads((tmp_path / "a-s1.json").read_text())
    record["eval"]["in_view_at_reset"] = {
        "goal": {
            "share": 0.9,
            "in_view": {"episodes": 180, "success_rate": 0.75, "ci95": [0.6, 0.8]},
            "out_of_view": {"episodes": 20, "success_rate": 0.25, "ci95": [0.1, 0.5]},
        }
    }
    (tmp_path / "a-s1.json").write_text(json.dumps(record))
    table = Table("t", ["seeds", "in_view"], [Row("", ["a-s0", "a-s1"])])
    row = table_markdown(table, str(tmp_path)).splitlines()[2]
    assert row == "| 2 (seeds 0, 1) | not recorded; goal 0.750 of 180 / 0.250 of 20 |"


def test_variants_and_imitation_tables_are_written_from_their_records(tmp_path) -> None:
    """`kind = "variants"` reads `mvp eval --variants` records (a column per variant);
    `kind = "bc"` reads an imitation study's record (a cell per task: the mean over seeds)."""
    variants = [
        {"variant": "none", "success_rate": 0.86, "success_ci95": [0.81, 0.90], "episodes": 200},
        {"variant": "size", "success_rate": 0.79, "success_ci95": [0.73, 0.84], "episodes": 200},
    ]
    (tmp_path / "p.variants.json").write_text(json.dumps(variants))
    study = {
        "table": [
            {"task": "FrankaReach", "encoder": "mae", "demos": 25, "mean": 0.5, "ci95": [0.4, 0.6]},
            {"task": "FrankaPick", "encoder": "mae", "demos": 25, "mean": 0.25, "ci95": [0.2, 0.3]},
        ]
    }
    (tmp_path / "bc.json").write_text(json.dumps(study))
    manifest = tmp_path / "results.toml"
    manifest.write_text(
        'page = "page.md"\nrecords = "."\n'
        '[[table]]\nid = "v"\nkind = "variants"\n'
        '[[table.rows]]\nlabel = "oracle"\nrecords = ["p.variants"]\n'
        '[[table]]\nid = "b"\nkind = "bc"\ntasks = ["FrankaReach", "FrankaPick"]\n'
        '[[table.rows]]\nlabel = "in-domain MAE"\nrecords = ["bc"]\nencoder = "mae"\ndemos = 25\n'
    )
    page = tmp_path / "page.md"
    markers = "<!-- results:{0} -->\n<!-- /results:{0} -->\n"
    page.write_text(markers.format("v") + markers.format("b"))
    write_results(str(manifest))
    lines = page.read_text().splitlines()
    assert lines[1] == "| policy | none | size | record |"
    assert lines[3] == (
        "| oracle (200 episodes per variant) | 0.860 (0.81–0.90) | 0.790 (0.73–0.84) | "
        "`docs/runs/p.variants.json` |"
    )
    assert lines[6] == "| input | demos | FrankaReach | FrankaPick |"
    assert lines[8] == "| in-domain MAE | 25 | 0.500 (0.40–0.60) | 0.250 (0.20–0.30) |"
    manifest.write_text(manifest.read_text().replace("demos = 25", "demos = 100"))
    with pytest.raises(StudyError, match="has 0 rows for FrankaReach, encoder 'mae', 100 demos"):
        write_results(str(manifest))
    manifest.write_text('[[table]]\nid = "b"\nkind = "bc"\n')
    with pytest.raises(StudyError, match="a bc table names its task columns"):
        write_results(str(manifest))


def test_numbers_in_prose_are_quoted_from_their_records(tmp_path) -> None:
    (tmp_path / "runs").mkdir()
    _record(tmp_path / "runs" / "a-s0.json", 0, 0.5)
    _record(tmp_path / "runs" / "a-s1.json", 1, 0.7)
    (tmp_path / "runs" / "bench.json").write_text(
        json.dumps({"rows": [{"name": "x", "fps": [1200.0, 1550.5]}, {"name": "y", "n": 1}]})
    )
    (tmp_path / "results.toml").write_text(
        'page = "page.md"\npages = ["README.md"]\nrecords = "runs"\n'
    )
    (tmp_path / "page.md").write_text("no tables\n")
    quotes = {
        "mean a-s*": "0.600",
        "success a-s0 a-s1": "0.500, 0.700",
        "range a-s?": "0.500–0.700",
        "rate a-s1": "0.700 (0.65–0.75)",
        "criterion once a-s*": "0.600–0.800",
        "last success_rate 1 a-s*": "0.30",
        "last success_rate 2 a-s0": "0.20",
        "reach success_rate 0.2 a-s0": "0.01",
        "minutes a-s0": "2",
        "json runs/bench.json 'rows/name=x/fps' %.0f": "1200–1550",
        "json runs/bench.json rows/0/fps/1 %.1f": "1550.5",
        "json runs/bench.json 'rows/name=y&n=1/n' %d": "1",
        "json runs/bench.json rows/0/fps/1 rows/0/fps/0 %.0f": "1200–1550",  # lowest, highest
        "mean a-s0 a-s*": "0.600",  # a record matched twice counts once
    }
    _record(tmp_path / "runs" / "b.partial.json", 0, 0.1)
    readme = tmp_path / "README.md"
    readme.write_text("".join(f"<!-- q {q} -->?<!-- /q -->\n" for q in quotes))
    manifest = str(tmp_path / "results.toml")
    same, stale = write_results(manifest, check=True)
    assert not same and stale == [f"README.md:{k}" for k in range(1, len(quotes) + 1)]
    write_results(manifest)
    assert readme.read_text() == "".join(
        f"<!-- q {q} -->{v}<!-- /q -->\n" for q, v in quotes.items()
    )
    assert write_results(manifest, check=True) == (True, [])
    for bad, why in (
        ("mean b-s*", "README.md:1: the quote `mean b-s\\*` no run record in .* matches .b-s\\*."),
        ("rate a-s*", "reads one record, and 2 match"),
        ("median a-s0", "unknown kind 'median'; the kinds: mean RECORDS"),
        ("criterion held a-s0", "a-s0 has no criterion 'held' \\(once\\)"),
        ("reach success_rate 0.9 a-s0", "success_rate never reaches 0.9"),
        ("json runs/bench.json rows/name=z/fps", "0 elements with name=z"),
        ("json runs/bench.json rows/0/speed", "has no 'rows/0/speed'"),
        ("last success_rate 0 a-s0", "average over at least 1 iteration"),
        ("reach success_rate high a-s0", "cannot be read \\(ValueError"),
        ("mean b", "no run record in .* matches 'b'"),  # b.partial.json is no run record
    ):
        readme.write_text(f"<!-- q {bad} -->0<!-- /q -->\n")
        with pytest.raises(StudyError, match=why):
            write_results(manifest, check=True)
    # a closing marker lost: refused, not read up to the next quote's (which it would eat)
    readme.write_text("<!-- q mean a-s0 -->0.1 and <!-- q mean a-s1 -->0.2<!-- /q -->\n")
    with pytest.raises(StudyError, match="README.md:1: a quote's marker without its partner"):
        write_results(manifest, check=True)
    (tmp_path / "results.toml").write_text('[[quote]]\nid = "q"\nrecords = ["a-s0"]\n')
    with pytest.raises(StudyError, match="quote a figure inline on its page"):
        write_results(manifest)


def test_a_variants_or_bc_table_refuses_what_it_cannot_read(tmp_path) -> None:
    (tmp_path / "v.json").write_text(json.dumps([{"variant": "none"}]))  # no success_rate
    manifest = tmp_path / "results.toml"
    manifest.write_text(
        'page = "page.md"\nrecords = "."\n[[table]]\nid = "v"\nkind = "variants"\n'
        '[[table.rows]]\nlabel = "p"\nrecords = ["v"]\n'
        # the manifest's own page, spelled another way, holds a quote too
        'pages = ["./page.md"]\n'
    )
    (tmp_path / "page.md").write_text(
        "<!-- results:v -->\n<!-- /results:v -->\n<!-- q mean a -->?<!-- /q -->\n"
    )
    _record(tmp_path / "a.json", 0, 0.25)
    with pytest.raises(StudyError, match="a record lacks what a variants table reads"):
        write_results(str(manifest))
    (tmp_path / "v.json").write_text(
        json.dumps([{"variant": "none", "success_rate": 0.5, "success_ci95": [0.4, 0.6]}])
    )
    write_results(str(manifest))  # one page, written once, with both
    text = (tmp_path / "page.md").read_text()
    assert "| p | 0.500 (0.40–0.60) |" in text and "-->0.250<!--" in text
    assert write_results(str(manifest), check=True) == (True, [])
    manifest.write_text('[[table]]\nid = "b"\nkind = "bc"\ntasks = ["T"]\ncolumns = ["task"]\n')
    with pytest.raises(StudyError, match="a bc table has its own columns; remove `columns`"):
        write_results(str(manifest))


def test_the_train_success_cell_and_the_last_quote_give_one_figure(tmp_path) -> None:
    """Iterations in which no episode ended log no success: the table's "last 10 iterations"
    cell and a `last success_rate 10` quote both average the last 10 values logged."""
    (tmp_path / "runs").mkdir()
    _record(tmp_path / "runs" / "a-s0.json", 0, 0.5)
    record = json.loads((tmp_path / "runs" / "a-s0.json").read_text())
    n = 14
    record["metrics"] = {
        "iteration": list(range(1, n + 1)),
        "env_steps": [4096 * i for i in range(1, n + 1)],
        "success_rate": [0.1 * (i % 10) for i in range(n - 2)] + [None, None],
        "iteration_time": [2.0] * n,
    }
    (tmp_path / "runs" / "a-s0.json").write_text(json.dumps(record))
    last10 = statistics.fmean(record["metrics"]["success_rate"][n - 12 : n - 2])
    (tmp_path / "results.toml").write_text(
        'page = "page.md"\nrecords = "runs"\n[[table]]\nid = "t"\n'
        'columns = ["seeds", "train_success"]\n[[table.rows]]\nrecords = ["a-s0"]\n'
    )
    (tmp_path / "page.md").write_text(
        "<!-- results:t -->\n<!-- /results:t -->\n"
        "<!-- q last success_rate 10 a-s0 -->?<!-- /q -->\n"
    )
    write_results(str(tmp_path / "results.toml"))
    text = (tmp_path / "page.md").read_text()
    assert f"| 1 (seed 0) | {last10:.3f} |" in text
    assert f"<!-- q last success_rate 10 a-s0 -->{last10:.2f}<!-- /q -->" in text
