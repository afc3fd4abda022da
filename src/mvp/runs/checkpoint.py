"""Atomic, safely loaded training checkpoints.

Each checkpoint says what kind it is (`ppo` for `mvp train`, `mae` for `mvp pretrain`), so a
run folder of one kind handed to the other is refused with a message instead of a KeyError.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

import numpy as np
import torch

from mvp.errors import CheckpointError
from mvp.files import torch_load_weights_only, write_atomic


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


KINDS = {
    "ppo": "a PPO training run (mvp train)",
    "mae": "MAE pre-training (mvp pretrain)",
    "bc": "a behaviour-cloning run (mvp bc train)",
    "supervised": "supervised pre-training (mvp pretrain supervised)",
}


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any], kind: str) -> None:
    """Write to a temporary file in the same folder, then rename: the old file survives a crash."""
    if kind not in KINDS:
        raise ValueError(f"unknown checkpoint kind {kind!r}; one of: {', '.join(KINDS)}")
    payload = {**payload, "kind": kind}
    write_atomic(path, lambda f: torch.save(_to_torch(payload), f))


def load_checkpoint(path: str | os.PathLike, kind: str | tuple[str, ...]) -> dict[str, Any]:
    """The checkpoint at `path`, loaded with weights_only; it must be of `kind` (see KINDS), or
    of one of the kinds of a tuple (its `kind` key says which)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        payload = torch_load_weights_only(path, map_location="cpu")
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise CheckpointError(
            f"{path} is not a readable mvp checkpoint ({type(err).__name__}: {err}); it may be "
            "truncated or from another program"
        ) from err
    found = payload.get("kind") if isinstance(payload, dict) and "model" in payload else None
    if found not in KINDS:
        raise CheckpointError(
            f"{path} is a torch file but not an mvp training checkpoint (it names no kind of "
            f"run: one of {', '.join(KINDS)}); if an older mvp wrote it, train the run afresh"
        )
    kinds = (kind,) if isinstance(kind, str) else kind
    if found not in kinds:
        wanted = " or ".join(KINDS[k] for k in kinds)
        raise CheckpointError(f"{path} is from {KINDS[found]}, not from {wanted}")
    return payload
