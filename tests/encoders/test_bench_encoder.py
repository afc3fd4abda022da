"""`mvp bench encoder` runs end to end on a tiny case (figures are printed, never asserted)."""

from __future__ import annotations

import json

from mvp.cli import main as cli_main


def test_bench_encoder_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    args = ["--cases", "vit_tiny_patch16.random@32", "--dtypes", "fp32", "--batch-sizes", "2"]
    cli_main(["bench", "encoder", *args, "--seconds", "0", "--min-batches", "1", "--out", str(out)])
    result = json.loads(out.read_text())
    (row,) = result["rows"]
    assert row["image_size"] == 32 and row["batch"] == 2 and row["images_per_s"] > 0
    assert row["gflops"] > 0 and row["bound_gflops"] > 0 and row["of_bound"] > 0
    assert "images/s" in capsys.readouterr().out


def test_matmul_shapes_count_the_vits_products():
    from mvp.bench.encoder import flops, matmul_shapes
    from mvp.encoders import load_encoder

    # ViT-Ti/16 at 32 px: 4 patches + CLS = 5 tokens, 12 blocks of qkv, proj, fc1, fc2 and
    # attention's two products per head (3 heads of 64).
    encoder = load_encoder("vit_tiny_patch16.random", 32)
    shapes = matmul_shapes(encoder, 2)
    assert shapes[0] == (1, 2 * 4, 3 * 16 * 16, 192)
    assert len(shapes) == 1 + 12 * 6
    assert shapes[1:7] == [
        (1, 10, 192, 576),
        (1, 10, 192, 192),
        (1, 10, 192, 768),
        (1, 10, 768, 192),
        (6, 5, 64, 5),
        (6, 5, 5, 64),
    ]
    per_block = 2 * 10 * 192 * (576 + 192 + 768) + 2 * 10 * 768 * 192 + 2 * 2 * 6 * 5 * 5 * 64
    assert flops(shapes) == 2 * 8 * 768 * 192 + 12 * per_block
