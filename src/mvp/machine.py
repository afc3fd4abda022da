"""Where a run ran: the CPU (model and the flags that change speed or numerics), the GPU, the
thread count, the torch and MuJoCo versions and the commit of this code. Every run summary
(PPO, MAE, BC), evaluation and benchmark JSON carries it under `machine`, so that a figure can
be read beside its machine and a table split by any of these (`mvp study report --split-by`).

Figures of one code on two 2-core machines differ 2-3x in speed, and bf16 features are native on
some CPUs and emulated (or not used: `--encoder-dtype auto`) on others: docs/benchmarks.md.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from typing import Any

SPEED_FLAGS = (
    "avx2",
    "fma",
    "avx512f",
    "avx512_vnni",
    "avx512_bf16",
    "avx_vnni",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
)
"""CPU flags (as /proc/cpuinfo names them) that change what runs fast or how it rounds: AVX2 and
AVX-512 for fp32, VNNI for int8, AVX512-BF16 and AMX for native bf16 (`--encoder-dtype auto`)."""


@functools.cache
def _cpuinfo() -> tuple[str, frozenset[str]]:
    """The CPU's model name and flags, from /proc/cpuinfo ("" and no flags where there is none)."""
    model, flags = "", frozenset()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and not model:
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = frozenset(value.split())
    except OSError:
        pass
    return model or platform.processor(), flags


def cpu_model() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    return _cpuinfo()[0]


def cpu_flags() -> frozenset[str]:
    """All of the CPU's flags (empty where /proc/cpuinfo is not there)."""
    return _cpuinfo()[1]


@functools.cache
def code_commit() -> str | None:
    """The git commit of the checkout this package runs from, with `+dirty` where its tracked
    files differ from it; None where the package is not in a git checkout (an installed wheel)."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(
            ["git", "-C", here, "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if head.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = head.stdout.strip()
    return commit + ("+dirty" if dirty.stdout.strip() else "")


def _mujoco_version() -> str | None:
    try:
        import mujoco  # heavy: only when a record is written
    except ImportError:
        return None
    return mujoco.__version__


def machine_info(device: Any = None, **extra: Any) -> dict[str, Any]:
    """What a record says of where it ran, plus `extra` (a caller's own facts, e.g. the feature
    precision a run used). `device`: the torch device the work ran on (its GPU is named)."""
    import torch  # machine facts are read where torch is not loaded (the env's processes)

    from mvp import __version__  # the package's __init__ imports more than this needs

    gpu = None
    if device is not None and torch.device(device).type == "cuda":
        gpu = torch.cuda.get_device_name(torch.device(device))
    return {
        "cpu": cpu_model(),
        "cpu_flags": [f for f in SPEED_FLAGS if f in cpu_flags()],
        "cpus": len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "gpu": gpu,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": str(torch.__version__),  # (a TorchVersion: a checkpoint holds plain values)
        "mujoco": _mujoco_version(),
        "mvp": __version__,
        "commit": code_commit(),
        **extra,
    }


def machine_label(info: dict[str, Any] | None) -> str:
    """A short name for a record's machine, for tables: the CPU model and its bf16 flag, e.g.
    "AMD EPYC (bf16)"; "unknown" for a record that names none (made before records did)."""
    if not info:
        return "unknown"
    flags = set(info.get("cpu_flags") or ())
    native = " (bf16)" if flags & {"avx512_bf16", "amx_bf16"} else ""
    name = info.get("gpu") or info.get("cpu") or "unknown"
    return f"{name}{native}" if not info.get("gpu") else name
