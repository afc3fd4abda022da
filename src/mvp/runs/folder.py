"""The run folder and the setup every run makes: its default name, config.json and
summary.json, the checkpoint a resume reads, the device and process group, the progress bar.

    runs/<name>-<YYYYmmdd-HHMMSS>/
        config.json      the run's full configuration (what --resume reuses)
        checkpoint.pt    the last checkpoint (mvp.runs.checkpoint: atomic, kind-tagged)
        metrics.jsonl    one row per logged iteration or step (mvp.runs.metrics)
        metrics.csv
        tb/              TensorBoard
        summary.json     written when the run ends
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from typing import Any

import torch

from mvp.files import write_text_atomic
from mvp.runs.checkpoint import load_checkpoint
from mvp.runs.distributed import Dist, init_distributed

CHECKPOINT = "checkpoint.pt"
CONFIG = "config.json"
SUMMARY = "summary.json"


def default_run_dir(name: str) -> str:
    """runs/<name>-<time>: a new folder for each run started without --run-dir."""
    return os.path.join("runs", f"{name}-{time.strftime('%Y%m%d-%H%M%S')}")


def read_checkpoint(run_dir: str, kind: str) -> dict[str, Any]:
    """The run folder's checkpoint, which must be of `kind` (a CheckpointError otherwise)."""
    return load_checkpoint(os.path.join(run_dir, CHECKPOINT), kind)


def write_json(run_dir: str, name: str, data: Any) -> None:
    """Write `data` (a dataclass or plain data) as run_dir/name, atomically."""
    if dataclasses.is_dataclass(data) and not isinstance(data, type):
        data = dataclasses.asdict(data)
    os.makedirs(run_dir, exist_ok=True)
    write_text_atomic(os.path.join(run_dir, name), json.dumps(data, indent=2) + "\n")


def choose_device(device: str) -> tuple[Dist, torch.device]:
    """Join torchrun's process group (if any) and pick this rank's device: `auto` is a GPU where
    there is one, else the CPU; `cuda` under several ranks is the rank's local GPU."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dist = init_distributed(device)
    if device.startswith("cuda") and dist.world_size > 1:
        device = f"cuda:{dist.local_rank}"
    return dist, torch.device(device)


def progress_bar(enabled: bool, total: int, initial: int, unit: str, desc: str) -> Any:
    """A tqdm bar with ETA, or None when disabled (not rank 0, or `--no-progress`)."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, desc=desc)


@contextlib.contextmanager
def torch_threads(n: int):
    """Run the block with `n` torch intra-op threads (0: as they are)."""
    old = torch.get_num_threads()
    if n <= 0 or n == old:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)
