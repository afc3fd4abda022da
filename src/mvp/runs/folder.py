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
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable
from typing import Any

import torch

from mvp.files import write_text_atomic
from mvp.runs.checkpoint import CheckpointError, load_checkpoint
from mvp.runs.checks import flag
from mvp.runs.distributed import Dist, init_distributed
from mvp.runs.errors import RunFolderError
from mvp.runs.metrics import JSONL

CHECKPOINT = "checkpoint.pt"
CONFIG = "config.json"
SUMMARY = "summary.json"


def default_run_dir(name: str) -> str:
    """runs/<name>-<time>: a new folder for each run started without --run-dir."""
    return os.path.join("runs", f"{name}-{time.strftime('%Y%m%d-%H%M%S')}")


def held_run_files(run_dir: str) -> list[str]:
    """The files of a run that run_dir holds already (its checkpoint, its metrics)."""
    return [n for n in (CHECKPOINT, JSONL) if os.path.exists(os.path.join(run_dir, n))]


STALE_LOGS = (JSONL, "metrics.csv", CONFIG, SUMMARY, "bad_images.txt")
"""What a run stopped before its first checkpoint leaves (besides tb/): replaced by a new run."""


def check_new_run_dir(run_dir: str, resume_flag: str | None = "--resume") -> None:
    """Refuse to start a new run in a folder that holds one (its checkpoint would be overwritten
    and its metrics mixed with the new run's). A folder that holds only the logs of a run
    stopped before its first checkpoint (nothing to resume) is started over: its logs are
    removed, and the command says so. `resume_flag`: the flag that continues a run of this kind
    (None: it has none), for the advice."""
    held = held_run_files(run_dir)
    if CHECKPOINT in held:
        advice = (
            f"continue it with {resume_flag} {run_dir}, or give the new run another --run-dir"
            if resume_flag
            else "give the new run another --run-dir, or remove the folder"
        )
        raise RunFolderError(f"{run_dir} already holds a run ({', '.join(held)}); {advice}")
    if held:
        for name in STALE_LOGS:
            with contextlib.suppress(FileNotFoundError):
                os.remove(os.path.join(run_dir, name))
        shutil.rmtree(os.path.join(run_dir, "tb"), ignore_errors=True)
        print(
            f"mvp: {run_dir} held the logs of a run stopped before its first checkpoint "
            "(nothing to resume): starting over in it",
            file=sys.stderr,
        )


def check_writable(run_dir: str, name: str) -> None:
    """Refuse early, before any work, when run_dir/name could not be written: the folder does
    not take a new file, or the name is taken by a folder."""
    target = os.path.join(run_dir, name)
    problem = "a folder of that name is in the way" if os.path.isdir(target) else None
    if problem is None:
        try:
            with tempfile.NamedTemporaryFile(dir=run_dir, prefix=".write-check-"):
                pass
        except OSError as err:
            problem = f"the folder is not writable: {err.strerror or err}"
    if problem:
        raise RunFolderError(
            f"cannot write {target} ({problem}); copy the run folder somewhere writable, or "
            "make room for the file"
        )


def resume_config(saved: Any, given: Any, may_change: Iterable[str], prefix: str = "") -> Any:
    """The config a resumed run continues under: `saved` (the run's own), with the fields in
    `may_change` taken from `given` (the command line) where it sets them. Any other setting on
    the command line that differs from the run's is refused by its flag: a resume continues the
    run as it was configured. `resume` and `run_dir` are the resume's own."""
    defaults = type(given)()
    may_change = set(may_change)
    changes, refused = {}, []
    for f in dataclasses.fields(given):
        name = f.name
        if name in ("resume", "run_dir"):
            continue
        mine, theirs, default = getattr(given, name), getattr(saved, name), getattr(defaults, name)
        if dataclasses.is_dataclass(mine):  # nested settings (--ppo.*): field by field
            nested = [
                g.name
                for g in dataclasses.fields(mine)
                if getattr(mine, g.name) != getattr(default, g.name)
                and getattr(mine, g.name) != getattr(theirs, g.name)
            ]
            refused += [flag(n, f"{prefix}{name}.") for n in nested]
        elif mine != default and mine != theirs:
            if name in may_change:
                changes[name] = mine
            else:
                refused.append(flag(name, prefix))
    if refused:
        raise RunFolderError(
            f"--resume continues a run as it was configured (its config.json); "
            f"{', '.join(refused)} cannot change on resume: drop them, or start a new run "
            f"(--init-from starts one from a run's networks)"
        )
    return dataclasses.replace(saved, **changes)


def read_checkpoint(run_dir: str, kind: str | tuple[str, ...]) -> dict[str, Any]:
    """The run folder's checkpoint, which must be of `kind` (or one of a tuple of kinds; a
    CheckpointError otherwise). A folder with logs but no checkpoint is a run stopped before
    its first one: the error says how to start it over."""
    path = os.path.join(run_dir, CHECKPOINT)
    if not os.path.exists(path) and os.path.exists(os.path.join(run_dir, JSONL)):
        raise CheckpointError(
            f"no checkpoint at {path}: the run in {run_dir} stopped before its first one, so "
            "there is nothing to resume; start it again with its command without --resume (it "
            "starts over in that folder)"
        )
    return load_checkpoint(path, kind)


def write_json(run_dir: str, name: str, data: Any) -> None:
    """Write `data` (a dataclass or plain data) as run_dir/name, atomically."""
    if dataclasses.is_dataclass(data) and not isinstance(data, type):
        data = dataclasses.asdict(data)
    os.makedirs(run_dir, exist_ok=True)
    write_text_atomic(os.path.join(run_dir, name), json.dumps(data, indent=2) + "\n")


def check_device(device: str) -> None:
    """Refuse a device this machine does not have (a ValueError: one line from the command),
    saying what it has."""
    try:
        kind = torch.device(device).type
    except RuntimeError as err:
        raise ValueError(
            f"--device {device!r} is not a torch device ({err}); give cpu, cuda, cuda:N or auto"
        ) from None
    if kind == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"--device {device}: this machine has no usable CUDA GPU (torch "
            f"{torch.__version__} sees none); use --device cpu, or auto"
        )
    if kind == "cuda":
        index = torch.device(device).index
        if index is not None and index >= torch.cuda.device_count():
            raise ValueError(
                f"--device {device}: this machine has {torch.cuda.device_count()} GPU(s), "
                f"cuda:0 to cuda:{torch.cuda.device_count() - 1}"
            )


def choose_device(device: str) -> tuple[Dist, torch.device]:
    """Join torchrun's process group (if any) and pick this rank's device: `auto` is a GPU where
    there is one, else the CPU; `cuda` under several ranks is the rank's local GPU."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    check_device(device)
    dist = init_distributed(device)
    if device.startswith("cuda") and dist.world_size > 1:
        device = f"cuda:{dist.local_rank}"
    return dist, torch.device(device)


def progress_bar(enabled: bool, total: int, initial: int, unit: str, desc: str) -> Any:
    """A tqdm bar with ETA, or None when disabled (not rank 0, or `--no-progress`)."""
    if not enabled:
        return None
    from tqdm import tqdm  # only with a progress bar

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
