from __future__ import annotations

import json

import pytest

from mvp.rl.plots import plot_success
from mvp.rl.records import RecordError, load_record, make_record, read_metrics, write_record


def _run(tmp_path, finished: bool = True):
    run = tmp_path / "KukaPick-state-s0"
    run.mkdir()
    rows = [
        {
            "iteration": i,
            "env_steps": 8192 * i,
            "success_rate": 0.1 * i,
            "episode_return": 12.3456789 * i,
            "policy_loss": 0.5,  # not kept: stays in the run folder
            "entropy": 9.5 - 0.1 * i,  # kept: the action std's trend
            "reward/lift_bonus": 0.25 * i,
            "iteration_time": 1.5,
            **({"criterion/held": 0.05 * i} if i > 1 else {}),  # a criterion added on resume
        }
        for i in range(1, 5)
    ]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "config.json").write_text(json.dumps({"task": "KukaPick", "task_version": 1, "seed": 0}))
    if finished:
        (run / "summary.json").write_text(json.dumps({"iterations": 4}))
        (run / "eval.json").write_text(
            json.dumps({"success_rate": 0.5, "success_ci95": [0.43, 0.57], "episodes": 200})
        )
    return run, rows


def test_a_record_keeps_the_curves_and_reads_like_the_run_folder(tmp_path) -> None:
    run, rows = _run(tmp_path)
    path = tmp_path / "records" / "KukaPick-state-s0.json"
    record = write_record(str(run), str(path))
    assert record == load_record(str(path))
    assert record["run"] == "KukaPick-state-s0"
    assert record["config"]["task"] == "KukaPick"
    assert record["summary"] == {"iterations": 4} and record["eval"]["success_rate"] == 0.5
    kept = read_metrics(str(path))
    assert len(kept) == len(rows) == len(read_metrics(str(run)))
    for got, row in zip(kept, rows, strict=True):
        assert "policy_loss" not in got
        assert set(got) == set(row) - {"policy_loss"}  # the row without a criterion still lacks it
        for k, v in got.items():
            assert v == pytest.approx(row[k], rel=1e-5)  # 6 significant digits
    out = tmp_path / "success.png"
    labels = plot_success([("record", str(path)), ("folder", str(run))], str(out))
    assert labels == ["record", "folder"]  # held is not logged by every row: not drawn
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_running_run_has_no_summary_and_no_eval(tmp_path) -> None:
    run, _ = _run(tmp_path, finished=False)
    record = make_record(str(run))
    assert record["summary"] is None and record["eval"] is None and record["eval_sampled"] is None


def test_bad_records_and_folders_are_refused_clearly(tmp_path) -> None:
    run, _ = _run(tmp_path)
    (run / "config.json").unlink()
    with pytest.raises(RecordError, match="no config.json"):
        make_record(str(run))
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "metrics.jsonl").write_text("")
    with pytest.raises(RecordError, match="no rows"):
        make_record(str(empty))
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": 2, "metrics": ')
    with pytest.raises(RecordError, match="bad JSON"):
        load_record(str(bad))
    bad.write_text(json.dumps({"format": 99, "metrics": {}}))
    with pytest.raises(RecordError, match="format 2"):
        load_record(str(bad))
    bad.write_text(json.dumps({"format": 2, "metrics": {"a": [1], "b": [1, 2]}}))
    with pytest.raises(RecordError, match="unequal lengths"):
        load_record(str(bad))
    for ev in ({"mean_return": 1.0}, [0.5], {"success_rate": 0.5}):
        bad.write_text(json.dumps({"format": 2, "metrics": {"a": [1]}, "eval": ev}))
        with pytest.raises(RecordError, match=r"bad\.json: its 'eval' is not an evaluation"):
            load_record(str(bad))
    bad.write_text(json.dumps({"format": 2, "metrics": {"a": [1]}, "eval_sampled": {}}))
    with pytest.raises(RecordError, match="'eval_sampled' is not an evaluation"):
        load_record(str(bad))
