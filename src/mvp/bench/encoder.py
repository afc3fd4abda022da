"""`mvp bench encoder`: images/s of the frozen encoder, per architecture, image size, dtype, batch.

The encoder runs once per env step on every env's frame, so on a CPU it bounds the pixel
training throughput (see docs/benchmarks.md). Random weights: throughput does not depend on them.

Each row also gives the GFLOP/s achieved (the ViT's matrix products: patch embedding, the blocks'
linear layers and attention, counted from its shapes) and, with `--bound`, what plain
`torch.matmul`s of exactly those shapes and that precision reach on this machine: the most the
encoder could do if everything around its matrix products were free.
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
    """Minimum measuring time per configuration, after two warm-up batches (the variants of
    a case are measured in turns, one batch each, so that they share the machine's moods)."""
    min_batches: int = 2
    """Minimum measured batches per configuration."""
    threads: int = 0
    """torch intra-op threads (0: torch's default, the usable cores)."""
    compile: tuple[bool, ...] = (False,)
    """Eager, and/or through `torch.compile` (`mvp train --encoder-compile`)."""
    bound: bool = True
    """Also time plain `torch.matmul`s of the encoder's shapes (its matmul bound)."""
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


def _measure(
    variants: list[tuple[FrozenEncoder, int]], cfg: EncoderBenchConfig
) -> list[tuple[float, float, int]]:
    """(images/s over all measured batches, images/s of the best batch, batches) per variant.

    The variants of one case are measured in rounds, one batch of each per round, so that a
    machine whose speed drifts (a shared host, a busy neighbour) slows them all alike and their
    ratios hold; rounds go on until each variant has `min_batches` and `seconds` of batches.
    """
    inputs = []
    for encoder, batch in variants:
        size = encoder.image_size
        images = torch.randint(0, 256, (batch, 3, size, size), dtype=torch.uint8).to(cfg.device)
        for _ in range(2):  # warm-up: allocator, oneDNN kernel selection, compilation
            encoder(images)
        inputs.append(images)
    times: list[list[float]] = [[] for _ in variants]
    while any(len(t) < cfg.min_batches or sum(t) < cfg.seconds for t in times):
        for (encoder, _), images, t in zip(variants, inputs, times, strict=True):
            sync(encoder.device)
            start = time.perf_counter()
            encoder(images)
            sync(encoder.device)
            t.append(time.perf_counter() - start)
    return [
        (len(t) * batch / sum(t), batch / min(t), len(t))
        for (_, batch), t in zip(variants, times, strict=True)
    ]


def matmul_shapes(encoder: FrozenEncoder, batch: int) -> list[tuple[int, int, int, int]]:
    """The matrix products of one forward pass of `batch` images, as (batches, m, k, n):
    the patch embedding (a matmul of the flattened patches), every linear layer of the blocks,
    and attention's two products per head."""
    vit = encoder.vit
    patch = vit.patch_embed.proj
    patches = vit.patch_embed.num_patches
    tokens = patches + vit.num_prefix_tokens
    k_patch = patch.in_channels * patch.kernel_size[0] * patch.kernel_size[1]
    shapes = [(1, batch * patches, k_patch, patch.out_channels)]
    for block in vit.blocks:
        for layer in block.modules():
            if isinstance(layer, torch.nn.Linear):
                shapes.append((1, batch * tokens, layer.in_features, layer.out_features))
        heads, head_dim = block.attn.num_heads, block.attn.head_dim
        shapes.append((batch * heads, tokens, head_dim, tokens))  # q @ k^T
        shapes.append((batch * heads, tokens, tokens, head_dim))  # softmax(.) @ v
    return shapes


def flops(shapes: list[tuple[int, int, int, int]]) -> int:
    """Multiply-adds x 2 of matrix products given as (batches, m, k, n)."""
    return sum(2 * b * m * k * n for b, m, k, n in shapes)


def matmul_bound(
    shapes: list[tuple[int, int, int, int]], dtype: torch.dtype, device: str, seconds: float
) -> float:
    """Seconds per pass of plain `torch.matmul`s of `shapes` (the best of repeated passes)."""
    gen = torch.Generator().manual_seed(0)
    pairs = [
        (
            torch.randn(b, m, k, generator=gen).to(device, dtype).squeeze(0),
            torch.randn(b, k, n, generator=gen).to(device, dtype).squeeze(0),
        )
        for b, m, k, n in shapes
    ]
    dev = torch.device(device)

    def one_pass() -> float:
        start = time.perf_counter()
        for a, b in pairs:
            torch.matmul(a, b)
        sync(dev)
        return time.perf_counter() - start

    one_pass()  # warm-up
    best, passes, start = one_pass(), 1, time.perf_counter()
    while passes < 5 or time.perf_counter() - start < seconds:
        best = min(best, one_pass())
        passes += 1
    return best


def run(cfg: EncoderBenchConfig) -> dict:
    # torch and timm only when the bench runs, not for its --help
    from mvp.encoders import bf16_native, load_encoder

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    rows = []
    print(
        f"{'encoder':<34}{'size':>6}{'dtype':>7}{'compiled':>9}{'batch':>7}{'images/s':>11}"
        f"{'ms/batch':>10}{'GFLOP/s':>9}" + (f"{'bound':>9}{'of bound':>9}" if cfg.bound else "")
    )
    bounds: dict[tuple, float] = {}
    for case in cfg.cases:
        name, _, size = case.partition("@")
        settings = [
            (dtype, compiled, batch)
            for dtype in cfg.dtypes
            for compiled in cfg.compile
            for batch in cfg.batch_sizes
        ]
        encoders = [
            load_encoder(
                name,
                int(size) if size else None,
                chunk_size=batch,
                dtype=dtype,
                device=cfg.device,
                compile=compiled,
            )
            for dtype, compiled, batch in settings
        ]
        measured = _measure([(e, b) for e, (_, _, b) in zip(encoders, settings, strict=True)], cfg)
        for encoder, (dtype, _, batch), (ips, best, batches) in zip(
            encoders, settings, measured, strict=True
        ):
            shapes = matmul_shapes(encoder, batch)
            per_image = flops(shapes) / batch
            row = {
                "encoder": name,
                "image_size": encoder.image_size,
                "feature_dim": encoder.out_dim,
                "dtype": dtype,
                "compiled": encoder.compiled,
                "batch": batch,
                "images_per_s": round(ips, 1),
                "best_images_per_s": round(best, 1),
                "ms_per_batch": round(1000 * batch / ips, 1),
                "measured_batches": batches,
                "gflop_per_image": round(per_image / 1e9, 4),
                "gflops": round(ips * per_image / 1e9, 1),
            }
            line = (
                f"{name:<34}{encoder.image_size:>6}{dtype:>7}{str(encoder.compiled):>9}"
                f"{batch:>7}{ips:>11.1f}{row['ms_per_batch']:>10.1f}{row['gflops']:>9.1f}"
            )
            if cfg.bound:
                key = (tuple(shapes), dtype)
                if key not in bounds:
                    torch_dtype = torch.bfloat16 if dtype == "bf16" else torch.float32
                    bounds[key] = matmul_bound(shapes, torch_dtype, cfg.device, cfg.seconds)
                bound_ips = batch / bounds[key]
                row["bound_images_per_s"] = round(bound_ips, 1)
                row["bound_gflops"] = round(bound_ips * per_image / 1e9, 1)
                row["of_bound"] = round(ips / bound_ips, 3)
                line += f"{row['bound_gflops']:>9.1f}{row['of_bound']:>9.0%}"
            rows.append(row)
            print(line, flush=True)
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
