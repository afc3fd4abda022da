"""`mvp bench encoder`: images/s of the frozen encoder, per architecture, image size, dtype, batch.

The encoder runs once per env step on every env's frame, so on a CPU it bounds the pixel
training throughput (see docs/benchmarks.md). Random weights: throughput does not depend on them.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Literal

import torch

from mvp.bench.common import machine, sync, write_result
from mvp.runs.checks import check_numbers

if TYPE_CHECKING:
    from mvp.encoders import FrozenEncoder


@dataclass
class EncoderBenchConfig:
    """Benchmark the frozen encoder's forward pass on random uint8 images."""

    cases: tuple[str, ...] = ("vit_tiny_patch16.random@64", "vit_small_patch16.random@224")
    """Encoders as `name@image_size` (any `mvp encoders list` name, or a checkpoint path)."""
    dtypes: tuple[Literal["fp32", "bf16"], ...] = ("fp32", "bf16")
    """Precisions: fp32, and bf16 autocast (fast only where the hardware has native bf16)."""
    batch_sizes: tuple[int, ...] = (32, 256)
    """Images per forward pass (the chunk size is set to the batch)."""
    seconds: float = 3.0
    """Minimum measuring time per configuration, after one warm-up batch."""
    min_batches: int = 2
    """Minimum measured batches per configuration."""
    threads: int = 0
    """torch intra-op threads (0: torch's default, the usable cores)."""
    device: str = "cpu"
    """Where the encoder runs."""
    out: str = "out/bench_encoder.json"
    """Where the JSON results are written."""

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=("min_batches",),
            non_negative=("seconds", "threads"),
            positive_each=("batch_sizes",),
        )


def _images_per_second(
    encoder: FrozenEncoder, batch: int, cfg: EncoderBenchConfig
) -> tuple[float, int]:
    images = torch.randint(
        0, 256, (batch, 3, encoder.image_size, encoder.image_size), dtype=torch.uint8
    ).to(cfg.device)

    encoder(images)  # warm-up: allocator, oneDNN kernel selection
    sync(encoder.device)
    batches, start = 0, time.perf_counter()
    while batches < cfg.min_batches or time.perf_counter() - start < cfg.seconds:
        encoder(images)
        batches += 1
    sync(encoder.device)
    return batches * batch / (time.perf_counter() - start), batches


def run(cfg: EncoderBenchConfig) -> dict:
    from mvp.encoders import bf16_native, load_encoder

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    rows = []
    print(f"{'encoder':<34}{'size':>6}{'dtype':>7}{'batch':>7}{'images/s':>11}{'ms/batch':>10}")
    for case in cfg.cases:
        name, _, size = case.partition("@")
        for dtype in cfg.dtypes:
            for batch in cfg.batch_sizes:
                encoder = load_encoder(
                    name,
                    int(size) if size else None,
                    chunk_size=batch,
                    dtype=dtype,
                    device=cfg.device,
                )
                ips, batches = _images_per_second(encoder, batch, cfg)
                row = {
                    "encoder": name,
                    "image_size": encoder.image_size,
                    "feature_dim": encoder.out_dim,
                    "dtype": dtype,
                    "batch": batch,
                    "images_per_s": round(ips, 1),
                    "ms_per_batch": round(1000 * batch / ips, 1),
                    "measured_batches": batches,
                }
                rows.append(row)
                print(
                    f"{name:<34}{encoder.image_size:>6}{dtype:>7}{batch:>7}{ips:>11.1f}"
                    f"{row['ms_per_batch']:>10.1f}",
                    flush=True,
                )
    device = torch.device(cfg.device)
    result = {
        "config": asdict(cfg),
        "machine": machine(
            cpu_capability=torch.backends.cpu.get_cpu_capability(),
            device=torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
            bf16_native=bf16_native(device),
        ),
        "rows": rows,
    }
    write_result(result, cfg.out)
    return result


__all__ = ["EncoderBenchConfig", "run"]
