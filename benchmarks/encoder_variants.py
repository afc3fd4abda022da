"""Frozen-encoder forward time under numerics and execution variants, interleaved in one process
so that a busy machine slows them all alike (read the figures against each other):

    python benchmarks/encoder_variants.py --encoder vit_patch8.mae_pixmc_cpu_tiny --batch 256

Variants: fp32 (eager), bf16 autocast, `torch.compile` of the ViT (fp32), int8 dynamic
quantisation of the linear layers, oneDNN modules (`torch.utils.mkldnn.to_mkldnn`) and fp32 with
smaller chunks. Prints, per variant, the best and median time of `--reps` batches of random
uint8 images and the features' relative error against fp32 (docs/benchmarks.md, "Pixel PPO
without native bf16").
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from collections.abc import Callable

import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--encoder", default="vit_patch8.mae_pixmc_cpu_tiny")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--reps", type=int, default=5)
    args = p.parse_args()

    from mvp.encoders.frozen import load_encoder

    def encoder(dtype: str, chunk: int = args.batch):
        return load_encoder(args.encoder, args.image_size, chunk_size=chunk, dtype=dtype)

    images = torch.randint(
        0, 255, (args.batch, 3, args.image_size, args.image_size), dtype=torch.uint8
    )
    variants: dict[str, Callable[[], torch.Tensor]] = {}
    fp32 = encoder("fp32")
    variants["fp32"] = lambda: fp32(images)
    bf16 = encoder("bf16")
    variants["bf16 autocast"] = lambda: bf16(images)
    compiled = encoder("fp32")
    compiled.vit.forward_features = torch.compile(compiled.vit.forward_features)
    variants["torch.compile"] = lambda: compiled(images)
    quantised = encoder("fp32")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        quantised.vit = torch.ao.quantization.quantize_dynamic(
            quantised.vit, {torch.nn.Linear}, dtype=torch.qint8
        )
    variants["int8 dynamic"] = lambda: quantised(images)
    onednn = encoder("fp32")
    onednn.vit = torch.utils.mkldnn.to_mkldnn(onednn.vit)
    variants["oneDNN modules"] = lambda: onednn(images)
    for chunk in (args.batch // 2, args.batch // 8):
        small = encoder("fp32", chunk)
        variants[f"fp32, chunks of {chunk}"] = lambda small=small: small(images)

    times: dict[str, list[float]] = {k: [] for k in variants}
    with torch.no_grad():
        start = time.perf_counter()
        reference = {k: f() for k, f in variants.items()}  # warm-up (and compilation)
        print(f"warm-up {time.perf_counter() - start:.1f} s")
        for _ in range(args.reps):
            for name, f in variants.items():
                t = time.perf_counter()
                f()
                times[name].append(time.perf_counter() - t)
    ref = reference["fp32"]
    print(f"| variant | best ms / {args.batch} images | median | relative error |")
    print("|---|---|---|---|")
    for name, ts in times.items():
        err = ((reference[name] - ref).norm() / ref.norm()).item()
        print(f"| {name} | {min(ts) * 1e3:.0f} | {statistics.median(ts) * 1e3:.0f} | {err:.1e} |")


if __name__ == "__main__":
    main()
