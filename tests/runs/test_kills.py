"""Fault injection: a PPO and an MAE run killed (SIGKILL) at random moments, then resumed until
they finish, end exactly where the uninterrupted run ends, with every metrics row once and no
stray file in the run folder."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time

import pytest
import torch

from mvp.pretrain.data import make_synthetic_images
from mvp.runs import load_checkpoint

CLI = "import sys; from mvp.cli import main; main(sys.argv[1:])"
PPO = [
    "train", "--task", "FrankaReach", "--num-envs", "4", "--iterations", "120",
    "--checkpoint-every", "1", "--ppo.num-steps", "8", "--ppo.epochs", "1",
    "--ppo.num-minibatches", "2", "--no-progress", "--no-tensorboard",
]  # fmt: skip


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", CLI, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def _kill_after_first_checkpoint(proc: subprocess.Popen, run: str, delay: float) -> bool:
    """Kill `proc` `delay` s after run/checkpoint.pt first exists; False if it ended first."""
    deadline = time.monotonic() + 300
    while proc.poll() is None and not os.path.exists(os.path.join(run, "checkpoint.pt")):
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("no checkpoint within 300 s")
        time.sleep(0.02)
    time.sleep(delay)
    if proc.poll() is not None:
        return False
    proc.kill()
    proc.wait()
    return True


def _finish(proc: subprocess.Popen) -> None:
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err.decode()[-2000:]


def _killed_and_resumed(fresh: list[str], resume: list[str], run: str, kills: int) -> int:
    """Start `fresh`, kill it and `kills - 1` resumes at random moments, then resume to the end;
    returns how many kills landed before the run finished."""
    rng = random.Random(0)
    landed, proc = 0, _start(fresh)
    for _ in range(kills):
        if not _kill_after_first_checkpoint(proc, run, rng.uniform(0.0, 2.0)):
            break
        if os.path.exists(os.path.join(run, "summary.json")):
            return (
                landed  # the kill came as it exited: the run is whole, there is nothing to resume
            )
        landed += 1
        proc = _start(resume)
    _finish(proc)
    return landed


def _rows(run: str) -> list[dict]:
    with open(os.path.join(run, "metrics.jsonl")) as f:
        return [json.loads(line) for line in f]


def _no_stray_files(run: str) -> None:
    stray = [n for n in os.listdir(run) if n.startswith(".") or n.endswith(".tmp")]
    assert not stray, stray


def test_a_killed_ppo_run_resumes_to_the_uninterrupted_result(tmp_path) -> None:
    full, part = str(tmp_path / "full"), str(tmp_path / "part")
    _finish(_start([*PPO, "--run-dir", full]))
    landed = _killed_and_resumed(
        [*PPO, "--run-dir", part], ["train", "--resume", part, "--no-progress"], part, kills=3
    )
    assert landed >= 1  # at least one kill came before the end
    a, b = (load_checkpoint(os.path.join(r, "checkpoint.pt"), "ppo") for r in (full, part))
    assert a["iteration"] == b["iteration"] == 120
    for k, v in a["model"].items():
        assert torch.equal(b["model"][k], v), k
    rows = _rows(part)
    assert [r["iteration"] for r in rows] == list(range(1, 121))
    assert [r["episode_return"] for r in rows] == [r["episode_return"] for r in _rows(full)]
    with open(os.path.join(part, "summary.json")) as f:
        assert json.load(f)["iterations"] == 120
    _no_stray_files(part)


def test_a_killed_mae_run_resumes_to_the_uninterrupted_result(tmp_path) -> None:
    data = str(tmp_path / "images")
    make_synthetic_images(data, 64, 64, seed=0)
    mae = [
        "pretrain", "train", "--data", data, "--model", "cpu_tiny", "--batch-size", "8",
        "--steps", "30", "--warmup-epochs", "0", "--checkpoint-every", "1", "--log-every", "1",
        "--num-workers", "0", "--no-progress", "--no-tensorboard",
    ]  # fmt: skip
    full, part = str(tmp_path / "full"), str(tmp_path / "part")
    _finish(_start([*mae, "--run-dir", full]))
    landed = _killed_and_resumed(
        [*mae, "--run-dir", part],
        ["pretrain", "train", "--resume", part, "--no-progress"],
        part,
        kills=2,
    )
    assert landed >= 1
    a, b = (load_checkpoint(os.path.join(r, "checkpoint.pt"), "mae") for r in (full, part))
    assert a["step"] == b["step"] == 30
    for k, v in a["model"].items():
        assert torch.equal(b["model"][k], v), k
    assert [r["step"] for r in _rows(part)] == list(range(1, 31))
    _no_stray_files(part)
