"""Figure 3 of MVP: triplets of masked image | MAE reconstruction | original. By default the
reconstruction shows the model's output on the masked patches with the true visible patches
pasted in (the MAE authors' demo does so): no loss trains the output at the visible patches."""

from __future__ import annotations

import dataclasses
import itertools
import os

import torch
from PIL import Image, ImageDraw, ImageFont

from mvp.encoders.weights import IMAGENET_MEAN, IMAGENET_STD
from mvp.pretrain.data import ImageFiles, build_dataset, eval_transform
from mvp.pretrain.mae import MAEArch, MaskedAutoencoderViT
from mvp.runs import CHECKPOINT
from mvp.runs.checkpoint import load_checkpoint


def load_mae(run_dir: str, device: str = "cpu") -> MaskedAutoencoderViT:
    """The MAE of a pre-training run's last checkpoint, in eval mode."""
    ckpt = load_checkpoint(os.path.join(run_dir, CHECKPOINT), "mae")
    cfg = ckpt["config"]
    model = MaskedAutoencoderViT(
        **dataclasses.asdict(MAEArch(**ckpt["arch"])),
        mask_ratio=cfg["mask_ratio"],
        norm_pix_loss=cfg["norm_pix_loss"],
    )
    model.load_state_dict(ckpt["model"])
    return model.to(device).eval()


@torch.no_grad()
def reconstruct(
    model: MaskedAutoencoderViT, imgs: torch.Tensor, mask_ratio: float, paste_visible: bool = False
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(masked, reconstruction, original), each (N, 3, H, W) in [0, 1].

    With norm_pix_loss the decoder predicts normalised patches; they are shown with the mean and
    variance of the true patch put back (as the MAE authors' demo does), so colours are the
    image's own and the figure shows what the model predicts about structure.
    """
    _, pred, mask = model(imgs, mask_ratio)  # (N, L, p*p*3), (N, L)
    pred = pred.float()
    if model.norm_pix_loss:
        target = model.patchify(imgs)
        mean = target.mean(dim=-1, keepdim=True)
        var = target.var(dim=-1, keepdim=True)
        pred = pred * (var + 1.0e-6) ** 0.5 + mean
    patch_mask = mask.unsqueeze(-1).expand_as(pred)  # (N, L, p*p*3), 1 = removed
    if paste_visible:
        pred = torch.where(patch_mask.bool(), pred, model.patchify(imgs))
    mean = torch.tensor(IMAGENET_MEAN, device=imgs.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=imgs.device).view(1, 3, 1, 1)

    def to_pixels(x: torch.Tensor) -> torch.Tensor:
        return (x * std + mean).clamp(0, 1)

    original = to_pixels(imgs)
    recon = to_pixels(model.unpatchify(pred))
    removed = model.unpatchify(patch_mask)  # (N, 3, H, W), 1 where removed
    masked = original * (1 - removed) + 0.5 * removed  # removed patches in mid grey
    return masked, recon, original


def _to_image(x: torch.Tensor, cell: int) -> Image.Image:
    arr = (x.permute(1, 2, 0).cpu().numpy() * 255).round().astype("uint8")  # (H, W, 3)
    img = Image.fromarray(arr)
    # Nearest keeps the patch grid crisp when small images are enlarged.
    return img.resize((cell, cell), Image.Resampling.NEAREST)


def reconstruction_figure(
    run_dir: str,
    images: str,
    out: str,
    num_images: int = 8,
    columns: int = 2,
    seed: int = 0,
    mask_ratio: float = 0.0,
    paste_visible: bool = True,
    device: str = "cpu",
) -> str:
    """Write a PNG: rows of `columns` triplets (masked | reconstruction | original) from the
    first `num_images` images of `images` (a folder, a file list, tar shards or one image)."""
    model = load_mae(run_dir, device)
    img_size = model.arch.img_size
    dataset = build_dataset([images], "auto", eval_transform(img_size), shuffle_buffer=1)
    samples = (
        [dataset[i] for i in range(min(num_images, len(dataset)))]
        if isinstance(dataset, ImageFiles)
        else list(itertools.islice(iter(dataset), num_images))
    )
    if not samples:
        raise ValueError(f"no readable images at {images}")
    imgs = torch.stack([x for x, _ in samples]).to(device)
    torch.manual_seed(seed)  # the masks
    masked, recon, original = reconstruct(
        model, imgs, mask_ratio or model.mask_ratio, paste_visible
    )

    cell, gap, triplet_gap, header = max(img_size, 160), 4, 16, 20
    n = imgs.shape[0]
    columns = max(1, min(columns, n))
    rows = -(-n // columns)
    triplet_w = 3 * cell + 2 * gap
    width = columns * triplet_w + (columns - 1) * triplet_gap
    height = header + rows * cell + (rows - 1) * gap
    fig = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(fig)
    font = ImageFont.load_default()
    for c in range(columns):
        recon_title = "reconstruction + visible" if paste_visible else "reconstruction"
        for k, title in enumerate(("masked", recon_title, "original")):
            x0 = c * (triplet_w + triplet_gap) + k * (cell + gap)
            draw.text((x0 + 4, 4), title, fill="black", font=font)
    for i in range(n):
        r, c = divmod(i, columns)
        y0 = header + r * (cell + gap)
        for k, x in enumerate((masked[i], recon[i], original[i])):
            x0 = c * (triplet_w + triplet_gap) + k * (cell + gap)
            fig.paste(_to_image(x, cell), (x0, y0))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    fig.save(out)
    return out
