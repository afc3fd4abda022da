"""The run layer shared by PPO and MAE runs: the metrics log and its resume, the run folder's
files, the device choice, checkpoint kinds."""

from __future__ import annotations

import dataclasses
import json
import os
import re

import pytest
import torch

from mvp.runs import (
    CheckpointError,
    MetricsLog,
    RunFolderError,
    choose_device,
    default_run_dir,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
    torch_threads,
    write_json,
)


def _jsonl(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_metrics_log_writes_jsonl_csv_and_tensorboard(tmp_path) -> None:
    log = MetricsLog(str(tmp_path), "iteration", "env_steps", tensorboard=True)
    log.log({"iteration": 1, "env_steps": 10, "loss": 0.5})
    log.log({"iteration": 2, "env_steps": 20, "loss": 0.25, "extra": 1.0})  # jsonl keeps it
    log.close()
    assert _jsonl(tmp_path / "metrics.jsonl")[1] == {
        "iteration": 2,
        "env_steps": 20,
        "loss": 0.25,
        "extra": 1.0,
    }
    lines = (tmp_path / "metrics.csv").read_text().splitlines()
    assert lines == ["iteration,env_steps,loss", "1,10,0.5", "2,20,0.25"]
    assert list((tmp_path / "tb").iterdir())


def test_a_resumed_log_drops_what_the_killed_run_logged_after_its_checkpoint(tmp_path) -> None:
    log = MetricsLog(str(tmp_path), "step", "step", tensorboard=False)
    for step in (1, 2, 3, 4):
        log.log({"step": step, "loss": float(step)})
    log.close()
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"step": 5, "lo')  # killed mid-write
    log = MetricsLog(str(tmp_path), "step", "step", tensorboard=False, resume_from=(2, 2))
    log.log({"step": 3, "loss": 30.0})
    log.close()
    assert [(r["step"], r["loss"]) for r in _jsonl(tmp_path / "metrics.jsonl")] == [
        (1, 1.0),
        (2, 2.0),
        (3, 30.0),
    ]
    assert (tmp_path / "metrics.csv").read_text().splitlines() == [
        "step,loss",
        "1,1.0",
        "2,2.0",
        "3,30.0",
    ]


def test_run_folder_files_and_device(tmp_path) -> None:
    assert re.fullmatch(r"runs/mae-cpu_tiny-\d{8}-\d{6}", default_run_dir("mae-cpu_tiny"))
    write_json(str(tmp_path / "new"), "summary.json", {"a": 1})  # makes the folder
    assert json.loads((tmp_path / "new" / "summary.json").read_text()) == {"a": 1}
    assert not [p for p in os.listdir(tmp_path / "new") if p != "summary.json"]  # no temp left
    dist, device = choose_device("cpu")
    assert dist.world_size == 1 and dist.is_main and device == torch.device("cpu")
    if not torch.cuda.is_available():
        assert choose_device("auto")[1] == torch.device("cpu")
    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_checkpoint_kinds_are_checked(tmp_path) -> None:
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, {"model": {}, "step": 3}, "mae")
    with pytest.raises(
        CheckpointError, match=r"from MAE pre-training \(mvp pretrain\), not from a PPO"
    ):
        load_checkpoint(path, "ppo")
    assert read_checkpoint(str(tmp_path), "mae")["step"] == 3
    # A checkpoint that names no kind (an older format) is refused, saying what to do.
    torch.save({"model": {}, "task": "FrankaReach"}, path)
    with pytest.raises(CheckpointError, match="names no kind of run.*train the run afresh"):
        load_checkpoint(path, "ppo")
    torch.save({"weights": 1}, path)
    with pytest.raises(CheckpointError, match="not an mvp training checkpoint"):
        load_checkpoint(path, "ppo")
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        read_checkpoint(str(tmp_path / "missing"), "ppo")
    with pytest.raises(ValueError, match="unknown checkpoint kind"):
        save_checkpoint(path, {"model": {}}, "dqn")


def test_a_new_run_never_overwrites_a_run_folder_and_a_resume_changes_only_what_it_may(
    tmp_path,
) -> None:
    from mvp.rl.config import TrainConfig
    from mvp.rl.ppo import PPOConfig
    from mvp.rl.runner import Runner, train

    run = str(tmp_path / "run")
    ppo = PPOConfig(num_steps=8, epochs=1, num_minibatches=2)
    small = dict(task="FrankaReach", num_envs=4, progress=False, tensorboard=False, ppo=ppo)
    train(TrainConfig(run_dir=run, iterations=2, **small))
    before = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    with pytest.raises(RunFolderError, match=r"already holds a run .*--resume"):
        Runner(TrainConfig(run_dir=run, iterations=2, **small))
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == before
    summary = (tmp_path / "run" / "summary.json").read_text()
    with pytest.raises(RunFolderError, match=r"iteration 2 of 2: finished already.*--iterations"):
        Runner(TrainConfig(resume=run, progress=False))
    assert (tmp_path / "run" / "summary.json").read_text() == summary  # not rewritten
    for flags, named in (
        (dict(num_envs=8), "--num-envs"),
        (dict(ppo=PPOConfig(clip_coef=0.2)), "--ppo.clip-coef"),
        (dict(num_envs=8, learning_rate=3e-4), "--num-envs, --learning-rate"),
    ):
        with pytest.raises(RunFolderError, match=f"{named} cannot change on resume"):
            Runner(TrainConfig(resume=run, iterations=4, **flags))
    runner = Runner(TrainConfig(resume=run, iterations=3, progress=False))  # a larger budget
    try:
        assert runner.iteration == 2 and runner.cfg.total_iterations == 3
        own = dataclasses.replace(ppo, normalize_value=False)  # FrankaReach's preset, resolved
        assert runner.cfg.num_envs == 4 and runner.cfg.ppo == own  # the run's own settings
        runner.train()
    finally:
        runner.close()
    rows = _jsonl(tmp_path / "run" / "metrics.jsonl")
    assert [r["iteration"] for r in rows] == [1, 2, 3]


def test_eval_refuses_a_folder_it_cannot_write_before_it_runs_episodes(tmp_path) -> None:
    from mvp.rl.config import TrainConfig
    from mvp.rl.evaluate import evaluate
    from mvp.rl.ppo import PPOConfig
    from mvp.rl.runner import train

    run = tmp_path / "run"
    ppo = PPOConfig(num_steps=8, epochs=1, num_minibatches=2)
    train(TrainConfig(run_dir=str(run), num_envs=4, iterations=1, progress=False, ppo=ppo))
    (run / "eval.json").mkdir()  # in the way of the result
    with pytest.raises(RunFolderError, match=r"eval\.json \(a folder of that name is in the way"):
        evaluate(str(run), episodes=1000, num_envs=4, video_episodes=0)


def test_numeric_settings_are_checked_when_parsed(capsys) -> None:
    from mvp.cli import main
    from mvp.pretrain.engine import PretrainConfig
    from mvp.rl.config import TrainConfig
    from mvp.rl.ppo import PPOConfig

    for make, field, message in (
        (TrainConfig, dict(iterations=-5), "--iterations must be >= 0, got -5"),
        (TrainConfig, dict(checkpoint_every=0), "--checkpoint-every must be positive"),
        (TrainConfig, dict(success_window=-1), "--success-window must be >= 0"),
        (TrainConfig, dict(num_envs=0), "--num-envs must be positive"),
        (PPOConfig, dict(num_minibatches=0), "--ppo.num-minibatches must be positive"),
        (PPOConfig, dict(gamma=1.5), r"--ppo.gamma must be in \[0, 1\]"),
        (PPOConfig, dict(clip_coef=float("nan")), "--ppo.clip-coef must be positive"),
        (PretrainConfig, dict(batch_size=0), "--batch-size must be positive"),
        (PretrainConfig, dict(accum_iter=-1), "--accum-iter must be positive"),
        (PretrainConfig, dict(mask_ratio=1.0), r"--mask-ratio must be in \[0, 0.99\]"),
    ):
        with pytest.raises(ValueError, match=message):
            make(**field)
    for argv, message in (
        (["data", "frames", "videos", "--out", "f", "--quality", "500"], "--quality must be in"),
        (["render", "--grid", "0"], "--grid must be positive"),
        (["solve", "--episodes", "0"], "--episodes must be positive"),
        (["eval", "--run", "r", "--num-envs", "-2"], "--num-envs must be positive"),
        (["quickstart", "--iterations", "0"], "--iterations must be positive"),
        (["pretrain", "visualize", "--run", "r", "--images", "i", "--columns", "0"], "--columns"),
        (["bench", "env", "--num-envs", "0", "16"], "--num-envs must be positive numbers"),
        (["bench", "train", "--iterations", "0"], "--iterations must be positive"),
        (["data", "synthetic", "--image-size", "2"], "--image-size must be in [16, 4096]"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        err = " ".join(capsys.readouterr().err.split())  # the message box may wrap it
        assert exit_info.value.code == 2 and message in err, (argv, err)
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--task", "FrankaReech", "--iterations", "1"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 1 and "Traceback" not in err
    assert err.startswith("mvp train: unknown task 'FrankaReech'; registered tasks: FrankaReach")


def test_a_folder_has_one_writer_and_a_killed_holder_leaves_no_lock(tmp_path) -> None:
    import signal
    import subprocess
    import sys
    import time

    from mvp.runs.lock import FolderLock

    hold = (
        "import sys, time; from mvp.runs.lock import FolderLock; "
        "lock = FolderLock(sys.argv[1], 'holder test'); print('held', flush=True); time.sleep(60)"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", hold, str(tmp_path / "run")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(RunFolderError, match=rf"being written by pid {proc.pid} on .*holder"):
            FolderLock(str(tmp_path / "run"))
        other = FolderLock(str(tmp_path / "run"), name=".mvp-eval-lock")  # another writer's lock
        other.release()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    for _ in range(50):  # the kernel drops a killed process's lock with its descriptors
        try:
            lock = FolderLock(str(tmp_path / "run"))
            break
        except RunFolderError:
            time.sleep(0.1)
    again = FolderLock(str(tmp_path / "run"))  # re-entrant within one process
    again.release()
    lock.release()


def test_two_trainings_started_together_into_one_folder_leave_one_run(tmp_path) -> None:
    """Fault injection: two `mvp train` into one folder at once, three times; each time one
    trains and the other is refused naming the holder, and the folder holds one run's rows."""
    import subprocess
    import sys

    argv = [sys.executable, "-m", "mvp.cli", "train", "--task", "FrankaReach", "--num-envs", "4"]
    argv += ["--iterations", "2", "--ppo.num-steps", "8", "--no-progress", "--no-tensorboard"]
    for k in range(3):
        run = tmp_path / f"run{k}"
        procs = [
            subprocess.Popen(
                [*argv, "--run-dir", str(run), "--seed", str(seed)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for seed in (0, 1)
        ]
        outs = [p.communicate(timeout=300) for p in procs]
        codes = sorted(p.returncode for p in procs)
        assert codes[0] == 0 and codes[1] != 0, outs
        refused = next(err for (_, err), p in zip(outs, procs, strict=True) if p.returncode)
        assert "being written by pid" in refused or "already holds a run" in refused, refused
        rows = _jsonl(run / "metrics.jsonl")
        assert [r["iteration"] for r in rows] == [1, 2]
        seed = json.loads((run / "config.json").read_text())["seed"]
        winner = next(p for p in procs if p.returncode == 0)
        assert ["--seed", str(seed)] == winner.args[-2:]


def test_a_run_stopped_before_its_first_checkpoint_starts_over_and_says_so(
    tmp_path, capsys
) -> None:
    from mvp.rl.config import TrainConfig
    from mvp.rl.ppo import PPOConfig
    from mvp.rl.runner import train
    from mvp.runs.folder import check_new_run_dir

    run = tmp_path / "run"
    (run / "tb").mkdir(parents=True)
    (run / "metrics.jsonl").write_text('{"iteration": 1, "success_rate": 0.5}\n')
    (run / "config.json").write_text("{}")
    with pytest.raises(CheckpointError, match="stopped before its first one.*without --resume"):
        read_checkpoint(str(run), "ppo")
    cfg = TrainConfig(
        task="FrankaReach",
        num_envs=4,
        iterations=1,
        run_dir=str(run),
        progress=False,
        tensorboard=False,
        ppo=PPOConfig(num_steps=8, epochs=1, num_minibatches=2),
    )
    train(cfg)
    assert "stopped before its first checkpoint (nothing to resume): starting over" in (
        capsys.readouterr().err
    )
    rows = _jsonl(run / "metrics.jsonl")
    assert [r["iteration"] for r in rows] == [1] and "episode_return" in rows[0]  # the new run's
    assert not (run / "tb").exists()
    with pytest.raises(RunFolderError, match="already holds a run .*--resume"):
        check_new_run_dir(str(run))  # with a checkpoint: refused as before
    with pytest.raises(RunFolderError, match="another --run-dir, or remove the folder"):
        check_new_run_dir(str(run), resume_flag=None)


def test_a_device_this_machine_lacks_is_one_clear_error(monkeypatch) -> None:
    from mvp.runs.folder import check_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="--device cuda: this machine has no usable CUDA GPU"):
        check_device("cuda")
    with pytest.raises(ValueError, match="--device 'gpu' is not a torch device"):
        check_device("gpu")
    check_device("cpu")


_GROUP_WORKER = """
import torch
import torch.distributed as dist
from mvp.runs.distributed import init_distributed
init_distributed("cpu")
t = torch.ones(1000)
for _ in range(20):
    dist.all_reduce(t)
"""


def test_a_torchrun_rank_exits_without_aborting(tmp_path, torchrun) -> None:
    """Left to the interpreter's teardown, gloo's process group aborts a rank at exit
    ("terminate called without an active exception", SIGABRT): 6 of 16 exits of this worker
    on 2 cores did so without the fix, so six clean exits in a row would pass by chance about
    once in 17; init_distributed ends the group first (0 of 24 exits of such a worker)."""
    worker = tmp_path / "group_worker.py"
    worker.write_text(_GROUP_WORKER)
    for _ in range(6):
        torchrun(str(worker), timeout=60)
