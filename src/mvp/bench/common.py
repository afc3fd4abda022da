"""What every benchmark records: the machine it ran on, and the JSON file of its figures."""

from __future__ import annotations

import json
import os
import platform
import resource
from typing import Any


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    try:
        with open("/proc/cpuinfo") as f:
            names = (line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
            return next(names)
    except (OSError, StopIteration):
        return platform.processor()


def machine(**extra: Any) -> dict[str, Any]:
    """CPU count, platform, CPU model and torch threads, plus `extra` (a benchmark's own facts)."""
    import torch

    return {
        "cpus": len(os.sched_getaffinity(0)),
        "platform": platform.platform(),
        "processor": cpu_model(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        **extra,
    }


def sync(device: Any) -> None:
    """Wait for the device's queued work (CUDA runs asynchronously), so that a timer is true."""
    if device.type == "cuda":
        import torch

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
