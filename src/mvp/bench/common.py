"""What every benchmark records: the machine it ran on, and the JSON file of its figures."""

from __future__ import annotations

import json
import os
import resource
from typing import Any

from mvp.machine import machine_info


def machine(**extra: Any) -> dict[str, Any]:
    """Where the benchmark ran (mvp.machine.machine_info: CPU model and flags, threads, versions,
    commit), plus `extra` (a benchmark's own facts)."""
    return {**machine_info(), **extra}


def sync(device: Any) -> None:
    """Wait for the device's queued work (CUDA runs asynchronously), so that a timer is true."""
    if device.type == "cuda":
        import torch  # this module is imported by benches that hold no torch (the env's)

        torch.cuda.synchronize(device)


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far, in MiB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def write_result(result: dict[str, Any], out: str) -> None:
    """Write `result` as indented JSON to `out` (creating its folder) and say where."""
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {out}")
