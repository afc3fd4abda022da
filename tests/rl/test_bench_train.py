"""`mvp bench train` and `mvp bench env` run end to end on tiny cases (figures are printed and
written, never asserted)."""

from __future__ import annotations

import json

import pytest

from mvp.cli import main as cli_main

TINY = ["--num-envs", "4", "--iterations", "1", "--steps-per-iteration", "2"]


@pytest.mark.parametrize(
    "extra",
    [
        [],
        ["--obs", "pixels", "--image-size", "32", "--encoder", "vit_tiny_patch16.random"],
        [
            "--obs",
            "pixels",
            "--image-size",
            "32",
            "--encoder",
            "vit_tiny_patch16.random",
            "--unfreeze",
            "--encoder-dtype",
            "fp32",
        ],
    ],
)
def test_bench_train_writes_json(tmp_path, capsys, extra) -> None:
    out = tmp_path / "bench.json"
    cli_main(["bench", "train", *TINY, *extra, "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["train_steps_per_s"] > 0 and result["peak_rss_mib"] > 0
    assert 0 < result["update_share"] < 1 and result["machine"]["cpus"] >= 1
    pixels = "--obs" in extra
    assert ("encoder_only_images_per_s" in result) == pixels
    assert "train_steps_per_s" in capsys.readouterr().out
    # The iteration by part: every part measured, together no more than the iteration.
    parts = result["by_part_s"]
    assert {"encode", "policy", "physics", "render", "env_other", "update"} <= set(parts)
    assert all(v >= -1e-6 for v in parts.values())
    # (each figure rounded: to 4 decimals the parts, to 3 the iteration)
    assert sum(parts.values()) <= result["seconds_per_iteration"] + 0.0005 + 0.00005 * len(parts)
    assert (parts["render"] > 0) == pixels


def test_bench_train_unfreeze_needs_pixels(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["bench", "train", *TINY, "--unfreeze", "--out", str(tmp_path / "b.json")])
    assert exit_info.value.code == 1
    assert "--unfreeze is for pixel runs: it needs --obs pixels" in capsys.readouterr().err


def test_bench_env_writes_json(tmp_path) -> None:
    out = tmp_path / "env.json"
    args = ["--tasks", "KukaMove", "--num-envs", "2", "--image-sizes", "32", "--seconds", "0.2"]
    cli_main(["bench", "env", *args, "--workers", "1", "2", "--out", str(out)])
    result = json.loads(out.read_text())
    assert {row["obs"] for row in result["rows"]} >= {"state"}
    assert all(row["task"] == "KukaMove" for row in result["rows"])
    assert [row["workers"] for row in result["rows"]] == [1, 1, 2, 2]  # (state, 32 px) each
    out = tmp_path / "cull.json"
    cli_main(["bench", "env", *args, "--cull", "True", "False", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [(r["obs"], r["cull"]) for r in rows] == [
        ("state", None),
        ("pixels32", True),
        ("pixels32-nocull", False),
    ]


def test_the_train_bench_takes_mvp_trains_encoder_flags() -> None:
    """The bench's encoder flags are EncoderSettings': `--encoder-random` and the others reach
    the run it builds, and are checked the same way."""
    from mvp.bench.train import TrainBenchConfig, _train_config

    cfg = TrainBenchConfig(obs="pixels", encoder_random=True, encoder_readout="mean")
    run = _train_config(cfg, "")
    assert run.encoder == "vit_tiny_patch16.random" and run.encoder_random
    assert run.encoder_readout == "mean"
    assert _train_config(TrainBenchConfig(obs="state"), "").encoder == ""
    with pytest.raises(ValueError, match="--encoder-dtype 'fp16': choose one of auto, fp32"):
        TrainBenchConfig(encoder_dtype="fp16")
