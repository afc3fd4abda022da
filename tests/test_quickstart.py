"""The README's main command, at a tiny budget: every stage runs and the report is written."""

from __future__ import annotations

import pytest

from mvp.cli import main


def test_quickstart_tiny(tmp_path, capsys) -> None:
    out = tmp_path / "qs"
    main(
        [
            "quickstart",
            "--out",
            str(out),
            "--frames",
            "128",
            "--pretrain-steps",
            "3",
            "--num-envs",
            "4",
            "--iterations",
            "1",
            "--eval-episodes",
            "4",
            "--no-progress",
        ]
    )
    report = (out / "report.md").read_text()
    assert "success rate" in report and "in-domain" in report
    for name in (
        "success_curve.png",
        "reconstructions.png",
        "ppo/eval.mp4",
        "ppo/eval.json",
        "mae/encoder.safetensors",
        "frames/manifest.json",
        "heldout/shard-00000.tar",
    ):
        assert (out / name).stat().st_size > 0, name
    # Run again into the same folder: refused before any stage, the first one's files untouched.
    before = (out / "ppo" / "eval.json").read_bytes()
    with pytest.raises(SystemExit) as exit_info:
        main(["quickstart", "--out", str(out), "--no-progress"])
    assert exit_info.value.code == 1
    assert "already holds a quick start" in capsys.readouterr().err
    assert (out / "ppo" / "eval.json").read_bytes() == before


def test_quickstart_checks_its_stages_settings_before_the_first(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["quickstart", "--out", str(tmp_path / "qs"), "--frames", "64"])
    assert exit_.value.code == 2  # refused at parse time: nothing collected
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())  # (tyro boxes it)
    assert "--frames 64 is too few for pre-training's batches" in err and "at least 128" in err
    assert not (tmp_path / "qs").exists()


def test_quickstart_with_a_released_encoder_skips_the_pretraining_stages(tmp_path, capsys) -> None:
    out = tmp_path / "qs"
    main(
        [
            "quickstart",
            "--out",
            str(out),
            "--encoder",
            "vit_patch8.mae_pixmc_cpu_tiny",
            "--num-envs",
            "4",
            "--iterations",
            "1",
            "--eval-episodes",
            "4",
            "--no-progress",
        ]
    )
    report = (out / "report.md").read_text()
    assert "the released encoder `vit_patch8.mae_pixmc_cpu_tiny`" in report
    assert "from 64 x 64 wrist-camera pixels" in report and "reconstructions" not in report
    assert (out / "ppo" / "eval.json").stat().st_size > 0
    assert not (out / "frames").exists() and not (out / "mae").exists()
    config = (out / "ppo" / "config.json").read_text()
    assert '"encoder": "vit_patch8.mae_pixmc_cpu_tiny"' in config
    with pytest.raises(SystemExit) as exit_:
        main(["quickstart", "--out", str(tmp_path / "q2"), "--encoder", "vit_nope"])
    assert exit_.value.code == 2
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())
    assert "--encoder 'vit_nope' is no registered encoder; the released ones" in err
    assert "vit_patch16.mae_pixmc_cpu_tiny_128" in err
