"""Data-parallel training through torchrun: one code path for CPU (gloo) and GPUs (NCCL)."""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Dist:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str) -> Dist:
    """Join the process group torchrun describes in RANK / WORLD_SIZE / LOCAL_RANK, if any."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Dist()
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    backend = "nccl" if device.startswith("cuda") else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
        # Left to the interpreter's teardown, the group's C++ threads (gloo's, the store's) can
        # be destroyed while still joinable, which aborts the process at exit ("terminate
        # called without an active exception"): end the group first.
        atexit.register(_end_process_group)
    if device.startswith("cuda"):
        torch.cuda.set_device(local)
    return Dist(rank, world, local)


def _end_process_group() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def broadcast_parameters(module: torch.nn.Module) -> None:
    """Start every rank from rank 0's parameters."""
    if dist.is_available() and dist.is_initialized():
        for p in module.parameters():
            dist.broadcast(p.data, src=0)


def all_mean_dict(values: dict[str, float], device: torch.device) -> dict[str, float]:
    """Means over ranks of several scalars, in one all-reduce (for logging); same keys, order."""
    if not (dist.is_available() and dist.is_initialized()) or not values:
        return dict(values)
    t = torch.tensor(list(values.values()), dtype=torch.float64, device=device)
    dist.all_reduce(t)
    t /= dist.get_world_size()
    return dict(zip(values, t.tolist(), strict=True))
