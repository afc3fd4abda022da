"""Atomic, safely loaded training checkpoints."""

from __future__ import annotations

import os
import pathlib
import tempfile
from typing import Any

import numpy as np
import torch


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, or belongs to another task or setup."""


def _to_torch(x: Any) -> Any:
    # weights_only loading accepts tensors and plain containers, not numpy arrays.
    if isinstance(x, np.ndarray):
        return torch.from_numpy(x.copy())
    if isinstance(x, dict):
        return {k: _to_torch(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_to_torch(v) for v in x)
    if isinstance(x, np.generic):
        return x.item()
    return x


def to_numpy(x: Any) -> Any:
    """Inverse of the conversion applied on save, for env states."""
    if isinstance(x, torch.Tensor):
        return x.numpy()
    if isinstance(x, dict):
        return {k: to_numpy(v) for k, v in x.items()}
    return x


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write to a temporary file in the same folder, then rename: the old file survives a crash."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(_to_torch(payload), f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise CheckpointError(
            f"{path} is not a readable mvp checkpoint ({type(err).__name__}: {err}); it may be "
            "truncated or from another program"
        ) from err
    if not isinstance(payload, dict) or "model" not in payload or "task" not in payload:
        raise CheckpointError(f"{path} is a torch file but not an mvp training checkpoint")
    return payload
