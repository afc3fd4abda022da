"""`mvp bench pretrain`: MAE training images/s (forward, backward, AdamW step) per model and
precision.

Images are random tensors already on the device, so the figures are the model's alone; decoding
and augmentation run in DataLoader workers in training and are not included.
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from typing import Literal

import torch

from mvp.bench.common import machine, sync, write_result
from mvp.pretrain.engine import cpu_has_bf16, param_groups
from mvp.pretrain.mae import MAE_PRESETS, build_mae
from mvp.runs.checks import check_numbers


@dataclass
class PretrainBenchConfig:
    """Benchmark MAE pre-training throughput (images/s) for several sizes, fp32 and bf16."""

    models: tuple[str, ...] = ("cpu_tiny", "vit_small")
    """MAE presets to measure (cpu_tiny: 64 px, patch 8; vit_small: ViT-S/16 at 224 px)."""
    precisions: tuple[Literal["fp32", "bf16"], ...] = ("fp32", "bf16")
    """Precisions: fp32, and bf16 autocast."""
    batch_size: int = 0
    """Images per step; 0: 64 for cpu_tiny and 16 for the 224-px models on a CPU, 64 on a GPU."""
    steps: int = 5
    """Measured steps (after `warmup` unmeasured ones)."""
    warmup: int = 2
    """Steps run before timing (allocations, kernel selection)."""
    device: str = "cpu"
    """Torch device."""
    out: str = "out/bench_pretrain.json"
    """Where the JSON results are written."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("steps",), non_negative=("batch_size", "warmup"))


def _batch_size(cfg: PretrainBenchConfig, model: str, device: torch.device) -> int:
    if cfg.batch_size:
        return cfg.batch_size
    if device.type == "cuda":
        return 64
    return 64 if MAE_PRESETS[model].img_size <= 64 else 16


def measure(
    model_name: str, precision: str, batch_size: int, steps: int, warmup: int, device: torch.device
) -> float:
    """Images/s of MAE training steps on random images."""
    torch.manual_seed(0)
    model = build_mae(model_name).to(device)
    optimizer = torch.optim.AdamW(param_groups(model, 0.05), lr=1e-4, betas=(0.9, 0.95))
    size = model.arch.img_size
    imgs = torch.randn(batch_size, 3, size, size, device=device)
    autocast = (
        torch.autocast(device.type, dtype=torch.bfloat16) if precision == "bf16" else nullcontext()
    )

    def step() -> None:
        with autocast:
            loss, _, _ = model(imgs)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    for _ in range(warmup):
        step()
    sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        step()
    sync(device)
    return steps * batch_size / (time.perf_counter() - start)


def run(cfg: PretrainBenchConfig) -> dict:
    device = torch.device(cfg.device)
    rows = []
    for name in cfg.models:
        if name not in MAE_PRESETS:
            raise ValueError(f"unknown MAE preset '{name}'; choose from {', '.join(MAE_PRESETS)}")
        bs = _batch_size(cfg, name, device)
        for precision in cfg.precisions:
            ips = measure(name, precision, bs, cfg.steps, cfg.warmup, device)
            arch = MAE_PRESETS[name]
            row = {
                "model": name,
                "img_size": arch.img_size,
                "patch_size": arch.patch_size,
                "precision": precision,
                "batch_size": bs,
                "images_per_s": round(ips, 2),
            }
            rows.append(row)
            print(
                f"{name:<10} {arch.img_size:>4}px/{arch.patch_size:<3} {precision:<5} "
                f"batch {bs:<4} {ips:9.2f} images/s"
            )
    result = {
        "config": asdict(cfg),
        "machine": machine(
            cpu_bf16=cpu_has_bf16(),
            cuda=torch.cuda.get_device_name() if device.type == "cuda" else None,
        ),
        "results": rows,
    }
    write_result(result, cfg.out)
    return result
