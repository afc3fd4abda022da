"""The pre-training loop: schedule, optimizer groups, resume, non-finite stop, bad images, the
encoder export, the commands, and two processes through torchrun."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import tarfile

import numpy as np
import pytest
import torch
from conftest import write_corrupt
from PIL import Image
from safetensors.torch import load_file
from timm.models.vision_transformer import VisionTransformer

from mvp.cli import main
from mvp.encoders import read_encoder_metadata
from mvp.pretrain.data import make_synthetic_images
from mvp.pretrain.engine import (
    PretrainConfig,
    Pretrainer,
    lr_at,
    param_groups,
    use_bf16,
)
from mvp.pretrain.mae import build_mae
from mvp.runs import NonFiniteLossError
from mvp.runs.checkpoint import load_checkpoint


def tiny_config(data: pathlib.Path, run_dir: pathlib.Path, **kwargs) -> PretrainConfig:
    base = dict(
        data=(str(data),),
        model="cpu_tiny",
        batch_size=4,
        epochs=1,
        warmup_epochs=0,
        precision="fp32",
        device="cpu",
        num_workers=0,
        run_dir=str(run_dir),
        log_every=1,
        progress=False,
    )
    return PretrainConfig(**{**base, **kwargs})


def rows(run_dir: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_learning_rate_scales_with_the_batch_and_follows_warmup_then_cosine() -> None:
    cfg = PretrainConfig(batch_size=64, accum_iter=2)
    assert cfg.eff_batch(4) == 512
    assert cfg.base_lr(4) == pytest.approx(1.5e-4 * 512 / 256)
    assert PretrainConfig(lr=1e-3).base_lr(8) == 1e-3
    lrs = [lr_at(s, 1.0, 0.1, 10, 110) for s in range(111)]
    assert lrs[0] == 0 and lrs[5] == pytest.approx(0.5) and lrs[10] == pytest.approx(1.0)
    assert lrs[60] == pytest.approx(0.55) and lrs[110] == pytest.approx(0.1)
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:], strict=False))


def test_no_weight_decay_on_norms_biases_and_tokens() -> None:
    model = build_mae("cpu_tiny")
    no_decay, decay = param_groups(model, 0.05)
    assert (no_decay["weight_decay"], decay["weight_decay"]) == (0.0, 0.05)
    names = {id(p): n for n, p in model.named_parameters()}
    skipped = {names[id(p)] for p in no_decay["params"]}
    decayed = {names[id(p)] for p in decay["params"]}
    assert {"cls_token", "mask_token", "norm.weight", "blocks.0.attn.qkv.bias"} <= skipped
    assert {"blocks.0.attn.qkv.weight", "patch_embed.proj.weight", "decoder_pred.weight"} <= decayed
    assert all(p.ndim >= 2 for p in decay["params"])
    # The fixed position embeddings are not optimised at all.
    assert "pos_embed" not in skipped | decayed and "decoder_pos_embed" not in skipped | decayed


def test_bf16_auto() -> None:
    assert use_bf16("bf16", torch.device("cpu")) and not use_bf16("fp32", torch.device("cpu"))
    flags = pathlib.Path("/proc/cpuinfo").read_text()
    native = "avx512_bf16" in flags or "amx_bf16" in flags
    assert use_bf16("auto", torch.device("cpu")) == native
    # On a CPU, auto keeps small models in fp32 (they train faster there) and wide ones in bf16.
    assert use_bf16("auto", torch.device("cpu"), width=384) == native
    assert not use_bf16("auto", torch.device("cpu"), width=128)
    assert use_bf16("bf16", torch.device("cpu"), width=128)


def test_resume_reproduces_the_uninterrupted_run(images: pathlib.Path, tmp_path) -> None:
    # 16 images / batch 4 = 4 steps an epoch; 6 steps cross an epoch boundary after the resume.
    full = Pretrainer(tiny_config(images, tmp_path / "full", steps=6))
    full.train()
    part = Pretrainer(tiny_config(images, tmp_path / "part", steps=6))
    part.train(until_step=2)
    assert load_checkpoint(tmp_path / "part" / "checkpoint.pt", "mae")["step"] == 2
    # A kill after the checkpoint: rows of steps the resumed run logs again, a half-written line.
    with open(tmp_path / "part" / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 3, "loss": 9.0}) + '\n{"step": 4, "lo')
    resumed = Pretrainer(PretrainConfig(resume=str(tmp_path / "part"), progress=False))
    assert resumed.step == 2 and resumed.cfg.steps == 6
    resumed.train()
    expected = [r["loss"] for r in rows(tmp_path / "full")]
    got = [r["loss"] for r in rows(tmp_path / "part")]
    assert [r["step"] for r in rows(tmp_path / "part")] == [1, 2, 3, 4, 5, 6]
    assert len(expected) == len(got) == 6
    assert got == expected  # the same masks, crops, order and optimizer state: bit for bit
    assert expected[0] != expected[1]
    for k, v in full.model.state_dict().items():
        assert torch.equal(v, resumed.model.state_dict()[k]), k


def test_tar_shards_train_and_resume_like_an_uninterrupted_run(
    images: pathlib.Path, tmp_path
) -> None:
    shards = tmp_path / "shards"
    shards.mkdir()
    files = sorted(images.rglob("*.jpg"))
    for s in range(3):
        with tarfile.open(shards / f"shard-{s}.tar", "w") as tar:
            for i, f in enumerate(files[s::3]):
                tar.add(f, arcname=f"{s}-{i:03d}.jpg")
    cfg = dict(steps=6, shuffle_buffer=4, num_workers=1)
    full = Pretrainer(tiny_config(shards, tmp_path / "full", **cfg))
    assert full.steps_per_epoch == 4  # 16 images in the tar headers, batch 4
    full.train()
    part = Pretrainer(tiny_config(shards, tmp_path / "part", **cfg))
    part.train(until_step=3)
    Pretrainer(PretrainConfig(resume=str(tmp_path / "part"), progress=False)).train()
    assert [r["loss"] for r in rows(tmp_path / "part")] == [
        r["loss"] for r in rows(tmp_path / "full")
    ]


def test_non_finite_loss_stops_and_keeps_the_checkpoint(images: pathlib.Path, tmp_path) -> None:
    run = tmp_path / "run"
    trainer = Pretrainer(tiny_config(images, run, steps=8, checkpoint_every=2))
    trainer.train(until_step=3)  # checkpoints at steps 2 and 3
    ckpt = run / "checkpoint.pt"
    digest = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    with torch.no_grad():
        trainer.model.blocks[0].norm1.weight.fill_(float("nan"))
    with pytest.raises(NonFiniteLossError, match="last good checkpoint is intact: step 3"):
        trainer.train()
    assert hashlib.sha256(ckpt.read_bytes()).hexdigest() == digest
    assert load_checkpoint(ckpt, "mae")["step"] == 3
    assert torch.isfinite(load_file(run / "encoder.safetensors")["blocks.0.norm1.weight"]).all()


def test_gradient_accumulation_counts_images(images: pathlib.Path, tmp_path) -> None:
    trainer = Pretrainer(tiny_config(images, tmp_path / "run", accum_iter=2, epochs=2))
    assert trainer.steps_per_epoch == 2 and trainer.total_steps == 4
    assert trainer.base_lr == pytest.approx(1.5e-4 * 8 / 256)
    summary = trainer.train()
    assert summary["steps"] == 4 and summary["images_seen"] == 32 and summary["epoch"] == 2


def test_cli_run_with_unreadable_images_then_figure(images: pathlib.Path, tmp_path, capsys) -> None:
    data = tmp_path / "data"
    data.mkdir()
    for p in sorted(images.rglob("*.jpg"))[:8]:
        (data / p.name).write_bytes(p.read_bytes())
    bad = write_corrupt(data / "bad")
    run = tmp_path / "run"
    args = ["pretrain", "train", "--data", str(data), "--model", "cpu_tiny", "--batch-size", "5"]
    args += ["--epochs", "2", "--warmup-epochs", "1", "--num-workers", "1", "--precision", "fp32"]
    main([*args, "--run-dir", str(run), "--log-every", "1", "--no-progress", "--threads", "1"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    # 10 files, 8 readable, the 2 bad ones last: index 8 meets both (the next file stands in),
    # index 9 the second one; so 3 failures an epoch.
    assert summary["steps"] == 4 and summary["bad_images"] == 6 and summary["bad_files"] == 2
    assert rows(run)[-1]["bad_images"] == 6
    logged = (run / "bad_images.txt").read_text().splitlines()
    assert sorted(line.split("\t")[0] for line in logged) == sorted(bad)
    assert "skipping unreadable" in captured.err

    # The exported encoder is a timm ViT, strictly.
    weights = load_file(run / "encoder.safetensors")
    meta = read_encoder_metadata(run / "encoder.safetensors")
    assert meta["step"] == 4 and meta["img_size"] == 64 and meta["std"] == [0.229, 0.224, 0.225]
    vit = VisionTransformer(
        img_size=meta["img_size"],
        patch_size=meta["patch_size"],
        embed_dim=meta["embed_dim"],
        depth=meta["depth"],
        num_heads=meta["num_heads"],
        num_classes=0,
    )
    vit.load_state_dict(weights, strict=True)
    # ... and a frozen encoder for the controllers, by path alone.
    from mvp.encoders import load_encoder

    encoder = load_encoder(run / "encoder.safetensors")
    assert encoder.load_report.loaded == len(weights) and not encoder.load_report.ignored
    assert encoder(torch.zeros(2, 3, 64, 64, dtype=torch.uint8)).shape == (2, 128)
    # The run's checkpoint.pt records the architecture: loaded as an encoder, it has the MAE's
    # head count (not a guess from the weights) and gives the exported encoder's features.
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from_checkpoint = load_encoder(run / "checkpoint.pt")
    assert from_checkpoint.vit.blocks[0].attn.num_heads == meta["num_heads"] == 4
    images = torch.randint(0, 255, (2, 3, 64, 64), dtype=torch.uint8)
    torch.testing.assert_close(from_checkpoint(images), encoder(images))

    fig = tmp_path / "fig.png"
    main(["pretrain", "visualize", "--run", str(run), "--images", str(data), "--out", str(fig)])
    # 8 images as 4 rows of 2 triplets of 160-px cells, under a 20-px header.
    img = np.asarray(Image.open(fig).convert("RGB")).astype(int)
    assert img.shape == (20 + 4 * 160 + 3 * 4, 2 * (3 * 160 + 2 * 4) + 16, 3)
    masked, recon, original = (img[20:180, k * 164 : k * 164 + 160] for k in range(3))
    grey = (np.abs(masked - 128) <= 1).all(-1)
    assert 0.6 < grey.mean() < 0.9  # 75 % of the patches are removed
    assert (masked[~grey] == original[~grey]).mean() > 0.95  # the rest is the image
    assert np.abs(recon - original).mean() > 1
    with pytest.raises(SystemExit):
        main(["pretrain", "train", "--resume", str(tmp_path / "nothing")])


def test_two_processes_keep_identical_parameters(images: pathlib.Path, tmp_path, torchrun) -> None:
    shards = tmp_path / "shards"
    shards.mkdir()
    files = sorted(images.rglob("*.jpg"))
    for s, part in enumerate((files[:6], files[6:11], files[11:])):
        with tarfile.open(shards / f"shard-{s}.tar", "w") as tar:
            for i, f in enumerate(part):
                tar.add(f, arcname=f"{s}-{i:03d}.jpg")
    worker = os.path.join(os.path.dirname(__file__), "ddp_worker.py")
    torchrun(worker, str(images), str(shards), str(tmp_path))
    for name in ("folder", "tar"):
        p0 = torch.load(tmp_path / f"{name}_params_0.pt", weights_only=True)
        p1 = torch.load(tmp_path / f"{name}_params_1.pt", weights_only=True)
        first = torch.load(tmp_path / f"{name}_initial_0.pt", weights_only=True)
        assert p0.keys() == p1.keys()
        for k in p0:
            assert torch.equal(p0[k], p1[k]), (name, k)
        assert any(not torch.equal(first[k], p0[k]) for k in p0)  # the updates changed them
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["world_size"] == 2 and summary["eff_batch"] == 8
        assert summary["steps"] == 4
        assert not (tmp_path / name / "rank1").exists()
    # 16 images over 2 ranks, batch 4: 2 steps an epoch, 2 epochs.
    assert json.loads((tmp_path / "folder" / "summary.json").read_text())["images_seen"] == 32
    # One rank holds a single 5- or 6-image shard: every pass over the shards ends after 1 step,
    # so the 4 steps are 3 whole passes and the start of a 4th.
    assert json.loads((tmp_path / "tar" / "summary.json").read_text())["data_passes"] == 3


def test_tar_shards_too_few_for_a_batch_per_worker_are_refused(
    images: pathlib.Path, tmp_path
) -> None:
    """Each data-loader worker batches its own part of a tar stream and drops its partial last
    batch: 16 images in 2 workers make no batch of 16 (it looped over empty epochs before)."""
    shards = tmp_path / "shards"
    shards.mkdir()
    with tarfile.open(shards / "shard-0.tar", "w") as tar:
        for i, f in enumerate(sorted(images.rglob("*.jpg"))):
            tar.add(f, arcname=f"{i:03d}.jpg")
    with pytest.raises(ValueError, match="in 2 data-loader workers make no full step.*num-workers"):
        Pretrainer(tiny_config(shards, tmp_path / "run", batch_size=16, num_workers=2))
    two = Pretrainer(tiny_config(shards, tmp_path / "ok", batch_size=4, num_workers=2, steps=2))
    assert two.steps_per_epoch == 4  # 8 images per worker: 2 batches each
    assert two.train()["steps"] == 2


def test_image_size_sets_the_token_count_through_to_the_frozen_encoder(
    images: pathlib.Path, tmp_path
) -> None:
    from mvp.encoders import load_encoder

    run = tmp_path / "run32"
    summary = Pretrainer(tiny_config(images, run, image_size=32, steps=2)).train()
    assert summary["image_size"] == 32
    meta = read_encoder_metadata(run / "encoder.safetensors")
    assert (meta["img_size"], meta["patch_size"]) == (32, 8)
    encoder = load_encoder(run / "encoder.safetensors")
    assert encoder.image_size == 32 and encoder.vit.patch_embed.num_patches == 16
    assert encoder(torch.zeros(2, 3, 32, 32, dtype=torch.uint8)).shape == (2, 128)
    # The preset's own size when not given, and a size the patches do not tile is refused.
    assert build_mae("cpu_tiny").arch.img_size == 64
    with pytest.raises(ValueError, match="not a multiple of cpu_tiny's patch size 8"):
        Pretrainer(tiny_config(images, tmp_path / "bad", image_size=36))


def test_held_out_loss_is_logged_with_fixed_masks_and_leaves_training_as_it_was(
    images: pathlib.Path, tmp_path
) -> None:
    held = tmp_path / "held"
    make_synthetic_images(held, 6, 64, seed=5)
    plain = Pretrainer(tiny_config(images, tmp_path / "plain", steps=4))
    plain.train()
    scored = Pretrainer(
        tiny_config(images, tmp_path / "scored", steps=4, val_data=(str(held),), val_every=2)
    )
    assert scored.held_out is not None and scored.held_out.shape == (6, 3, 64, 64)
    before = scored.held_out_loss()
    assert before == scored.held_out_loss()  # the same masks every time
    summary = scored.train()
    got = rows(tmp_path / "scored")
    # Scored at steps 2 and 4 (the end); the rows between carry the key, empty.
    assert [r["val_loss"] is not None for r in got] == [False, True, False, True]
    assert summary["final_val_loss"] == got[-1]["val_loss"] != before
    assert summary["val_images"] == 6
    # Scoring draws its own masks: the training losses are those of a run without it.
    assert [r["loss"] for r in got] == [r["loss"] for r in rows(tmp_path / "plain")]
    header = (tmp_path / "scored" / "metrics.csv").read_text().splitlines()[0]
    assert "val_loss" in header.split(",")


def test_held_out_images_come_in_order_and_are_counted(images: pathlib.Path) -> None:
    from mvp.pretrain.data import held_out_images

    first = held_out_images([str(images)], 32, 3)
    assert first.shape == (3, 3, 32, 32)
    assert torch.equal(first, held_out_images([str(images)], 32, 5)[:3])
    assert len(held_out_images([str(images)], 32, 100)) == 16  # all there are


TINY_IMAGENET = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "tiny-imagenet"


@pytest.mark.skipif(
    not (TINY_IMAGENET / "val-0000.tar").exists(),
    reason=f"the real photographs are not here ({TINY_IMAGENET}: Tiny ImageNet shards)",
)
def test_real_photograph_shards_train_with_the_validation_shard_held_out(tmp_path) -> None:
    # The shards as they are: JPEG members, ~3 % greyscale (read as RGB).
    cfg = tiny_config(
        pathlib.Path(TINY_IMAGENET / "train-0000.tar"),
        tmp_path / "run",
        steps=2,
        batch_size=8,
        tar_images=10_100,
        val_data=(str(TINY_IMAGENET / "val-0000.tar"),),
        val_images=64,
        val_every=2,
    )
    trainer = Pretrainer(cfg)
    assert trainer.held_out.shape == (64, 3, 64, 64)
    summary = trainer.train()
    assert summary["bad_images"] == 0
    assert np.isfinite(summary["final_loss"]) and np.isfinite(summary["final_val_loss"])
