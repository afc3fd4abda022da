"""The MAE pre-training loop: data, AdamW with a per-iteration schedule, bf16, checkpoints, resume,
data parallel through torchrun, logs."""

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
import torch.distributed as dist
from torch.utils.data import DataLoader

from mvp.encoders.frozen import bf16_native
from mvp.machine import machine_info
from mvp.pretrain.data import (
    CROP_SCALES,
    DataKind,
    EpochSampler,
    ImageFiles,
    build_dataset,
    collate,
    held_out_images,
    stable_seed,
    train_transform,
)
from mvp.pretrain.mae import MAE_PRESETS, MaskedAutoencoderViT, build_mae, save_encoder
from mvp.runs import (
    CHECKPOINT,
    CONFIG,
    SUMMARY,
    CheckpointError,
    MetricsLog,
    NonFiniteLossError,
    RunFolderError,
    check_new_run_dir,
    choose_device,
    default_run_dir,
    progress_bar,
    read_checkpoint,
    resume_config,
    save_checkpoint,
    write_json,
)
from mvp.runs.checks import check_numbers
from mvp.runs.lock import rank0_lock
from mvp.runs.metrics import last_row as metrics_row

ENCODER = "encoder.safetensors"


@dataclass
class PretrainConfig:
    """MAE pre-training of a ViT encoder (He et al.; the recipe MVP used)."""

    data: tuple[str, ...] = ()
    """Image sources: folders (searched recursively), text files listing image paths, or tar
    shards (a .tar file, a folder of them, or a glob). Folders and lists may be mixed; several
    folders or globs of shards (photographs and in-domain frames, say) are read side by side,
    mixed through each epoch in proportion to their sizes (docs/pretrain.md)."""
    data_kind: DataKind = "auto"
    """How to read `data`; auto: .tar/glob/folder with .tar files = tar, other file = list."""
    crop: Literal["imagenet", "hoi"] = "imagenet"
    """RandomResizedCrop scale preset: imagenet 0.2-1.0, hoi 0.1-0.75 (MVP's HOI frames)."""
    model: Literal["cpu_tiny", "cpu_tiny_p16", "vit_tiny", "vit_small", "vit_base", "vit_large"] = (
        "vit_small"
    )
    """Size: cpu_tiny (64 px, patch 8, 128 x 4, decoder 64 x 2; minutes on a CPU), cpu_tiny_p16
    (the same at 128 px with patch 16: the same 64 tokens), vit_tiny
    (ViT-Ti/16 at 64 px: 192 x 12, 3 heads, decoder 128 x 4), or ViT-S/B/L/16 at 224 px with the
    paper's decoder (512 x 8 x 16 heads)."""
    image_size: int = 0
    """Image side in pixels, a multiple of the model's patch size; 0: the model's (cpu_tiny and
    vit_tiny 64, the others 224). Fewer pixels, fewer tokens: cpu_tiny at 32 px has 16 patches,
    and its encoder runs about 4x faster than at 64 (docs/pretrain.md)."""
    mask_ratio: float = 0.75
    """Fraction of patches removed from every image."""
    norm_pix_loss: bool = True
    """Predict each patch normalised by its own mean and variance."""
    batch_size: int = 64
    """Images per process per iteration (MAE: 64 per GPU)."""
    accum_iter: int = 1
    """Iterations whose gradients are summed into one optimizer step."""
    epochs: int = 800
    """Passes over the data; the schedule spans them (unless `steps` is set)."""
    warmup_epochs: float = 40
    """Linear learning-rate warm-up from 0, in epochs; then a cosine decay to `min_lr`."""
    steps: int = 0
    """Total optimizer steps, overriding `epochs` (for short runs)."""
    blr: float = 1.5e-4
    """Base learning rate: lr = blr x effective batch / 256."""
    lr: float = 0.0
    """Absolute learning rate; 0 derives it from `blr`."""
    min_lr: float = 0.0
    """Learning rate at the end of the cosine."""
    weight_decay: float = 0.05
    """AdamW weight decay (none on norms, biases, position embeddings and tokens)."""
    betas: tuple[float, float] = (0.9, 0.95)
    """AdamW betas."""
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    """bf16 autocast; auto: on where the hardware has bf16 (CUDA, or a CPU with AVX512-BF16/AMX
    for models of width >= 256: on a CPU the small ones train faster in fp32)."""
    device: str = "auto"
    """Torch device; auto: cuda if available, else cpu (`cuda` uses the rank's local GPU)."""
    num_workers: int = 2
    """DataLoader worker processes per rank (0 decodes in the training process). With tar shards
    each worker reads its own shards, so the count changes the data order."""
    threads: int = 0
    """Torch CPU threads per process; 0 keeps torch's default. On a busy CPU, 1 can be several
    times faster than 2 (threads that wait for each other are descheduled)."""
    shuffle_buffer: int = 1000
    """Images held to shuffle tar shards across their members."""
    tar_images: int = 0
    """Images in the tar shards (sets the epoch length); 0 counts them from the tar headers."""
    val_data: tuple[str, ...] = ()
    """Held-out images (sources as for `data`, e.g. a validation shard): their MAE loss, with
    fixed masks and no augmentation (resize, centre crop), is logged as `val_loss` every
    `val_every` steps, so that one can see when training stops paying. None of them is trained
    on; give other images than `data`."""
    val_images: int = 1000
    """How many of the held-out images to score (the first ones, in their order)."""
    val_every: int = 250
    """Optimizer steps between held-out losses (and one at the end); rounded up to a multiple
    of `log_every`, since the loss is logged in a metrics row."""
    seed: int = 0
    """Seed of the initial weights, the data order, the crops and the masks."""
    run_dir: str = ""
    """Run folder; default runs/mae-<model>-<time>."""
    resume: str = ""
    """A run folder to continue from its checkpoint; its config is reused (only `device`,
    `threads` and `progress` come from this command: the worker count is part of the order in
    which tar shards are read)."""
    checkpoint_every: int = 500
    """Optimizer steps between checkpoints (one is always written at the end)."""
    log_every: int = 20
    """Optimizer steps between log rows in metrics.jsonl and metrics.csv."""
    tensorboard: bool = True
    """Also log to TensorBoard (run_dir/tb)."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=(
                "batch_size",
                "accum_iter",
                "epochs",
                "shuffle_buffer",
                "checkpoint_every",
                "log_every",
                "val_images",
                "val_every",
            ),
            non_negative=(
                "warmup_epochs",
                "steps",
                "blr",
                "lr",
                "min_lr",
                "weight_decay",
                "num_workers",
                "threads",
                "tar_images",
                "image_size",
            ),
            ranges={"mask_ratio": (0.0, 0.99)},
        )

    def base_lr(self, world_size: int) -> float:
        """The learning rate after warm-up for this many processes."""
        return self.lr or self.blr * self.eff_batch(world_size) / 256

    def eff_batch(self, world_size: int) -> int:
        return self.batch_size * self.accum_iter * world_size


def config_from_dict(d: dict[str, Any]) -> PretrainConfig:
    names = {f.name for f in dataclasses.fields(PretrainConfig)}
    d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
    return PretrainConfig(**d)


def lr_at(step: int, base_lr: float, min_lr: float, warmup_steps: int, total_steps: int) -> float:
    """Linear warm-up from 0, then half a cosine from base_lr down to min_lr (per iteration)."""
    if step < warmup_steps:
        return base_lr * step / warmup_steps
    progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
    return min_lr + (base_lr - min_lr) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def param_groups(model: MaskedAutoencoderViT, weight_decay: float) -> list[dict[str, Any]]:
    """Decay the weight matrices only: not norms, biases, position embeddings or tokens."""
    skip = model.no_weight_decay()
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        (no_decay if p.ndim <= 1 or name.endswith(".bias") or name in skip else decay).append(p)
    return [
        {"params": no_decay, "weight_decay": 0.0},
        {"params": decay, "weight_decay": weight_decay},
    ]


def cpu_has_bf16() -> bool:
    """AVX512-BF16 or AMX on this CPU (where bf16 matrix products are fast)."""
    return bf16_native(torch.device("cpu"))


CPU_BF16_MIN_WIDTH = 256
"""On a CPU, `--precision auto` uses bf16 for encoders at least this wide. Measured with
`mvp bench pretrain` on AVX512-BF16 (docs/benchmarks.md): ViT-S/16 (width 384) trains 1.65x
faster under bf16, `cpu_tiny` (width 128) 0.8x: its matrices are too small for the bf16
kernels to pay for the conversions."""


def use_bf16(precision: str, device: torch.device, width: int | None = None) -> bool:
    """Whether to train under bf16 autocast; `auto`: on GPUs with bf16, and on CPUs with native
    bf16 for models of encoder width >= CPU_BF16_MIN_WIDTH (any width when `width` is None)."""
    if precision != "auto":
        return precision == "bf16"
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    wide = width is None or width >= CPU_BF16_MIN_WIDTH
    return device.type == "cpu" and cpu_has_bf16() and wide


class Pretrainer:
    """One rank of MAE pre-training; rank 0 writes logs and checkpoints."""

    def __init__(self, cfg: PretrainConfig):
        # One writer per run folder (rank 0's), taken before the folder is read.
        self._lock = rank0_lock(cfg.resume or cfg.run_dir, "mvp pretrain train")
        checkpoint = None
        if cfg.resume:
            checkpoint = read_checkpoint(cfg.resume, "mae")
            saved = config_from_dict(checkpoint["config"])
            cfg = dataclasses.replace(
                resume_config(saved, cfg, ("device", "threads", "progress", "tensorboard")),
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
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        self.dist, self.device = choose_device(cfg.device)
        if self.device.type == "cuda":
            torch.backends.cudnn.benchmark = True
        if not cfg.run_dir:
            cfg = dataclasses.replace(cfg, run_dir=default_run_dir(f"mae-{cfg.model}"))
            self._lock = rank0_lock(cfg.run_dir, "mvp pretrain train")
        self.cfg = cfg
        self.bf16 = use_bf16(cfg.precision, self.device, MAE_PRESETS[cfg.model].embed_dim)

        torch.manual_seed(cfg.seed)  # the same initial weights on every rank
        self.model = build_mae(cfg.model, cfg.mask_ratio, cfg.norm_pix_loss, cfg.image_size)
        self.model.to(self.device)
        self.ddp: torch.nn.Module = self.model
        if self.dist.world_size > 1:
            # DDP broadcasts rank 0's weights at construction and averages gradients in backward.
            self.ddp = torch.nn.parallel.DistributedDataParallel(
                self.model,
                device_ids=[self.dist.local_rank] if self.device.type == "cuda" else None,
            )
        self.base_lr = cfg.base_lr(self.dist.world_size)
        self.optimizer = torch.optim.AdamW(
            param_groups(self.model, cfg.weight_decay), lr=self.base_lr, betas=cfg.betas
        )

        img_size = self.model.arch.img_size
        self.dataset = build_dataset(
            cfg.data,
            cfg.data_kind,
            train_transform(img_size, cfg.crop),
            cfg.seed,
            self.dist.rank,
            self.dist.world_size,
            cfg.shuffle_buffer,
        )
        # Held-out images, decoded once (rank 0 scores them: the others go on to the next step
        # and wait for it in the gradient all-reduce).
        self.held_out = (
            held_out_images(cfg.val_data, img_size, cfg.val_images)
            if cfg.val_data and self.dist.is_main
            else None
        )
        self.sampler: EpochSampler | None = None
        if isinstance(self.dataset, ImageFiles):
            self.sampler = EpochSampler(
                len(self.dataset), self.dist.rank, self.dist.world_size, cfg.seed
            )
            per_rank = self.sampler.per_rank
        else:
            per_rank = (cfg.tar_images or self.dataset.count_images()) // self.dist.world_size
        if self.sampler is None and cfg.num_workers > 1:
            # Each data-loader worker reads its own part of the tar stream and makes its own
            # batches, dropping its last partial one: a step needs a full batch per worker.
            workers = cfg.num_workers
            batches = per_rank // workers // cfg.batch_size * workers
            where = f" in {workers} data-loader workers"
        else:
            batches, where = per_rank // cfg.batch_size, ""
        self.steps_per_epoch = batches // cfg.accum_iter
        if self.steps_per_epoch == 0:
            raise ValueError(
                f"{per_rank} images per rank{where} make no full step of {cfg.accum_iter} x "
                f"{cfg.batch_size} images; use a smaller batch, more data"
                + (" or fewer --num-workers" if where else "")
            )
        self.total_steps = cfg.steps or cfg.epochs * self.steps_per_epoch
        self.warmup_steps = min(self.total_steps, round(cfg.warmup_epochs * self.steps_per_epoch))

        self.step = 0  # optimizer steps done
        self.epoch = 0
        self.batch_in_epoch = 0  # iterations of the current epoch done (whole steps only)
        self.images_seen = 0  # over all ranks
        self.bad_images = 0  # decoding failures over all ranks, each time a bad file is met
        self.bad_files: set[str] = set()  # the distinct unreadable files
        self.saved_step: int | None = None
        self._new_bad: list[tuple[str, str]] = []
        if checkpoint is not None:
            self._restore(checkpoint)
            self.saved_step = self.step
            if self.step >= self.total_steps and os.path.exists(os.path.join(cfg.run_dir, SUMMARY)):
                raise RunFolderError(
                    f"{cfg.run_dir} finished already ({self.step} of {self.total_steps} steps); "
                    "a resume cannot change its schedule: start a new run for more"
                )
        if self.dist.is_main:
            write_json(cfg.run_dir, CONFIG, cfg)

    # -- checkpoints -------------------------------------------------------------------------------
    def _payload(self) -> dict[str, Any]:
        return {
            "config": dataclasses.asdict(self.cfg),
            "arch": dataclasses.asdict(self.model.arch),
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "step": self.step,
            "epoch": self.epoch,
            "batch_in_epoch": self.batch_in_epoch,
            "images_seen": self.images_seen,
            "bad_images": self.bad_images,
            "bad_files": sorted(self.bad_files),
        }

    def save(self) -> None:
        """checkpoint.pt (everything to resume) and encoder.safetensors (the timm-style encoder)."""
        if self.dist.is_main:
            save_checkpoint(os.path.join(self.cfg.run_dir, CHECKPOINT), self._payload(), "mae")
            save_encoder(
                os.path.join(self.cfg.run_dir, ENCODER),
                self.model,
                mae_preset=self.cfg.model,
                step=self.step,
                mask_ratio=self.cfg.mask_ratio,
                source="mvp pretrain",
            )
        self.saved_step = self.step

    def _restore(self, ckpt: dict[str, Any]) -> None:
        try:
            self.model.load_state_dict(ckpt["model"])
        except RuntimeError as err:
            raise CheckpointError(f"checkpoint does not fit this model: {err}") from err
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.step, self.epoch, self.batch_in_epoch = (
            ckpt["step"],
            ckpt["epoch"],
            ckpt["batch_in_epoch"],
        )
        self.images_seen, self.bad_images = ckpt["images_seen"], ckpt["bad_images"]
        self.bad_files = set(ckpt["bad_files"])

    # -- one epoch ---------------------------------------------------------------------------------
    def _loader(self) -> DataLoader:
        cfg = self.cfg
        self.dataset.set_epoch(self.epoch)
        if self.sampler is not None:
            self.sampler.set_epoch(self.epoch, start=self.batch_in_epoch * cfg.batch_size)
        return DataLoader(
            self.dataset,
            batch_size=cfg.batch_size,
            sampler=self.sampler,
            num_workers=cfg.num_workers,
            collate_fn=collate,
            drop_last=True,
            pin_memory=self.device.type == "cuda",
        )

    def _all_ranks_have(self, have: bool) -> bool:
        # Tar streams may hold a few images more on one rank than another: the epoch ends for all
        # when one rank runs out, or the others would wait in the gradient all-reduce forever.
        if self.dist.world_size == 1 or self.sampler is not None:
            return have
        flag = torch.tensor([0.0 if have else 1.0], device=self.device)
        dist.all_reduce(flag)
        return flag.item() == 0

    def _mean_over_ranks(self, loss: torch.Tensor) -> float:
        value = loss.detach().float().reshape(1)
        if self.dist.world_size > 1:
            value = value.clone()
            dist.all_reduce(value)
            value /= self.dist.world_size
        return float(value.item())

    def _run_epoch(self, stop: int, on_step: Any) -> None:
        cfg = self.cfg
        batches = iter(self._loader())
        if self.sampler is None:
            # A tar stream cannot seek: replay (decode and drop) the batches done before a resume.
            for _ in range(self.batch_in_epoch):
                next(batches)
        autocast = (
            torch.autocast(self.device.type, dtype=torch.bfloat16) if self.bf16 else nullcontext()
        )
        step_losses: list[float] = []
        while self.batch_in_epoch < self.steps_per_epoch * cfg.accum_iter:
            if self.step >= stop:
                return  # stopped part-way: the epoch continues on resume
            batch = next(batches, None)
            if not self._all_ranks_have(batch is not None):
                break
            imgs, skipped = batch
            self._new_bad.extend(skipped)
            micro = self.batch_in_epoch % cfg.accum_iter
            # Masks depend on (seed, rank, step, iteration) only: a resumed run draws the same ones.
            torch.manual_seed(stable_seed(cfg.seed, self.dist.rank, self.step, micro))
            imgs = imgs.to(self.device, non_blocking=True)
            last_micro = micro == cfg.accum_iter - 1
            sync = nullcontext() if last_micro or self.ddp is self.model else self.ddp.no_sync()
            with sync:
                with autocast:
                    loss, _, _ = self.ddp(imgs)
                loss_value = self._mean_over_ranks(loss)
                if not math.isfinite(loss_value):
                    kept = (
                        f"The last good checkpoint is intact: step {self.saved_step}, "
                        f"{os.path.join(cfg.run_dir, CHECKPOINT)}"
                        if self.saved_step is not None
                        else "No checkpoint was written yet"
                    )
                    raise NonFiniteLossError(
                        f"non-finite MAE loss ({loss_value}) at step {self.step} (epoch "
                        f"{self.epoch}); stopping. {kept}. Lower --blr or --lr, try --precision "
                        "fp32, or check the data."
                    )
                (loss / cfg.accum_iter).backward()
            step_losses.append(loss_value)
            self.batch_in_epoch += 1
            self.images_seen += imgs.shape[0] * self.dist.world_size
            if last_micro:
                lr = lr_at(self.step, self.base_lr, cfg.min_lr, self.warmup_steps, self.total_steps)
                for group in self.optimizer.param_groups:
                    group["lr"] = lr
                self.optimizer.step()
                self.optimizer.zero_grad(set_to_none=True)
                self.step += 1
                on_step(sum(step_losses) / len(step_losses), lr)
                step_losses = []
        # The epoch is over (all its steps, or a rank ran out of tar images); an incomplete
        # accumulation is dropped.
        if self.batch_in_epoch == 0 and self.step < stop:
            raise ValueError(
                f"epoch {self.epoch} gave no full batch of {cfg.batch_size} images (the data "
                "ran out); use a smaller batch, more data or fewer --num-workers"
            )
        self.optimizer.zero_grad(set_to_none=True)
        self.epoch += 1
        self.batch_in_epoch = 0

    @torch.no_grad()
    def held_out_loss(self) -> float | None:
        """The MAE loss on the held-out images (rank 0; None elsewhere or without them), with
        the same masks at every call (seeded apart from training's), in the training
        precision. The global generator is left as it was."""
        if self.held_out is None:
            return None
        autocast = (
            torch.autocast(self.device.type, dtype=torch.bfloat16) if self.bf16 else nullcontext()
        )
        state = torch.get_rng_state()
        total, count = 0.0, 0
        try:
            torch.manual_seed(stable_seed(self.cfg.seed, 0x5EED, len(self.held_out)))
            for chunk in self.held_out.split(250):
                with autocast:
                    loss, _, _ = self.model(chunk.to(self.device))
                total += float(loss) * chunk.shape[0]  # (every image has as many masked patches)
                count += chunk.shape[0]
        finally:
            torch.set_rng_state(state)
        return total / count

    # -- the run -----------------------------------------------------------------------------------
    def _collect_bad(self) -> list[tuple[str, str]]:
        """Counts the unreadable files met since the last call on all ranks; returns the
        (path, reason) of those not met before."""
        local = self._new_bad
        self._new_bad = []
        if self.dist.world_size == 1:
            found = local
        else:
            n = torch.tensor([float(len(local))], device=self.device)
            dist.all_reduce(n)
            found = []
            if n.item() > 0:
                gathered: list[list[tuple[str, str]] | None] = [None] * self.dist.world_size
                dist.all_gather_object(gathered, local)
                found = [s for g in gathered for s in (g or [])]
        self.bad_images += len(found)
        new = {}
        for path, reason in found:
            if path not in self.bad_files:
                new.setdefault(path, reason)
        self.bad_files.update(new)
        return list(new.items())

    def train(self, until_step: int | None = None) -> dict[str, Any]:
        """Train to the end of the schedule, or until `until_step` optimizer steps (then save)."""
        cfg = self.cfg
        stop = self.total_steps if until_step is None else min(until_step, self.total_steps)
        is_main = self.dist.is_main
        resume_from = (self.step, self.step) if cfg.resume else None
        log = (
            MetricsLog(cfg.run_dir, "step", "step", cfg.tensorboard, resume_from)
            if is_main
            else None
        )
        bad_log = os.path.join(cfg.run_dir, "bad_images.txt")
        bar = progress_bar(cfg.progress and is_main, self.total_steps, self.step, "step", "MAE")
        window: list[float] = []
        last_row: dict[str, Any] = {}
        t_log = time.perf_counter()
        images_at_log = self.images_seen
        start = time.perf_counter()
        val_every = -(-cfg.val_every // cfg.log_every) * cfg.log_every  # a multiple of log_every
        val_loss: float | None = None

        def on_step(loss: float, lr: float) -> None:
            nonlocal t_log, images_at_log, last_row, val_loss
            window.append(loss)
            if bar:
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4f}", lr=f"{lr:.2e}", bad=self.bad_images)
            if self.step % cfg.log_every == 0 or self.step == stop:
                bad = self._collect_bad()
                now = time.perf_counter()
                last_row = {
                    "step": self.step,
                    "epoch": self.step / self.steps_per_epoch,
                    "loss": sum(window) / len(window),
                    "lr": lr,
                    "images_per_s": (self.images_seen - images_at_log) / (now - t_log),
                    "images_seen": self.images_seen,
                    "bad_images": self.bad_images,
                    "bad_files": len(self.bad_files),
                    "time": now - start,
                }
                if self.held_out is not None:
                    # Every row has the key (None between scorings), so metrics.csv has its column.
                    scored = self.step % val_every == 0 or self.step == stop
                    last_row["val_loss"] = self.held_out_loss() if scored else None
                    val_loss = last_row["val_loss"] if scored else val_loss
                    now = time.perf_counter()  # (scoring is not training time)
                window.clear()
                t_log, images_at_log = now, self.images_seen
                if log:
                    log.log(last_row)
                if bad and is_main:
                    with open(bad_log, "a") as f:
                        f.writelines(f"{path}\t{reason}\n" for path, reason in bad)
                    for path, reason in bad[:3]:
                        print(
                            f"mvp pretrain: skipping unreadable {path} ({reason})", file=sys.stderr
                        )
            if self.step % cfg.checkpoint_every == 0:
                self.save()

        try:
            while self.step < stop:
                self._run_epoch(stop, on_step)
            if self.saved_step != self.step:
                self.save()
        finally:
            if bar:
                bar.close()
            if log:
                log.close()
        summary = {
            "model": cfg.model,
            "image_size": self.model.arch.img_size,
            "steps": self.step,
            "total_steps": self.total_steps,
            "epoch": self.step / self.steps_per_epoch,
            "data_passes": self.epoch,
            # (a resume with nothing left to train, killed before its summary: the last row)
            "final_loss": (last_row or metrics_row(cfg.run_dir, "step", self.step)).get("loss"),
            "final_val_loss": val_loss,
            "val_images": None if self.held_out is None else len(self.held_out),
            "images_seen": self.images_seen,
            "bad_images": self.bad_images,
            "bad_files": len(self.bad_files),
            "lr": self.base_lr,
            "eff_batch": cfg.eff_batch(self.dist.world_size),
            "world_size": self.dist.world_size,
            "precision": "bf16" if self.bf16 else "fp32",
            "wall_clock_s": time.perf_counter() - start,
            "run_dir": cfg.run_dir,
            "machine": machine_info(self.device),
        }
        if is_main:
            write_json(cfg.run_dir, SUMMARY, summary)
        if self._lock is not None:
            self._lock.release()
        return summary


def pretrain(cfg: PretrainConfig) -> dict[str, Any]:
    """Run MAE pre-training to the end of its schedule; returns the summary."""
    return Pretrainer(cfg).train()
