"""The run layer shared by PPO and MAE runs: the metrics log and its resume, the run folder's
files, the device choice, checkpoint kinds."""

from __future__ import annotations

import json
import os
import re

import pytest
import torch

from mvp.runs import (
    CheckpointError,
    MetricsLog,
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
