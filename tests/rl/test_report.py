"""mvp.rl.report (`mvp report oracle`): the results table and figures of docs/results.md."""

from __future__ import annotations

import dataclasses
import json
import os

import pytest

from mvp.cli import main as cli_main
from mvp.rl import report as oracle_report
from mvp.rl.ppo import PPOConfig


def _run(root, name: str, task: str, evaluated: bool, **config) -> None:
    run = root / name
    run.mkdir(parents=True)
    ppo = dataclasses.asdict(PPOConfig()) | config.pop("ppo", {})
    cfg = {"task": task, "task_version": 0, "task_options": [], "seed": 0, "learning_rate": 0.0}
    cfg = cfg | {"ppo": ppo} | config
    (run / "config.json").write_text(json.dumps(cfg))
    rows = [
        {"iteration": i, "env_steps": 8192 * i, "success_rate": 0.25 * i, "iteration_time": 30.0}
        for i in (1, 2)
    ]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if evaluated:
        (run / "summary.json").write_text("{}")
        result = {"success_rate": 0.5, "success_ci95": [0.43, 0.57], "episodes": 200}
        result["criteria"] = {"held": {"rate": 0.25, "ci95": [0.2, 0.31]}}
        (run / "eval.json").write_text(json.dumps(result))
        sampled = {"success_rate": 0.75, "success_ci95": [0.69, 0.8], "episodes": 200}
        (run / "eval-sampled.json").write_text(json.dumps(sampled))


def test_table_names_every_override_and_records_outlive_their_run_folders(tmp_path, capsys) -> None:
    runs, figs, records = tmp_path / "runs", tmp_path / "figs", tmp_path / "records"
    _run(runs, "FrankaMove-state-s0", "FrankaMove", evaluated=True)
    _run(
        runs,
        "FrankaMove-x-state-s0",
        "FrankaMove",
        evaluated=False,
        learning_rate=1e-3,
        iterations=4000,
        init_from="/somewhere/runs/FrankaMove-state-s0/",
        task_options=["held_reward=true", "arm_target_bound=0.3"],
        ppo={"clip_value_loss": False, "hidden": [64, 64]},
    )
    _run(runs, "FrankaMove-v1-state-s0", "FrankaMove", evaluated=True, task_version=1)
    # A study's run (named with its learning-rate column) is a run too; a BC run is not.
    _run(runs, "FrankaMove-v1-state-lrpreset-s1", "FrankaMove", evaluated=True, task_version=1)
    (runs / "bc-expert-FrankaMove-v1-state-d100-s0").mkdir()
    (runs / "bc-expert-FrankaMove-v1-state-d100-s0" / "metrics.jsonl").write_text("{}\n")
    # The v0 runs (the first two) are reported without the v1 run.
    oracle_report.oracle_report(str(runs), str(figs), str(records), version=0)
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 4
    assert table[2].startswith(
        "| FrankaMove | v0 | 2 | 16,384 | 0.500 | 0.500 (0.43–0.57, n=200); "
    )
    assert (
        "held 0.250 (0.20–0.31); sampled actions 0.750 (0.69–0.80) | 1.0 min "
        "| `mvp train --task FrankaMove --task-version 0 --obs state" in table[2]
    )
    assert table[3].startswith(
        "| FrankaMove held_reward=true arm_target_bound=0.3 lr 0.001 iterations=4000 "
        "from FrankaMove-state-s0 clip_value_loss=False hidden=64,64 "
        "| v0 | 2 (unfinished) |"
    )
    assert table[3].endswith(
        "--task-options held_reward=true arm_target_bound=0.3 --learning-rate 0.001 "
        "--iterations 4000 --init-from runs/FrankaMove-state-s0 "
        "--ppo.no-clip-value-loss --ppo.hidden 64 64` |"
    )
    assert (figs / "oracle_FrankaMove-v0.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(records)) == [
        "FrankaMove-state-s0.json",
        "FrankaMove-v1-state-lrpreset-s1.json",
        "FrankaMove-v1-state-s0.json",
        "FrankaMove-x-state-s0.json",
    ]
    oracle_report.oracle_report(str(runs), str(figs), str(records))  # the benchmark's: v1 alone
    v1_rows = capsys.readouterr().out.splitlines()[2:]
    assert len(v1_rows) == 2
    for row in v1_rows:
        assert row.startswith("| FrankaMove | v1 | 2 |") and "--task-version 1 " in row
    assert (figs / "oracle_FrankaMove-v1.png").exists()

    # The run folders are gone: the records alone give the same table, and the other files of
    # a records folder (docs/runs: `mvp eval --variants` lists) are not taken for records.
    (records / "FrankaMove-state-s0.variants.json").write_text("[]")
    (records / "bc-expert-FrankaMove-v1-state-d100-s0.json").write_text("{}")
    empty = tmp_path / "empty"
    empty.mkdir()
    os.remove(figs / "oracle_FrankaMove-v0.png")
    cli_main(
        ["report", "oracle", str(empty), str(figs), "--records", str(records), "--version", "0"]
    )
    assert capsys.readouterr().out.splitlines() == table
    assert (figs / "oracle_FrankaMove-v0.png").exists()


def test_study_report_ranks_encoders_of_recorded_pixel_runs_over_seeds(tmp_path) -> None:
    from mvp.rl.records import write_record
    from mvp.study.report import bootstrap_interval, markdown, report

    runs, records = tmp_path / "runs", tmp_path / "records"
    records.mkdir()
    for random, rates in ((False, (0.7, 0.8, 0.9)), (True, (0.1, 0.2))):
        for seed, rate in enumerate(rates):
            name = f"FrankaReach-v1-pixels-{random}-s{seed}"
            _run(
                runs,
                name,
                "FrankaReach",
                evaluated=True,
                task_version=1,
                obs="pixels",
                seed=seed,
                encoder="vit_patch8.mae_pixmc_cpu_tiny",
                encoder_random=random,
            )
            result = json.loads((runs / name / "eval.json").read_text()) | {"success_rate": rate}
            (runs / name / "eval.json").write_text(json.dumps(result))
            write_record(str(runs / name), str(records / f"{name}.json"))
    _run(runs, "unevaluated", "FrankaReach", evaluated=False, task_version=1, seed=9)
    write_record(str(runs / "unevaluated"), str(records / "unevaluated.json"))
    data = report(str(records), str(tmp_path / "out"), reps=100)
    rows = {r["encoder"]: r for r in data["table"]}
    assert set(rows) == {"vit_patch8.mae_pixmc_cpu_tiny", "vit_patch8.mae_pixmc_cpu_tiny (random)"}
    mae = rows["vit_patch8.mae_pixmc_cpu_tiny"]
    assert mae["success"] == [0.7, 0.8, 0.9] and abs(mae["mean"] - 0.8) < 1e-9
    assert rows["vit_patch8.mae_pixmc_cpu_tiny (random)"]["seeds"] == [0, 1]
    assert (tmp_path / "out" / "curves.png").read_bytes()[:4] == b"\x89PNG"
    lo, hi = bootstrap_interval([0.7, 0.8, 0.9])
    assert 0.7 - 1e-9 <= lo < 0.8 < hi <= 0.9 + 1e-9
    assert (
        f"| 0.800 ({mae['ci95'][0]:.3f}–{mae['ci95'][1]:.3f}) |"
        in (tmp_path / "out" / "report.md").read_text()
    )
    # One seed: the bootstrap gives back the value itself, not an interval.
    one = dict(mae, seeds=[0], success=[0.7], mean=0.7, ci95=bootstrap_interval([0.7]))
    text = markdown(data | {"table": [one], "aggregates": []})
    assert "| 0.700 (one seed: no interval) |" in text and "(0.700–0.700)" not in text
    # Two seeds of one value: the interval is that value, not one rounded away from the mean.
    two = dict(mae, seeds=[0, 1], success=[0.065, 0.065], mean=0.065, ci95=[0.065, 0.065])
    assert "| 0.065 (0.065–0.065) |" in markdown(data | {"table": [two], "aggregates": []})


def test_run_and_record_names_the_report_reads() -> None:
    runs = [
        "FrankaMove-state-s0",
        "FrankaMove-lead0.3-state-s2",
        "KukaCabinet-v1-state-normvalue-s0",
    ]
    runs += ["KukaCabinet-v1-state-lrpreset-s1"]
    for name in runs:
        assert oracle_report._RUN_NAME.fullmatch(name), name
        assert oracle_report._RECORD_NAME.fullmatch(name + ".json"), name
        assert oracle_report._RECORD_NAME.fullmatch(name + ".partial.json"), name
    others = ["FrankaPick-v1-state-s0.variants.json", "bc-expert-FrankaPick-v1-state-d100-s0.json"]
    others += ["FrankaReach-v1-pixels-maepixmc-s0.json", "Nothing-state-s0.json"]
    for name in others:
        assert not oracle_report._RECORD_NAME.fullmatch(name), name


def test_study_report_splits_rows_by_machine_and_precision(tmp_path) -> None:
    from mvp.machine import machine_info
    from mvp.rl.records import write_record
    from mvp.study.report import report
    from mvp.study.spec import StudyError

    runs, records = tmp_path / "runs", tmp_path / "records"
    records.mkdir()
    here = machine_info()
    native = here | {"cpu": "Test CPU", "cpu_flags": ["avx2", "avx512f", "avx512_bf16"]}
    other = here | {"cpu": "Test CPU", "cpu_flags": ["avx2"]}
    made = [  # (seed, machine, precision, success); the last made before records named it
        (0, native, "bf16", 0.7),
        (1, native, "fp32", 0.4),
        (2, other, "fp32", 0.5),
        (3, None, "fp32", 0.3),
    ]
    for seed, machine, precision, rate in made:
        name = f"FrankaReach-v1-pixels-mae-s{seed}"
        _run(runs, name, "FrankaReach", evaluated=True, task_version=1, obs="pixels", seed=seed)
        summary = {"encoder_precision": precision} | ({"machine": machine} if machine else {})
        (runs / name / "summary.json").write_text(json.dumps(summary))
        result = json.loads((runs / name / "eval.json").read_text()) | {"success_rate": rate}
        (runs / name / "eval.json").write_text(json.dumps(result))
        write_record(str(runs / name), str(records / f"{name}.json"))

    def table(*split_by: str) -> dict[str, list[float]]:
        data = report(str(records), str(tmp_path / "out"), reps=10, split_by=split_by)
        return {r["encoder"]: r["success"] for r in data["table"]}

    assert list(table().values()) == [[0.7, 0.4, 0.5, 0.3]]  # one row without a split
    enc = ""  # (the fake configs name no encoder)
    assert table("precision") == {
        f"{enc} [precision bf16]": [0.7],
        f"{enc} [precision fp32]": [0.4, 0.5, 0.3],
    }
    assert table("cpu", "precision") == {
        f"{enc} [cpu Test CPU (bf16), precision bf16]": [0.7],
        f"{enc} [cpu Test CPU (bf16), precision fp32]": [0.4],
        f"{enc} [cpu Test CPU, precision fp32]": [0.5],
        f"{enc} [cpu unknown, precision fp32]": [0.3],
    }
    commit = here["commit"][:10] if here["commit"] else "unknown"
    assert f"{enc} [commit {commit}" in next(iter(table("commit")))
    with pytest.raises(StudyError, match="cannot split by gpu_colour; choose among: cpu, flags"):
        table("gpu_colour")
    with pytest.raises(StudyError, match="--reps must be at least 1"):
        report(str(records), str(tmp_path / "out"), reps=0)
