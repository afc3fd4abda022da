"""Studies: the study file checked before anything runs, its grid expanded, run locally end to
end with a kill in the middle (the rerun finishes only what is missing), failures retried once,
the slurm executor through submitit's debug executor, and the report on recorded runs."""

from __future__ import annotations

import json
import os
import pathlib
import pickle
import signal
import subprocess
import sys
import time
from typing import Any

import pytest

from mvp.runs.errors import RunFolderError
from mvp.study.execute import (
    SlurmJob,
    attempts,
    prepare,
    run_study,
    state,
    status,
    submit_slurm,
)
from mvp.study.report import report
from mvp.study.spec import StudyError, load_study, parse_study

ENCODER = "vit_patch8.mae_pixmc_cpu_tiny"
REPO = pathlib.Path(__file__).resolve().parents[2]


def tiny(**over: object) -> dict:
    data = {
        "name": "tiny",
        "tasks": ["FrankaReach", "KukaReach"],
        "obs": "pixels",
        "seeds": [0, 1],
        "iterations": 3,
        "image_size": 16,
        "eval_episodes": 1,
        "encoders": {"mae": ENCODER, "random": {"encoder": ENCODER, "random": True}},
        "args": ["--num-envs", "2", "--checkpoint-every", "1", "--no-tensorboard"],
    }
    data.update(over)
    return data


def write(path: pathlib.Path, data: dict) -> str:
    def value(v: object) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return json.dumps(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"seed": [0]}, "unknown key seed; known keys: args, bc, encoders"),
        ({"tasks": ["FrankaFly"]}, "unknown task FrankaFly; registered tasks: FrankaReach"),
        ({"encoders": {"x": "vit_nope.none"}}, "neither a registered encoder"),
        ({"encoders": {}}, "needs an \\[encoders\\] table"),
        ({"seeds": [0, 0]}, "each once"),
        ({"learning_rates": [-1.0]}, "must be positive"),
        ({"iterations": "3"}, "iterations must be int"),
        ({"method": "dagger"}, "one of ppo, bc"),
        ({"task_version": 7}, "task_version 7"),
        ({"task_options": ["pull=maybe"]}, "task_options for"),
        ({"executor": {"kind": "k8s"}}, "one of local, slurm"),
        ({"executor": {"slurm": {"partitions": "gpu"}}}, "unknown key partitions"),
        ({"method": "bc", "bc": {"demos": [100], "collect": 50}}, "bc.collect 50"),
        ({"args": ["--seed", "7"]}, "args: --seed is set per run by the study; use seeds"),
        ({"args": ["--task=KukaReach"]}, "args: --task is set per run by the study; use tasks"),
        ({"tasks": ["KukaReach", "KukaReach"]}, "tasks: KukaReach listed twice"),
        ({"learning_rates": [1e-3, 0.0010000001]}, "two runs would share the folder"),
        ({"override": [{"task": "KukaPick", "args": ["--x"]}]}, "task = 'KukaPick'.* matches no"),
        (
            {"encoders": {"x": {"encoder": ENCODER, "args": ["--iterations", "9"]}}},
            "encoders.x.args: --iterations is set per run.*an encoder entry's iterations",
        ),
    ],
)
def test_bad_study_files_are_refused_with_the_valid_choices(change: dict, message: str) -> None:
    with pytest.raises(StudyError, match=message):
        parse_study(tiny(**change))


def test_grid_names_overrides_and_commands() -> None:
    study = parse_study(
        tiny(learning_rates=[5e-4, 1e-3], override=[{"task": "KukaReach", "args": ["--x"]}])
    )
    runs = study.runs()
    assert len(runs) == 2 * 2 * 2 * 2  # seeds x tasks x encoders x learning rates
    assert runs[0].name == "FrankaReach-v1-pixels-mae-lr0.0005-s0"
    assert [r.seed for r in runs[:8]] == [0] * 8  # seed-major
    kuka = next(r for r in runs if r.task == "KukaReach" and r.encoder_label == "random")
    argv = kuka.train_argv("R")
    assert argv[:6] == ["train", "--task", "KukaReach", "--task-version", "1", "--obs"]
    assert "--encoder-random" in argv and argv[-1] == "--x" and "--image-size" in argv
    assert "--x" not in runs[0].train_argv("R")
    # The executor is not part of the definition.
    local = parse_study(tiny(executor={"kind": "local", "parallel": 2}))
    assert local.definition_hash() == parse_study(tiny()).definition_hash()
    assert parse_study(tiny(seeds=[0])).definition_hash() != local.definition_hash()


def test_an_encoder_entry_can_be_a_recipe_with_its_own_frames_budget_rate_and_flags() -> None:
    recipes = {
        "base": ENCODER,
        "long": {"encoder": ENCODER, "iterations": 9},
        "big": {"encoder": ENCODER, "image_size": 32},
        "slow": {"encoder": ENCODER, "learning_rate": 5e-4},
        "asym": {"encoder": ENCODER, "args": ["--ppo.critic-obs", "state"]},
    }
    study = parse_study(tiny(tasks=["FrankaReach"], seeds=[0], encoders=recipes))
    runs = {r.encoder_label: r for r in study.runs()}
    assert len(study.runs()) == 5  # one rate each: the entry's own, or the study's preset
    assert runs["slow"].name == "FrankaReach-v1-pixels-slow-lr0.0005-s0"
    assert runs["base"].name == "FrankaReach-v1-pixels-base-lrpreset-s0"

    def flag(run, name: str) -> str:
        argv = run.train_argv("R")
        return argv[argv.index(name) + 1]

    assert flag(runs["long"], "--iterations") == "9" and flag(runs["base"], "--iterations") == "3"
    assert flag(runs["big"], "--image-size") == "32" and flag(runs["base"], "--image-size") == "16"
    assert runs["asym"].train_argv("R")[-2:] == ["--ppo.critic-obs", "state"]
    # Study files without these keys keep their definition (and their study folders).
    plain = parse_study(tiny()).definition()
    assert set(plain["encoders"][0]) == {"label", "encoder", "random", "path"}
    with pytest.raises(StudyError, match="encoders.x.iterations must be positive"):
        parse_study(tiny(encoders={"x": {"encoder": ENCODER, "iterations": -1}}))
    with pytest.raises(StudyError, match="encoders.x.args must be a list"):
        parse_study(tiny(encoders={"x": {"encoder": ENCODER, "args": "--y"}}))


def test_another_definition_is_not_run_into_a_study_folder(tmp_path) -> None:
    runs = prepare(parse_study(tiny()), str(tmp_path))
    prepare(parse_study(tiny(executor={"kind": "slurm"})), str(tmp_path))  # same runs
    (tmp_path / "runs" / runs[0].name).mkdir(parents=True)
    (tmp_path / "runs" / runs[0].name / "checkpoint.pt").write_bytes(b"learned")
    with pytest.raises(
        StudyError,
        match=f"definition of study 'tiny' \\(changed: seeds; it holds runs/{runs[0].name}/",
    ):
        prepare(parse_study(tiny(seeds=[0, 1, 2])), str(tmp_path))
    assert (tmp_path / "runs" / runs[0].name / "checkpoint.pt").read_bytes() == b"learned"


def test_a_definition_that_learned_nothing_gives_its_folder_to_the_fixed_one(
    tmp_path, capsys
) -> None:
    # A study whose args were wrong: every run failed before its first checkpoint, leaving
    # logs, attempts and run folders without checkpoints. The fixed file runs in the same
    # folder; what the failed definition left is kept aside.
    runs = prepare(parse_study(tiny(args=["--num-envs", "0"])), str(tmp_path))
    for sub, content in (("logs", "log"), ("attempts", "[]")):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / f"{runs[0].name}.{sub}").write_text(content)
    (tmp_path / "runs" / runs[0].name).mkdir(parents=True)
    (tmp_path / "runs" / runs[0].name / "train.log").write_text("failed")
    fixed = parse_study(tiny(args=["--num-envs", "4"]))
    # not while a run of the old definition is being written, nor with SLURM jobs of it
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from mvp.runs.lock import FolderLock; "
         "held = FolderLock(sys.argv[1], 'mvp train'); print('held', flush=True); time.sleep(60)",
         str(tmp_path / "runs" / runs[0].name)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunFolderError, match="is being written by .*mvp train"):
            prepare(fixed, str(tmp_path))
    finally:
        holder.kill()
        holder.wait()
    (tmp_path / "slurm").mkdir()
    with pytest.raises(StudyError, match="and SLURM jobs of it \\(slurm/\\): cancel them"):
        prepare(fixed, str(tmp_path))
    (tmp_path / "slurm").rmdir()
    assert (tmp_path / "manifest.json").exists() and (tmp_path / "logs").exists()
    assert [r.name for r in prepare(fixed, str(tmp_path))] == [r.name for r in runs]
    assert "changed: args" in capsys.readouterr().err
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["definition_hash"] == fixed.definition_hash()
    assert not (tmp_path / "runs").exists() and not (tmp_path / "logs").exists()
    (aside,) = (tmp_path / "superseded").iterdir()
    old = json.loads((aside / "manifest.json").read_text())
    assert old["definition"]["args"] == ["--num-envs", "0"]
    assert (aside / "runs" / runs[0].name / "train.log").read_text() == "failed"
    assert (aside / "logs" / f"{runs[0].name}.logs").read_text() == "log"
    prepare(fixed, str(tmp_path))  # the same definition again: nothing moves
    assert len(list((tmp_path / "superseded").iterdir())) == 1
    # Demonstrations count as learned (a BC study's collection): refused.
    (tmp_path / "demos" / "FrankaReach-v1").mkdir(parents=True)
    (tmp_path / "demos" / "FrankaReach-v1" / "episodes.npz").write_bytes(b"x")
    with pytest.raises(StudyError, match="it holds demos/FrankaReach-v1/episodes.npz"):
        prepare(parse_study(tiny()), str(tmp_path))


@pytest.mark.slow
def test_local_study_killed_then_rerun_finishes_only_what_is_missing(tmp_path) -> None:
    path = write(
        tmp_path / "tiny.toml",
        tiny(iterations=4, tasks=["FrankaReach"], executor={"parallel": 2}),
    )
    out = tmp_path / "study"
    proc = subprocess.Popen(
        [sys.executable, "-m", "mvp.cli", "study", "run", path, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    runs = out / "runs"
    killed = None
    deadline = time.time() + 600
    while time.time() < deadline and killed is None:
        done = [p for p in runs.glob("*") if (p / "eval.json").exists()] if runs.exists() else []
        going = (
            [
                p
                for p in runs.glob("*")
                if (p / "checkpoint.pt").exists() and not (p / "summary.json").exists()
            ]
            if runs.exists()
            else []
        )
        if done and going:
            os.killpg(proc.pid, signal.SIGKILL)  # the study and its run, mid-training
            killed = going[0]
        time.sleep(0.05)
    proc.wait()
    assert killed is not None, "the study never had a finished run beside a started one"
    finished_before = {p.name: (p / "summary.json").stat().st_mtime_ns for p in done}
    study = load_study(path)
    states = run_study(study, str(out), parallel=2)
    assert set(states.values()) == {"finished"} and len(states) == 4
    for name, mtime in finished_before.items():  # not run again
        assert (runs / name / "summary.json").stat().st_mtime_ns == mtime
    rows = [json.loads(x) for x in (killed / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]  # resumed, not restarted
    assert all(r["state"] == "finished" for r in status(str(out)))
    data = report(str(out), str(tmp_path / "report"), reps=50)
    assert {(r["task"], r["encoder"]) for r in data["table"]} == {
        ("FrankaReach", e) for e in ("mae", "random")
    }
    assert {a["encoder"] for a in data["aggregates"]} == {"mae", "random"}
    assert all(a["runs"] == 2 and a["tasks"] == 1 for a in data["aggregates"])
    assert (tmp_path / "report" / "curves.png").stat().st_size > 0
    assert (tmp_path / "report" / "profiles.png").stat().st_size > 0


def test_a_failing_run_is_retried_once_then_marked_failed(tmp_path) -> None:
    study = parse_study(
        tiny(
            obs="state",
            encoders={},
            tasks=["FrankaReach"],
            seeds=[0],
            args=["--ppo.clip-coef", "-1"],
        )
    )
    states = run_study(study, str(tmp_path))
    name = study.runs()[0].name
    assert states == {name: "failed"}
    tries = attempts(str(tmp_path), name)
    assert len(tries) == 2 and all(t["exit_status"] > 0 for t in tries)
    assert "clip-coef" in tries[-1]["log_tail"]
    assert run_study(study, str(tmp_path)) == {name: "failed"}  # not tried a third time
    assert len(attempts(str(tmp_path), name)) == 2
    # The command says so by its exit status.
    from mvp.cli import main

    failing = tiny(obs="state", encoders={}, tasks=["FrankaReach"], seeds=[0])
    path = write(tmp_path / "fail.toml", failing | {"args": ["--ppo.clip-coef", "-1"]})
    with pytest.raises(SystemExit) as exit_:
        main(["study", "run", path, "--out", str(tmp_path)])
    assert exit_.value.code == 1


def test_a_crashed_run_is_retried_and_a_stopped_one_is_not(tmp_path, monkeypatch) -> None:
    from mvp.study import execute

    study = parse_study(
        tiny(obs="state", encoders={}, tasks=["FrankaReach"], seeds=[0], iterations=1)
    )
    name = study.runs()[0].name
    real, codes = execute._mvp, []

    def segfault_once(jobs):  # the first process dies in native code, as a GL fault does
        codes.append(-signal.SIGSEGV if not codes else real(jobs))
        return codes[-1]

    monkeypatch.setattr(execute, "_mvp", segfault_once)
    assert run_study(study, str(tmp_path / "crash")) == {name: "finished"}
    assert codes == [-signal.SIGSEGV, 0]
    (crash,) = attempts(str(tmp_path / "crash"), name)
    assert crash["signal"] == "SIGSEGV" and crash["exit_status"] == -signal.SIGSEGV

    monkeypatch.setattr(execute, "_mvp", lambda jobs: -signal.SIGTERM)  # stopped from outside
    assert run_study(study, str(tmp_path / "stop")) == {name: "pending"}
    assert attempts(str(tmp_path / "stop"), name) == []


def test_slurm_executor_through_submitits_debug_executor(tmp_path) -> None:
    study = parse_study(
        tiny(
            obs="state",
            encoders={},
            tasks=["FrankaReach"],
            seeds=[0, 1],
            iterations=1,
            executor={"kind": "slurm", "slurm": {"partition": "gpu", "time_min": 30}},
        )
    )
    runs = prepare(study, str(tmp_path))
    job = SlurmJob(str(tmp_path), runs[0])
    again = pickle.loads(pickle.dumps(job))  # submitit pickles the job
    assert again.run == runs[0]
    requeued = job.checkpoint()  # what submitit calls on preemption or time-out
    assert requeued.function.run == runs[0]
    jobs = submit_slurm(study, str(tmp_path), runs, cluster="debug")
    assert [j.result() for j in jobs] == ["finished", "finished"]
    assert all(state(str(tmp_path), r.name) == "finished" for r in runs)


def test_report_on_the_recorded_runs(tmp_path) -> None:
    records = REPO / "docs" / "runs"
    data = report(str(records), str(tmp_path), reps=50)
    rows = {(r["task"], r["encoder"]): r for r in data["table"]}
    seeds = sorted(records.glob("FrankaReach-v1-state-s[0-9].json"))  # one record per seed
    reach = [json.loads(p.read_text())["eval"]["success_rate"] for p in seeds]
    assert seeds and sorted(rows[("FrankaReach", "state")]["success"]) == sorted(reach)
    assert any(a["encoder"] == "state" for a in data["aggregates"])
    assert all(r["version"] == 1 for r in data["runs"])
    assert "| FrankaReach | state |" in (tmp_path / "report.md").read_text()


def test_report_splits_success_by_whether_the_goal_began_in_view(tmp_path) -> None:
    record = json.loads((REPO / "docs/runs/FrankaReach-v1-pixels32-maepixmc32-s0.json").read_text())
    records = tmp_path / "records"
    records.mkdir()
    for seed, (k_in, n_in, k_out, n_out) in enumerate([(61, 180, 0, 20), (90, 150, 10, 50)]):
        record["config"]["seed"] = seed
        record["eval"]["in_view_at_reset"] = {
            "goal": {
                "share": n_in / (n_in + n_out),
                "in_view": {"episodes": n_in, "success_rate": k_in / n_in, "ci95": [0, 1]},
                "out_of_view": {"episodes": n_out, "success_rate": k_out / n_out, "ci95": [0, 1]},
            }
        }
        (records / f"s{seed}.json").write_text(json.dumps(record))
    data = report(str(records), str(tmp_path / "report"), reps=50)
    (row,) = data["table"]
    split = row["by_view"]["goal"]
    assert split["share"] == pytest.approx((0.9 + 0.75) / 2)
    assert split["in_view"] == {
        "episodes": 330,
        "success_rate": pytest.approx((61 / 180 + 0.6) / 2),
    }
    assert split["out_of_view"] == {"episodes": 70, "success_rate": pytest.approx(0.1)}
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| goal | 0.825 | 0.469 (330) | 0.100 (70) |" in md
    for seed in (0, 1):  # every goal in view: no out-of-view success to average
        record["config"]["seed"] = seed
        goal = record["eval"]["in_view_at_reset"]["goal"]
        goal["share"], goal["in_view"]["episodes"] = 1.0, 200
        goal["out_of_view"] = {"episodes": 0, "success_rate": None, "ci95": [0, 1]}
        (records / f"s{seed}.json").write_text(json.dumps(record))
    report(str(records), str(tmp_path / "r1"), reps=50)
    assert "| goal | 1.000 | 0.600 (400) | – (0) |" in (tmp_path / "r1" / "report.md").read_text()
    record["eval"].pop("in_view_at_reset")  # a run evaluated without the split: no split row
    (records / "s1.json").write_text(json.dumps(record))
    assert report(str(records), str(tmp_path / "r2"), reps=50)["table"][0]["by_view"] == {}


def test_the_projects_study_files_parse_and_their_flags_too(tmp_path) -> None:
    from mvp.cli.study import check_flags

    for path in sorted((REPO / "studies").glob("*.toml")):
        try:
            study = load_study(str(path))
        except StudyError as err:  # an encoder file or expert run a documented command makes
            assert "nor a file here" in str(err) or "not a run folder" in str(err), (path, err)
            continue
        assert study.runs(), path
        check_flags(study, str(tmp_path / study.name))


def test_study_file_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(StudyError, match="no study file"):
        load_study(str(tmp_path / "none.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(StudyError, match="not valid TOML"):
        load_study(str(bad))


def test_bc_study_runs_in_one_process_collects_once_retries_a_crash_and_reports(
    tmp_path, monkeypatch
) -> None:
    from mvp.study import execute

    study = parse_study(
        tiny(
            method="bc",
            tasks=["FrankaReach"],
            seeds=[0],
            iterations=0,
            args=[],
            encoders={"mae": ENCODER, "state": "state"},
            bc={"demos": [2], "collect": 3, "steps": 5, "val_episodes": 1},
        )
    )
    names = ["FrankaReach-v1-pixels-mae-d2-lrpreset-s0", "FrankaReach-v1-state-d2-lrpreset-s0"]
    real, calls = execute._mvp, []

    def crash_after_the_first_run(jobs):  # the first process dies (SIGSEGV) after one run
        calls.append([os.path.basename(log) for log, _ in jobs])
        if len(calls) == 1:
            assert real(jobs[:1]) == 0
            return -signal.SIGSEGV
        return real(jobs)

    monkeypatch.setattr(execute, "_mvp", crash_after_the_first_run)
    states = run_study(study, str(tmp_path))
    assert states == {n: "finished" for n in names}
    # Both runs in one process; the crash is the attempt of the run it left unfinished, whose
    # retry, in the next process, is all that runs again.
    assert calls == [[f"{n}.log" for n in names], [f"{names[1]}.log"]]
    assert attempts(str(tmp_path), names[0]) == []
    (crash,) = attempts(str(tmp_path), names[1])
    assert crash["signal"] == "SIGSEGV"
    demos = tmp_path / "demos" / "FrankaReach-v1"
    assert sorted(p.name for p in demos.glob("demos-*.hdf5")) == ["demos-00000.hdf5"]
    # Each run's log holds its own commands only; the demos were collected once.
    logs = {n: (tmp_path / "logs" / f"{n}.log").read_text() for n in names}
    for n, log in logs.items():
        other = names[1 - names.index(n)]
        assert f"--run-dir {tmp_path / 'runs' / n}" in log and other not in log
    assert sum(log.count("$ mvp demos collect") for log in logs.values()) == 1
    summary = json.loads((tmp_path / "runs" / names[1] / "summary.json").read_text())
    assert summary["obs"] == "state" and summary["train_episodes"] == 2
    data = report(str(tmp_path), str(tmp_path / "report"), reps=50)
    assert {(r["encoder"], r["demos"]) for r in data["table"]} == {("mae", 2), ("state", 2)}
    from mvp.study.report import write_study_records

    with pytest.raises(StudyError, match="is a bc study: run records are written for PPO runs"):
        write_study_records(str(tmp_path), str(tmp_path / "records"))


def test_bc_experts_demonstrate_their_tasks_and_are_checked(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "pick").mkdir(parents=True)
    (tmp_path / "runs" / "pick" / "checkpoint.pt").write_bytes(b"")
    bc = {"demos": [2], "collect": 3, "val_episodes": 1, "experts": {"FrankaPick": "runs/pick"}}
    base = dict(method="bc", tasks=["FrankaReach", "FrankaPick"], seeds=[0], iterations=0)
    study = parse_study(tiny(**base, bc=bc))
    by_task = {r.task: r.demos_argv("D") for r in study.runs()}
    assert by_task["FrankaPick"][-2:] == ["--expert", str(tmp_path / "runs" / "pick")]
    assert "--expert" not in by_task["FrankaReach"]  # the scripted solver
    with pytest.raises(StudyError, match="bc.experts.KukaReach: not one of the study's tasks"):
        parse_study(tiny(**base, bc={**bc, "experts": {"KukaReach": "runs/pick"}}))
    with pytest.raises(StudyError, match="not a run folder with a checkpoint.pt.*mvp train"):
        parse_study(tiny(**base, bc={**bc, "experts": {"FrankaPick": "runs/none"}}))


def test_slurm_settings_from_the_command_line_override_the_study_file(tmp_path, monkeypatch):
    from mvp.cli import main
    from mvp.study import execute

    path = write(
        tmp_path / "s.toml", tiny(obs="state", encoders={}, tasks=["FrankaReach"], seeds=[0])
    )
    seen = {}

    def fake_submit(study, study_dir, runs, cluster=None):
        seen["slurm"], seen["runs"] = study.executor.slurm, [r.name for r in runs]
        return []

    monkeypatch.setattr(execute, "submit_slurm", fake_submit)
    main(
        [
            "study",
            "run",
            path,
            "--out",
            str(tmp_path / "out"),
            "--executor",
            "slurm",
            "--partition",
            "a100",
            "--time-min",
            "90",
            "--account",
            "lab",
            "--gpus",
            "2",
        ]
    )
    s = seen["slurm"]
    assert (s.partition, s.time_min, s.account, s.gpus) == ("a100", 90, "lab", 2)
    assert seen["runs"] == ["FrankaReach-v1-state-lrpreset-s0"]
    ex = execute.slurm_executor(parse_study(tiny()), str(tmp_path), cluster="debug")
    assert ex.cluster == "debug"


def test_only_runs_the_selected_runs_and_their_records_report_together(tmp_path) -> None:
    import shutil

    from mvp.study.report import write_study_records

    definition = tiny(obs="state", encoders={}, tasks=["FrankaReach"], seeds=[0, 1], iterations=1)
    study = parse_study(definition)
    s0, s1 = (r.name for r in study.runs())
    with pytest.raises(StudyError, match=f"--only Kuka\\* matches none of the study's runs: {s0}"):
        run_study(study, str(tmp_path / "study"), only=["Kuka*"])
    states = run_study(study, str(tmp_path / "study"), only=["*-s1"])
    assert states == {s0: "pending", s1: "finished"}
    records = tmp_path / "records"
    paths = write_study_records(str(tmp_path / "study"), str(records))
    assert [os.path.basename(p) for p in paths] == [f"{s1}.json"]
    data = report(str(records), str(tmp_path / "report"), reps=50)
    assert [r["seed"] for r in data["runs"]] == [1]
    # another study's run in the same records folder: in the folder's report, not the study's
    shutil.copy(REPO / "docs" / "runs" / "FrankaReach-v1-state-s0.json", records / "other.json")
    assert len(report(str(records), str(tmp_path / "r1"), reps=50)["runs"]) == 2
    study_file = write(tmp_path / "tiny.toml", definition)
    for source in (study_file, str(tmp_path / "study")):
        data = report(source, str(tmp_path / "r2"), reps=50, records=str(records))
        assert [(r["seed"], r["source"]) for r in data["runs"]] == [
            (1, str(records / f"{s1}.json"))
        ]
    with pytest.raises(StudyError, match=r"is a study file: .*\(--records DIR\)"):
        report(study_file, str(tmp_path / "r3"), reps=50)
    from mvp.cli.study import StudyReportConfig, main_report

    main_report(
        StudyReportConfig(study_file, out=str(tmp_path / "r4"), reps=50, records=str(records))
    )
    assert json.loads((tmp_path / "r4" / "report.json").read_text())["table"][0]["seeds"] == [1]


def test_records_carry_a_study_across_machines(tmp_path) -> None:
    """--records: a run finished on one machine writes its record; on another machine (its
    run folder gone) the record stands for it; a record of another run under its name, or a
    BC study, is refused."""
    study = parse_study(
        tiny(obs="state", encoders={}, tasks=["FrankaReach"], seeds=[0, 1], iterations=1)
    )
    s0, s1 = (r.name for r in study.runs())
    records = tmp_path / "records"
    run_study(study, str(tmp_path / "here"), only=["*-s0"])  # before --records
    states = run_study(study, str(tmp_path / "here"), only=["*-s1"], records=str(records))
    assert states == {s0: "finished", s1: "finished"}
    assert sorted(p.name for p in records.iterdir()) == [f"{s0}.json", f"{s1}.json"]
    (records / f"{s0}.json").unlink()
    record = json.loads((records / f"{s1}.json").read_text())
    assert record["config"]["seed"] == 1 and record["eval"]["episodes"] == 1
    (records / f"{s0}.partial.json").write_text("{}")  # a partial record is not a finished one
    states = run_study(study, str(tmp_path / "there"), only=["*-s1"], records=str(records))
    assert states == {s0: "pending", s1: "recorded"}
    assert not (tmp_path / "there" / "runs" / s1).exists()  # not run again
    shown = {r["run"]: r["state"] for r in status(str(tmp_path / "there"), records=str(records))}
    assert shown == {s0: "pending", s1: "recorded"}
    record["config"]["seed"] = 7
    (records / f"{s1}.json").write_text(json.dumps(record))
    with pytest.raises(StudyError, match=f"{s1}.json is the record of another run .*seed 7, the"):
        run_study(study, str(tmp_path / "there"), only=["*-s1"], records=str(records))
    bc_definition = tiny(
        method="bc",
        tasks=["FrankaReach"],
        iterations=0,
        args=[],
        bc={"demos": [2], "collect": 3, "val_episodes": 1},
    )
    bc = parse_study(bc_definition)
    with pytest.raises(StudyError, match="--records is for PPO studies"):
        run_study(bc, str(tmp_path / "bc"), records=str(records))
    bc_file = write(tmp_path / "bc.toml", bc_definition)
    with pytest.raises(StudyError, match="--records is for PPO studies; .*bc.toml is a bc study"):
        report(bc_file, str(tmp_path / "bc-report"), records=str(records))


def run_config(run: Any) -> Any:
    """The TrainConfig a study's run trains with (made elsewhere: a folder of another machine)."""
    import tyro

    from mvp.rl.config import TrainConfig

    return tyro.cli(TrainConfig, args=run.train_argv("/elsewhere/" + run.name)[1:])


def write_run_record(folder: pathlib.Path, run: Any, cfg: Any, evaluated: bool = True) -> None:
    """A one-iteration record of `run` made with `cfg`, as <run name>.json in `folder`, without
    training it."""
    import dataclasses

    from mvp.rl.records import RECORD_FORMAT

    data = {
        "format": RECORD_FORMAT,
        "config": dataclasses.asdict(cfg),
        "eval": {"success_rate": 0.5, "success_ci95": [0.4, 0.6]} if evaluated else None,
        "metrics": {"iteration": [1], "env_steps": [64], "success_rate": [0.0]},
    }
    (folder / f"{run.name}.json").write_text(json.dumps(data))


def test_a_pixel_runs_record_stands_for_it_only_with_the_studys_settings(tmp_path) -> None:
    import dataclasses

    from mvp.study.execute import recorded

    study = parse_study(tiny(learning_rates=[5e-4], task_options=[]))
    run = next(r for r in study.runs() if r.encoder and r.encoder.random)
    made = run_config(run)

    def record(cfg: Any, evaluated: bool = True) -> bool:
        write_run_record(tmp_path, run, cfg, evaluated)
        return recorded(str(tmp_path), run.name, run.train_argv(""))

    assert record(dataclasses.replace(made, device="cuda", rollout_threads=0, renderer="batch"))
    assert not record(made, evaluated=False)
    for change, message in (
        ({"encoder_random": False}, "encoder_random False, the study's True"),
        ({"learning_rate": 1e-3}, "learning_rate 0.001, the study's 0.0005"),
        ({"image_size": 32}, "image_size 32, the study's 16"),
        ({"ppo": dataclasses.replace(made.ppo, clip_coef=0.2)}, "ppo.clip_coef 0.2"),
    ):
        with pytest.raises(StudyError, match=message):
            record(dataclasses.replace(made, **change))


def test_a_studys_report_from_records_labels_runs_as_the_study_does(tmp_path) -> None:
    """Reported from its runs' records, a study's encoders keep the study's labels (`mae`,
    `random`), as in the report of its folder, not the encoder names in the records."""
    definition = tiny(tasks=["FrankaReach"], seeds=[0])
    records = tmp_path / "records"
    records.mkdir()
    for run in parse_study(definition).runs():
        write_run_record(records, run, run_config(run))
    assert {r["encoder"] for r in report(str(records), str(tmp_path / "r0"), reps=50)["runs"]} == {
        ENCODER,
        f"{ENCODER} (random)",
    }
    study_file = write(tmp_path / "tiny.toml", definition)
    data = report(study_file, str(tmp_path / "r1"), reps=50, records=str(records))
    assert sorted(r["encoder"] for r in data["runs"]) == ["mae", "random"]


def test_a_studys_records_table_names_records_made_before_it(tmp_path) -> None:
    """`[records]`: a run's record under the name it was run with stands for the study's run
    (checked as any record is), in the report, in `mvp study run` and its status."""
    from mvp.study.execute import status

    definition = tiny(tasks=["FrankaReach"], seeds=[0])
    runs = parse_study(definition).runs()
    records = tmp_path / "records"
    records.mkdir()
    write_run_record(records, runs[0], run_config(runs[0]))
    (records / f"{runs[0].name}.json").rename(records / "by-hand-s0.json")
    mapped = definition | {"records": {runs[0].name: "by-hand-s0"}}
    with pytest.raises(StudyError, match="holds no evaluated runs"):  # not under its name
        report(
            write(tmp_path / "a.toml", definition),
            str(tmp_path / "r0"),
            reps=50,
            records=str(records),
        )
    study_file = write(tmp_path / "b.toml", mapped)
    data = report(study_file, str(tmp_path / "r1"), reps=50, records=str(records))
    assert [(r["encoder"], r["source"]) for r in data["runs"]] == [
        ("mae", str(records / "by-hand-s0.json"))
    ]
    study = parse_study(mapped)
    assert study.runs()[0].record_name == "by-hand-s0"
    states = run_study(study, str(tmp_path / "study"), only=[runs[0].name], records=str(records))
    assert states[runs[0].name] == "recorded"
    assert status(str(tmp_path / "study"), str(records))[0]["state"] == "recorded"
    # the record of another run under the mapped name is refused, as under the run's own
    write_run_record(records, runs[1], run_config(runs[1]))
    (records / f"{runs[1].name}.json").replace(records / "by-hand-s0.json")
    with pytest.raises(StudyError, match="by-hand-s0.json is the record of another run"):
        report(study_file, str(tmp_path / "r2"), reps=50, records=str(records))
    # the record names are not part of what the runs are: the study folder stays the study's
    prepare(parse_study(definition), str(tmp_path / "folder"))
    prepare(parse_study(mapped), str(tmp_path / "folder"))
    manifest = json.loads((tmp_path / "folder" / "manifest.json").read_text())
    assert manifest["runs"][0]["record"] == "by-hand-s0"
    with pytest.raises(StudyError, match="is already the record of"):
        parse_study(definition | {"records": {runs[0].name: runs[1].name}})
    with pytest.raises(StudyError, match="is already the record of"):
        parse_study(definition | {"records": {runs[0].name: "x", runs[1].name: "x"}})
    with pytest.raises(StudyError, match="records: nosuch-run is no run of the study; its runs"):
        parse_study(definition | {"records": {"nosuch-run": "x"}})
    with pytest.raises(StudyError, match="records.* must be"):
        parse_study(definition | {"records": {runs[0].name: 3}})


def test_a_hand_edited_record_stops_the_studys_report_naming_its_file(tmp_path) -> None:
    """A record whose evaluation lacks what a report reads is refused with its file's name
    and what to do, not read as a run without a result or failed with a KeyError."""
    from mvp.rl.records import RecordError

    definition = tiny(tasks=["FrankaReach"], seeds=[0])
    records = tmp_path / "records"
    records.mkdir()
    runs = parse_study(definition).runs()
    for run in runs:
        write_run_record(records, run, run_config(run))
    edited = records / f"{runs[0].name}.json"
    data = json.loads(edited.read_text())
    data["eval"] = {"mean_return": 12.0}
    edited.write_text(json.dumps(data))
    study_file = write(tmp_path / "tiny.toml", definition)
    with pytest.raises(RecordError, match=f"{edited.name}: its 'eval' is not an evaluation"):
        report(study_file, str(tmp_path / "r"), reps=50, records=str(records))


def test_a_corrupt_study_manifest_is_named(tmp_path) -> None:
    from mvp.study.execute import load_manifest

    (tmp_path / "manifest.json").write_text('{"runs": [{"name": "cut sho')
    with pytest.raises(StudyError, match=r"manifest.json is not a readable study manifest"):
        load_manifest(str(tmp_path))


def test_every_runs_flags_are_checked_before_the_first_run_starts(tmp_path, capsys) -> None:
    from mvp.cli import main as cli_main

    out = tmp_path / "study"
    args = ["--num-envs", "2", "--bogus-flag", "3"]
    bad = write(tmp_path / "bad.toml", tiny(args=args))
    with pytest.raises(SystemExit) as stop:
        cli_main(["study", "run", bad, "--out", str(out)])
    assert stop.value.code == 1
    err = capsys.readouterr().err
    assert "Unrecognized options: --bogus-flag" in err and "nothing was run" in err
    assert "(8 of 8 runs: FrankaReach-" in err
    assert not out.exists()  # nothing written: the fixed file runs into this folder
    typo = write(tmp_path / "typo.toml", tiny(args=["--num-envs", "two"]))
    with pytest.raises(SystemExit):
        cli_main(["study", "run", typo, "--out", str(out)])
    assert "Error parsing --num-envs" in capsys.readouterr().err and not out.exists()
