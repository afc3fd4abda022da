"""Supervised pre-training (mvp pretrain supervised): labels joined by file name, a run that
learns, resumes exactly from an epoch's checkpoint, and leaves an encoder file that loads like
every frozen encoder; clear errors for labels that do not fit."""

from __future__ import annotations

import json
import pathlib
import tarfile

import pytest
import torch

from mvp.cli import main
from mvp.encoders import load_vit, read_encoder_metadata
from mvp.pretrain.data import Labels
from mvp.pretrain.supervised import SupervisedConfig, SupervisedTrainer


@pytest.fixture(scope="module")
def labelled(tmp_path_factory) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path]:
    """Two classes a ViT can tell apart at once (dark and bright images), 32 training images in
    two tar shards, 8 validation images in a folder, and their labels file."""
    from PIL import Image

    root = tmp_path_factory.mktemp("labelled")
    lines = ["shard\tmember\twnid\tclass"]
    rng = torch.Generator().manual_seed(0)

    def image(label: int) -> Image.Image:
        base = 40 if label == 0 else 210
        noise = torch.randint(-30, 30, (32, 32, 3), generator=rng)
        return Image.fromarray((base + noise).clamp(0, 255).to(torch.uint8).numpy())

    shards = root / "train"
    shards.mkdir()
    for s in range(2):
        with tarfile.open(shards / f"train-{s}.tar", "w") as tar:
            for i in range(16):
                name, label = f"s{s}_{i}.png", i % 2
                path = root / name
                image(label).save(path)
                tar.add(path, arcname=name)
                path.unlink()
                lines.append(f"train-{s}.tar\t{name}\tw{label}\t{label}")
    val = root / "val"
    val.mkdir()
    for i in range(8):
        image(i % 2).save(val / f"val_{i}.png")
        lines.append(f"val.tar\tval_{i}.png\tw{i % 2}\t{i % 2}")
    labels = root / "labels.tsv"
    labels.write_text("\n".join(lines) + "\n")
    return shards, val, labels


def config(labelled, run_dir: pathlib.Path, **kwargs) -> SupervisedConfig:
    shards, val, labels = labelled
    base = dict(
        data=(str(shards),),
        labels=str(labels),
        val_data=(str(val),),
        model="cpu_tiny",
        image_size=32,
        epochs=4,
        warmup_epochs=0,
        batch_size=8,
        lr=2e-3,
        num_workers=0,
        shuffle_buffer=8,
        precision="fp32",
        run_dir=str(run_dir),
        progress=False,
        tensorboard=False,
    )
    return SupervisedConfig(**{**base, **kwargs})


def rows(run_dir: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_a_run_learns_resumes_exactly_and_leaves_an_encoder_that_loads(labelled, tmp_path) -> None:
    full = SupervisedTrainer(config(labelled, tmp_path / "full"), device="cpu")
    assert full.steps_per_epoch == 4 and full.labels.num_classes == 2
    summary = full.train()
    assert summary["epochs"] == 4 and summary["steps"] == 16
    assert summary["final_val_top1"] == 1.0  # dark against bright
    part = SupervisedTrainer(config(labelled, tmp_path / "part"), device="cpu")
    part.train(until_epoch=2)
    resumed = SupervisedTrainer(
        SupervisedConfig(resume=str(tmp_path / "part"), progress=False), device="cpu"
    )
    assert resumed.epoch == 2
    resumed.train()
    assert [r["loss"] for r in rows(tmp_path / "part")] == [
        r["loss"] for r in rows(tmp_path / "full")
    ]
    for k, v in full.model.state_dict().items():
        assert torch.equal(v, resumed.model.state_dict()[k]), k
    # The encoder file: the classifier's ViT without its head, read like any frozen encoder.
    path = tmp_path / "full" / "encoder.safetensors"
    vit, spec, _ = load_vit(path)
    assert spec.input_size == 32 and vit.patch_embed.patch_size == (8, 8)
    for k, v in vit.state_dict().items():
        assert torch.equal(v, full.model.vit.state_dict()[k]), k
    meta = read_encoder_metadata(path)
    assert meta["objective"] == "supervised classification" and meta["classes"] == 2


def test_the_command_runs_and_bad_labels_are_clear_errors(labelled, tmp_path, capsys) -> None:
    shards, val, labels = labelled
    main(
        [
            "pretrain", "supervised", "--data", str(shards), "--labels", str(labels),
            "--model", "cpu_tiny", "--image-size", "32", "--epochs", "1", "--batch-size", "8",
            "--num-workers", "0", "--run-dir", str(tmp_path / "cli"), "--no-progress",
        ]
    )  # fmt: skip
    assert json.loads(capsys.readouterr().out)["epochs"] == 1
    wrong = tmp_path / "wrong.tsv"
    wrong.write_text("file\tlabel\na.png\t0\n")
    with pytest.raises(ValueError, match="needs a header line with tab-separated 'member' and"):
        Labels(wrong)
    wrong.write_text("member\tclass\na.png\tcat\n")
    with pytest.raises(ValueError, match="line 2: class 'cat' is not an integer"):
        Labels(wrong)
    with pytest.raises(FileNotFoundError, match="cannot read the labels file"):
        Labels(tmp_path / "absent.tsv")
    few = tmp_path / "few.tsv"
    few.write_text("member\tclass\ns0_0.png\t0\n")
    with pytest.raises(
        KeyError, match=r"has no label for .*train-.\.tar/s.*labels and images must come"
    ):
        SupervisedTrainer(config(labelled, tmp_path / "few", labels=str(few)), device="cpu").train()
    with pytest.raises(SystemExit):
        main(["pretrain", "supervised", "--data", str(shards), "--run-dir", str(tmp_path / "x")])
    assert "no labels: give --labels" in capsys.readouterr().err
