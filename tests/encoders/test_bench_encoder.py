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
    assert "images/s" in capsys.readouterr().out
