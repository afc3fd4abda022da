"""Supervised pre-training of a ViT encoder: image classification with cross-entropy, the
paper's supervised baseline (its `sup_imagenet` encoder) at the size of our own MAE encoders.

The ViT is the encoder of an MAE preset (`mvp.pretrain.mae.MAE_PRESETS`: the same widths,
depth, patch and image size, so the two objectives are compared on one architecture) with a
linear head on its class token after the final LayerNorm; the usual augmentation (random
resized crop, horizontal flip), label smoothing, AdamW with warm-up and a cosine decay. The
validation set's top-1 accuracy is measured every epoch without augmentation (resize, centre
crop). What is kept is the encoder, in the encoders' one file format (encoder.safetensors, as
`mvp pretrain train` writes it), read like every frozen encoder: the class token before the final
LayerNorm (`mvp.encoders.frozen`); the head is not part of it.

A run checkpoints at the end of every epoch and resumes from there (`--resume RUN`): tar
streams cannot seek, so an epoch cut short is trained again from its start.

Writes RUN/config.json, metrics.jsonl and metrics.csv (one row per epoch), checkpoint.pt,
encoder.safetensors and summary.json.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader

from mvp.encoders.loading import (
    build_for_spec,
    mae_arch_metadata,
    save_encoder_weights,
    spec_from_metadata,
)
from mvp.machine import machine_info
from mvp.pretrain.data import (
    CROP_SCALES,
    ImageFiles,
    Labels,
    build_dataset,
    collate_labelled,
    eval_transform,
    train_transform,
)
from mvp.pretrain.engine import ENCODER, lr_at, use_bf16
from mvp.pretrain.mae import MAE_PRESETS, build_mae
from mvp.runs import (
    CHECKPOINT,
    CONFIG,
    SUMMARY,
    CheckpointError,
    MetricsLog,
    NonFiniteLossError,
    check_new_run_dir,
    default_run_dir,
    read_checkpoint,
    resume_config,
    save_checkpoint,
    write_json,
)
from mvp.runs.checks import check_numbers
from mvp.runs.lock import FolderLock


@dataclass
class SupervisedConfig:
    """Supervised pre-training of a ViT encoder: classification with cross-entropy."""

    data: tuple[str, ...] = ()
    """Training images: folders, file lists or tar shards (as `mvp pretrain train --data`)."""
    labels: str = ""
    """Class labels: a TSV file with `member` (image file name) and `class` (0..C-1) columns and
    a line for every training and validation image (e.g. Tiny ImageNet's labels.tsv)."""
    val_data: tuple[str, ...] = ()
    """Validation images (labelled in `labels`): top-1 accuracy and loss every epoch."""
    model: Literal["cpu_tiny", "cpu_tiny_p16", "vit_tiny", "vit_small", "vit_base", "vit_large"] = (
        "cpu_tiny"
    )
    """The encoder's size: an MAE preset's encoder (`mvp pretrain train --model`)."""
    image_size: int = 0
    """Image side in pixels (a multiple of the patch size); 0: the preset's."""
    epochs: int = 30
    """Passes over the training images."""
    warmup_epochs: float = 3
    """Linear learning-rate warm-up from 0, in epochs; then a cosine decay to `min_lr`."""
    batch_size: int = 128
    """Images per step."""
    lr: float = 1e-3
    """Learning rate after warm-up (AdamW)."""
    min_lr: float = 1e-5
    """Learning rate at the end of the cosine."""
    weight_decay: float = 0.05
    """AdamW weight decay (none on norms, biases, position embeddings and tokens)."""
    label_smoothing: float = 0.1
    """Cross-entropy label smoothing."""
    crop: Literal["imagenet", "hoi"] = "imagenet"
    """RandomResizedCrop scale preset (imagenet: 0.2-1.0 of the area), then a horizontal flip."""
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    """bf16 autocast; auto as `mvp pretrain train` (small models train faster in fp32 on a
    CPU)."""
    num_workers: int = 2
    """DataLoader worker processes (0 decodes in the training process)."""
    threads: int = 0
    """Torch CPU threads; 0 keeps torch's default."""
    shuffle_buffer: int = 2000
    """Images held to shuffle tar shards across their members."""
    tar_images: int = 0
    """Images in the training tar shards (sets the epoch length); 0 counts them."""
    val_images: int = 0
    """Validation images scored per epoch (the first ones); 0: all of them."""
    seed: int = 0
    """Seed of the initial weights, the data order and the crops."""
    run_dir: str = ""
    """Run folder; default runs/sup-<model>-<time>."""
    resume: str = ""
    """A run folder to continue from its last finished epoch (its config is reused)."""
    tensorboard: bool = True
    """Also log to TensorBoard (run_dir/tb)."""
    progress: bool = True
    """Print a line per epoch."""

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=("epochs", "batch_size", "shuffle_buffer"),
            non_negative=(
                "warmup_epochs",
                "lr",
                "min_lr",
                "weight_decay",
                "num_workers",
                "threads",
                "tar_images",
                "val_images",
                "image_size",
            ),
            ranges={"label_smoothing": (0.0, 0.99)},
        )


class Classifier(nn.Module):
    """A timm ViT encoder and a linear head on its class token after the final LayerNorm."""

    def __init__(self, vit: nn.Module, num_classes: int):
        super().__init__()
        self.vit = vit
        self.head = nn.Linear(vit.embed_dim, num_classes)
        nn.init.zeros_(self.head.bias)
        nn.init.trunc_normal_(self.head.weight, std=0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.vit.forward_features(x)[:, 0])


def _param_groups(model: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        skip = p.ndim < 2 or name.endswith(("cls_token", "pos_embed"))
        (no_decay if skip else decay).append(p)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


class SupervisedTrainer:
    """One process of supervised pre-training (CPU or one GPU)."""

    def __init__(self, cfg: SupervisedConfig, device: str = "auto"):
        target = cfg.resume or cfg.run_dir  # one writer per run folder, before it is read
        self._lock = FolderLock(target, "mvp pretrain supervised") if target else None
        checkpoint = None
        if cfg.resume:
            checkpoint = read_checkpoint(cfg.resume, "supervised")
            names = {f.name for f in dataclasses.fields(SupervisedConfig)}
            saved = SupervisedConfig(
                **{
                    k: tuple(v) if isinstance(v, list) else v
                    for k, v in checkpoint["config"].items()
                    if k in names
                }
            )
            cfg = dataclasses.replace(
                resume_config(saved, cfg, ("threads", "progress", "tensorboard")),
                resume=cfg.resume,
                run_dir=cfg.resume,
            )
        elif cfg.run_dir:
            check_new_run_dir(cfg.run_dir)
        if cfg.model not in MAE_PRESETS:
            raise ValueError(
                f"unknown model '{cfg.model}'; choose one of: {', '.join(MAE_PRESETS)}"
            )
        if cfg.crop not in CROP_SCALES:
            raise ValueError(f"unknown crop '{cfg.crop}'; choose one of: {', '.join(CROP_SCALES)}")
        if not cfg.data:
            raise ValueError("no training images: give --data (folders, file lists or tar shards)")
        if not cfg.labels:
            raise ValueError("no labels: give --labels, a TSV file with member and class columns")
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        if not cfg.run_dir:
            cfg = dataclasses.replace(cfg, run_dir=default_run_dir(f"sup-{cfg.model}"))
            self._lock = FolderLock(cfg.run_dir, "mvp pretrain supervised")
        self.cfg = cfg
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.labels = Labels(cfg.labels)
        # The encoder of the MAE preset at this image size, as the MAE export describes it.
        arch = dataclasses.asdict(build_mae(cfg.model, img_size=cfg.image_size).arch)
        meta = mae_arch_metadata(arch, "supervised classification (mvp pretrain supervised)")
        self.spec = spec_from_metadata(meta, "supervised", ENCODER)
        self.img_size = self.spec.input_size
        torch.manual_seed(cfg.seed)
        self.model = Classifier(build_for_spec(self.spec), self.labels.num_classes).to(self.device)
        self.bf16 = use_bf16(cfg.precision, self.device, MAE_PRESETS[cfg.model].embed_dim)
        self.optimizer = torch.optim.AdamW(
            _param_groups(self.model, cfg.weight_decay), lr=cfg.lr, betas=(0.9, 0.999)
        )
        self.train_set = build_dataset(
            cfg.data,
            "auto",
            train_transform(self.img_size, cfg.crop),
            cfg.seed,
            shuffle_buffer=cfg.shuffle_buffer,
            labels=self.labels,
        )
        if isinstance(self.train_set, ImageFiles):
            images = len(self.train_set)
        else:
            images = cfg.tar_images or self.train_set.count_images()
        workers = max(cfg.num_workers, 1) if not isinstance(self.train_set, ImageFiles) else 1
        self.steps_per_epoch = images // workers // cfg.batch_size * workers
        if self.steps_per_epoch == 0:
            raise ValueError(
                f"{images} training images make no full batch of {cfg.batch_size}; use a "
                "smaller batch or more data"
            )
        self.total_steps = cfg.epochs * self.steps_per_epoch
        self.warmup_steps = round(cfg.warmup_epochs * self.steps_per_epoch)
        self.val_set = (
            build_dataset(
                cfg.val_data,
                "auto",
                eval_transform(self.img_size),
                shuffle_buffer=1,
                labels=self.labels,
            )
            if cfg.val_data
            else None
        )
        self.epoch = 0
        self.step = 0
        self.train_time_s = 0.0
        if checkpoint is not None:
            try:
                self.model.load_state_dict(checkpoint["model"])
            except RuntimeError as err:
                raise CheckpointError(f"checkpoint does not fit this model: {err}") from err
            self.optimizer.load_state_dict(checkpoint["optimizer"])
            self.epoch, self.step = checkpoint["epoch"], checkpoint["step"]
            self.train_time_s = checkpoint.get("train_time_s", 0.0)
        write_json(cfg.run_dir, CONFIG, cfg)

    def _autocast(self) -> Any:
        if not self.bf16:
            return nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16)

    def _loader(self, dataset: Any, shuffle_seed: int | None) -> DataLoader:
        cfg = self.cfg
        sampler = None
        if isinstance(dataset, ImageFiles):
            dataset.set_epoch(self.epoch)
            if shuffle_seed is not None:
                g = torch.Generator().manual_seed(shuffle_seed)
                sampler = torch.randperm(len(dataset), generator=g).tolist()
        else:
            dataset.set_epoch(self.epoch)
        return DataLoader(
            dataset,
            batch_size=cfg.batch_size,
            sampler=sampler,
            num_workers=cfg.num_workers,
            collate_fn=collate_labelled,
            drop_last=shuffle_seed is not None,
        )

    @torch.no_grad()
    def evaluate(self) -> dict[str, float] | None:
        """Top-1 accuracy and mean cross-entropy (no smoothing) on the validation images."""
        if self.val_set is None:
            return None
        self.model.eval()
        correct, loss, count = 0, 0.0, 0
        for imgs, labels, _ in self._loader(self.val_set, None):
            if self.cfg.val_images and count >= self.cfg.val_images:
                break
            imgs, labels = imgs.to(self.device), labels.to(self.device)
            with self._autocast():
                logits = self.model(imgs).float()
            loss += float(F.cross_entropy(logits, labels, reduction="sum"))
            correct += int((logits.argmax(1) == labels).sum())
            count += len(labels)
        self.model.train()
        return {"val_top1": correct / max(count, 1), "val_loss": loss / max(count, 1)}

    def save(self) -> None:
        payload = {
            "config": dataclasses.asdict(self.cfg),
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "epoch": self.epoch,
            "step": self.step,
            "train_time_s": self.train_time_s,
        }
        save_checkpoint(os.path.join(self.cfg.run_dir, CHECKPOINT), payload, "supervised")
        save_encoder_weights(
            os.path.join(self.cfg.run_dir, ENCODER),
            self.model.vit.state_dict(),
            self.spec,
            objective="supervised classification",
            mae_preset=self.cfg.model,
            classes=self.labels.num_classes,
            epoch=self.epoch,
            source="mvp pretrain supervised",
        )

    def train(self, until_epoch: int | None = None) -> dict[str, Any]:
        cfg = self.cfg
        stop = cfg.epochs if until_epoch is None else min(until_epoch, cfg.epochs)
        resume_from = (self.epoch, self.epoch) if cfg.resume else None
        log = MetricsLog(cfg.run_dir, "epoch", "epoch", cfg.tensorboard, resume_from)
        row: dict[str, Any] = {}
        try:
            while self.epoch < stop:
                start = time.perf_counter()
                total, seen, correct, steps, lr = 0.0, 0, 0, 0, 0.0
                for imgs, labels, _ in self._loader(self.train_set, cfg.seed * 1000 + self.epoch):
                    if steps == self.steps_per_epoch:
                        break
                    lr = lr_at(self.step, cfg.lr, cfg.min_lr, self.warmup_steps, self.total_steps)
                    for group in self.optimizer.param_groups:
                        group["lr"] = lr
                    imgs, labels = imgs.to(self.device), labels.to(self.device)
                    with self._autocast():
                        logits = self.model(imgs).float()
                    loss = F.cross_entropy(logits, labels, label_smoothing=cfg.label_smoothing)
                    if not math.isfinite(loss.item()):
                        raise NonFiniteLossError(
                            f"non-finite loss at step {self.step} (epoch {self.epoch}); the "
                            f"last finished epoch's checkpoint is intact ({cfg.run_dir}). Lower "
                            "--lr or try --precision fp32"
                        )
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    self.optimizer.step()
                    self.step += 1
                    steps += 1
                    total += loss.item() * len(labels)
                    seen += len(labels)
                    correct += int((logits.argmax(1) == labels).sum())
                if steps == 0:
                    raise ValueError(
                        f"epoch {self.epoch} gave no full batch of {cfg.batch_size} images; "
                        "use a smaller batch, more data or fewer --num-workers"
                    )
                self.epoch += 1
                self.train_time_s += time.perf_counter() - start
                row = {
                    "epoch": self.epoch,
                    "step": self.step,
                    "loss": total / max(seen, 1),
                    "train_top1": correct / max(seen, 1),
                    "lr": lr,
                    "images_per_s": seen / (time.perf_counter() - start),
                    **(self.evaluate() or {}),
                    "time": self.train_time_s,
                }
                log.log(row)
                self.save()
                if cfg.progress:
                    print(
                        f"epoch {self.epoch}/{cfg.epochs}: loss {row['loss']:.3f}"
                        + (f", val top-1 {row['val_top1']:.3f}" if "val_top1" in row else ""),
                        file=sys.stderr,
                        flush=True,
                    )
        finally:
            log.close()
        summary = {
            "model": cfg.model,
            "objective": "supervised classification",
            "image_size": self.img_size,
            "classes": self.labels.num_classes,
            "epochs": self.epoch,
            "steps": self.step,
            "final_loss": row.get("loss"),
            "final_train_top1": row.get("train_top1"),
            "final_val_top1": row.get("val_top1"),
            "final_val_loss": row.get("val_loss"),
            "precision": "bf16" if self.bf16 else "fp32",
            "wall_clock_s": self.train_time_s,
            "run_dir": cfg.run_dir,
            "machine": machine_info(self.device),
        }
        write_json(cfg.run_dir, SUMMARY, summary)
        if self._lock is not None:
            self._lock.release()
        return summary


def pretrain_supervised(cfg: SupervisedConfig) -> dict[str, Any]:
    """Train to the end of the schedule; returns the summary."""
    return SupervisedTrainer(cfg).train()
