"""`mvp bench pretrain` runs end to end on a tiny case (figures are printed, never asserted)."""

from __future__ import annotations

import json

from mvp.cli import main


def test_bench_pretrain_writes_json(tmp_path, capsys) -> None:
    out = tmp_path / "bench.json"
    args = ["--models", "cpu_tiny", "--precisions", "fp32", "bf16", "--batch-size", "2"]
    main(["bench", "pretrain", *args, "--steps", "1", "--warmup", "0", "--out", str(out)])
    result = json.loads(out.read_text())
    assert [(r["model"], r["precision"]) for r in result["results"]] == [
        ("cpu_tiny", "fp32"),
        ("cpu_tiny", "bf16"),
    ]
    assert all(r["images_per_s"] > 0 and r["batch_size"] == 2 for r in result["results"])
    assert "images/s" in capsys.readouterr().out
