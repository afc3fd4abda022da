"""Masked autoencoder (He et al., "Masked Autoencoders Are Scalable Vision Learners").

The encoder is built from timm's `PatchEmbed` and `Block` and keeps timm's key names
(`cls_token`, `pos_embed`, `patch_embed.proj.*`, `blocks.{i}.*`, `norm.*`), so its part of the
state dict loads into `timm.models.vision_transformer.VisionTransformer` unchanged. Everything that
only the pre-training needs is named `mask_token` or `decoder_*`.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, replace
from functools import partial
from typing import Any

import torch
import torch.nn as nn
from timm.models.vision_transformer import Block, PatchEmbed

from mvp.encoders.loading import mae_arch_metadata, save_encoder_weights, spec_from_metadata
from mvp.encoders.weights import IMAGENET_MEAN, IMAGENET_STD, WeightSpec


@dataclass(frozen=True)
class MAEArch:
    """Sizes of an MAE: a ViT encoder and a light decoder."""

    img_size: int = 224
    patch_size: int = 16
    embed_dim: int = 384
    depth: int = 12
    num_heads: int = 12
    mlp_ratio: float = 4.0
    decoder_embed_dim: int = 512
    decoder_depth: int = 8
    decoder_num_heads: int = 16


# ViT-S/16 uses 12 heads (head dim 32) as in the released MVP checkpoints, not the paper's 6.
MAE_PRESETS: dict[str, MAEArch] = {
    # Small enough to train a few hundred steps on 2 CPU cores in minutes: 64 tokens per image,
    # 16 of them visible.
    "cpu_tiny": MAEArch(
        img_size=64,
        patch_size=8,
        embed_dim=128,
        depth=4,
        num_heads=4,
        decoder_embed_dim=64,
        decoder_depth=2,
        decoder_num_heads=4,
    ),
    # cpu_tiny's widths with patch 16 at 128 px: the same 64 tokens (so about the same cost per
    # image), each pixel a quarter of a patch where it was a sixteenth: a small goal in view
    # covers four times the pixels.
    "cpu_tiny_p16": MAEArch(
        img_size=128,
        patch_size=16,
        embed_dim=128,
        depth=4,
        num_heads=4,
        decoder_embed_dim=64,
        decoder_depth=2,
        decoder_num_heads=4,
    ),
    # ViT-Ti/16 (192 x 12, 3 heads) at 64 px, the other CPU encoder: 16 tokens, 4 visible.
    "vit_tiny": MAEArch(
        img_size=64,
        patch_size=16,
        embed_dim=192,
        depth=12,
        num_heads=3,
        decoder_embed_dim=128,
        decoder_depth=4,
        decoder_num_heads=4,
    ),
    "vit_small": MAEArch(embed_dim=384, depth=12, num_heads=12),
    "vit_base": MAEArch(embed_dim=768, depth=12, num_heads=12),
    "vit_large": MAEArch(embed_dim=1024, depth=24, num_heads=16),
}


# -- fixed 2-D sin-cos position embeddings --------------------------------------------------------
def get_1d_sincos_pos_embed(embed_dim: int, pos: torch.Tensor) -> torch.Tensor:
    """(M,) positions -> (M, embed_dim): half sines, half cosines of geometric frequencies."""
    if embed_dim % 2:
        raise ValueError(f"sin-cos embedding needs an even width, got {embed_dim}")
    omega = torch.arange(embed_dim // 2, dtype=torch.float64) / (embed_dim / 2.0)
    omega = 1.0 / 10000**omega  # (D/2,)
    out = pos.reshape(-1).to(torch.float64)[:, None] * omega[None, :]  # (M, D/2)
    return torch.cat([torch.sin(out), torch.cos(out)], dim=1)  # (M, D)


def get_2d_sincos_pos_embed(
    embed_dim: int, grid_size: int, cls_token: bool = False
) -> torch.Tensor:
    """(grid_size**2 [+1], embed_dim); half the channels encode the column, half the row.

    Same values and patch order as the MAE reference code; the optional first row (the CLS token)
    is zero.
    """
    if embed_dim % 4:
        raise ValueError(f"2-D sin-cos embedding needs a width divisible by 4, got {embed_dim}")
    coords = torch.arange(grid_size, dtype=torch.float64)
    # As in the MAE code (numpy's meshgrid, "xy"): grid[0] is the column index, grid[1] the row.
    grid = torch.meshgrid(coords, coords, indexing="xy")  # 2 x (G, G)
    emb_a = get_1d_sincos_pos_embed(embed_dim // 2, grid[0])  # (G*G, D/2)
    emb_b = get_1d_sincos_pos_embed(embed_dim // 2, grid[1])  # (G*G, D/2)
    emb = torch.cat([emb_a, emb_b], dim=1)  # (G*G, D)
    if cls_token:
        emb = torch.cat([torch.zeros(1, embed_dim, dtype=emb.dtype), emb], dim=0)
    return emb.float()


# -- the model -------------------------------------------------------------------------------------
class MaskedAutoencoderViT(nn.Module):
    """MAE with a ViT encoder that sees only the visible patches, and a light decoder."""

    def __init__(
        self,
        img_size: int = 224,
        patch_size: int = 16,
        in_chans: int = 3,
        embed_dim: int = 384,
        depth: int = 12,
        num_heads: int = 12,
        mlp_ratio: float = 4.0,
        decoder_embed_dim: int = 512,
        decoder_depth: int = 8,
        decoder_num_heads: int = 16,
        mask_ratio: float = 0.75,
        norm_pix_loss: bool = True,
    ):
        super().__init__()
        if img_size % patch_size:
            raise ValueError(f"img_size {img_size} is not a multiple of patch_size {patch_size}")
        if not 0.0 <= mask_ratio < 1.0:
            raise ValueError(f"mask_ratio must be in [0, 1), got {mask_ratio}")
        self.arch = MAEArch(
            img_size,
            patch_size,
            embed_dim,
            depth,
            num_heads,
            mlp_ratio,
            decoder_embed_dim,
            decoder_depth,
            decoder_num_heads,
        )
        self.in_chans = in_chans
        self.mask_ratio = mask_ratio
        self.norm_pix_loss = norm_pix_loss
        norm_layer = partial(nn.LayerNorm, eps=1e-6)

        # Encoder: timm names, so the encoder's state dict is a timm ViT's.
        self.patch_embed = PatchEmbed(img_size, patch_size, in_chans, embed_dim)
        num_patches = self.patch_embed.num_patches
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        # Fixed, not learned: requires_grad=False keeps it out of the optimizer.
        self.pos_embed = nn.Parameter(
            torch.zeros(1, num_patches + 1, embed_dim), requires_grad=False
        )
        self.blocks = nn.ModuleList(
            Block(embed_dim, num_heads, mlp_ratio, qkv_bias=True, norm_layer=norm_layer)
            for _ in range(depth)
        )
        self.norm = norm_layer(embed_dim)

        # Decoder: only used for pre-training.
        self.decoder_embed = nn.Linear(embed_dim, decoder_embed_dim, bias=True)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, decoder_embed_dim))
        self.decoder_pos_embed = nn.Parameter(
            torch.zeros(1, num_patches + 1, decoder_embed_dim), requires_grad=False
        )
        self.decoder_blocks = nn.ModuleList(
            Block(
                decoder_embed_dim,
                decoder_num_heads,
                mlp_ratio,
                qkv_bias=True,
                norm_layer=norm_layer,
            )
            for _ in range(decoder_depth)
        )
        self.decoder_norm = norm_layer(decoder_embed_dim)
        self.decoder_pred = nn.Linear(decoder_embed_dim, patch_size**2 * in_chans, bias=True)

        self.initialize_weights()

    @property
    def patch_size(self) -> int:
        return self.arch.patch_size

    @property
    def num_patches(self) -> int:
        return self.patch_embed.num_patches

    def initialize_weights(self) -> None:
        grid = self.arch.img_size // self.arch.patch_size
        self.pos_embed.data.copy_(
            get_2d_sincos_pos_embed(self.arch.embed_dim, grid, cls_token=True)[None]
        )
        self.decoder_pos_embed.data.copy_(
            get_2d_sincos_pos_embed(self.arch.decoder_embed_dim, grid, cls_token=True)[None]
        )
        # The patch projection is a linear map of flattened patches: initialise it like one.
        w = self.patch_embed.proj.weight.data
        nn.init.xavier_uniform_(w.view(w.shape[0], -1))
        nn.init.normal_(self.cls_token, std=0.02)
        nn.init.normal_(self.mask_token, std=0.02)
        self.apply(self._init_weights)

    @staticmethod
    def _init_weights(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)

    # -- patches -----------------------------------------------------------------------------------
    def patchify(self, imgs: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) -> (N, L, p*p*C), patches in row-major order, pixels (p, q, c) inside."""
        p, c = self.patch_size, self.in_chans
        n, _, hh, ww = imgs.shape
        if hh != ww or hh % p:
            raise ValueError(f"expected square images with a side divisible by {p}, got {hh}x{ww}")
        h = w = hh // p
        x = imgs.reshape(n, c, h, p, w, p)
        x = torch.einsum("nchpwq->nhwpqc", x)
        return x.reshape(n, h * w, p * p * c)

    def unpatchify(self, x: torch.Tensor) -> torch.Tensor:
        """(N, L, p*p*C) -> (N, C, H, W); the inverse of patchify."""
        p, c = self.patch_size, self.in_chans
        h = w = int(math.isqrt(x.shape[1]))
        if h * w != x.shape[1]:
            raise ValueError(f"{x.shape[1]} patches do not form a square grid")
        x = x.reshape(x.shape[0], h, w, p, p, c)
        x = torch.einsum("nhwpqc->nchpwq", x)
        return x.reshape(x.shape[0], c, h * p, w * p)

    @staticmethod
    def num_kept(num_patches: int, mask_ratio: float) -> int:
        """Visible patches per image: round(L * (1 - mask_ratio)), the same for every image."""
        return int(round(num_patches * (1 - mask_ratio)))

    def random_masking(
        self, x: torch.Tensor, mask_ratio: float
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Keep a random subset of patches per image (per-sample shuffle by argsort of noise).

        x: (N, L, D). Returns the kept patches (N, L_keep, D), the binary mask (N, L) with
        0 = kept, 1 = removed, in the original patch order, and ids_restore (N, L), the permutation
        that puts shuffled tokens back into the original order.
        """
        n, length, d = x.shape
        len_keep = self.num_kept(length, mask_ratio)
        noise = torch.rand(n, length, device=x.device)  # (N, L) in [0, 1)
        ids_shuffle = torch.argsort(noise, dim=1)  # ascending: small noise is kept
        ids_restore = torch.argsort(ids_shuffle, dim=1)  # (N, L)
        ids_keep = ids_shuffle[:, :len_keep]  # (N, L_keep)
        x_masked = torch.gather(x, 1, ids_keep.unsqueeze(-1).expand(-1, -1, d))  # (N, L_keep, D)
        mask = torch.ones(n, length, device=x.device)
        mask[:, :len_keep] = 0
        mask = torch.gather(mask, 1, ids_restore)  # (N, L), back in patch order
        return x_masked, mask, ids_restore

    # -- encoder / decoder -------------------------------------------------------------------------
    def forward_encoder(
        self, imgs: torch.Tensor, mask_ratio: float
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.patch_embed(imgs)  # (N, L, D)
        x = x + self.pos_embed[:, 1:, :]  # position before masking: kept tokens keep their place
        x, mask, ids_restore = self.random_masking(x, mask_ratio)  # (N, L_keep, D)
        cls_token = self.cls_token + self.pos_embed[:, :1, :]  # (1, 1, D)
        x = torch.cat([cls_token.expand(x.shape[0], -1, -1), x], dim=1)  # (N, 1 + L_keep, D)
        for blk in self.blocks:
            x = blk(x)
        x = self.norm(x)
        return x, mask, ids_restore

    def forward_decoder(self, x: torch.Tensor, ids_restore: torch.Tensor) -> torch.Tensor:
        x = self.decoder_embed(x)  # (N, 1 + L_keep, Dd)
        n, length = ids_restore.shape
        mask_tokens = self.mask_token.expand(n, length + 1 - x.shape[1], -1)  # (N, L - L_keep, Dd)
        x_ = torch.cat([x[:, 1:, :], mask_tokens], dim=1)  # (N, L, Dd), shuffled order
        x_ = torch.gather(x_, 1, ids_restore.unsqueeze(-1).expand(-1, -1, x.shape[2]))  # unshuffle
        x = torch.cat([x[:, :1, :], x_], dim=1)  # (N, 1 + L, Dd)
        x = x + self.decoder_pos_embed
        for blk in self.decoder_blocks:
            x = blk(x)
        x = self.decoder_norm(x)
        x = self.decoder_pred(x)  # (N, 1 + L, p*p*C)
        return x[:, 1:, :]  # (N, L, p*p*C), the CLS token predicts nothing

    def target(self, imgs: torch.Tensor) -> torch.Tensor:
        """What the decoder predicts: (N, L, p*p*C) patches, each normalised by its own mean and
        variance when norm_pix_loss (MAE's better-representation variant)."""
        target = self.patchify(imgs.float())
        if self.norm_pix_loss:
            mean = target.mean(dim=-1, keepdim=True)
            var = target.var(dim=-1, keepdim=True)
            target = (target - mean) / (var + 1.0e-6) ** 0.5
        return target

    def forward_loss(
        self, imgs: torch.Tensor, pred: torch.Tensor, mask: torch.Tensor
    ) -> torch.Tensor:
        """Mean squared error per patch, averaged over the removed patches only.

        imgs: (N, C, H, W); pred: (N, L, p*p*C); mask: (N, L), 1 = removed.
        """
        target = self.target(imgs)
        loss = (pred.float() - target) ** 2  # fp32 even under bf16 autocast
        loss = loss.mean(dim=-1)  # (N, L)
        return (loss * mask).sum() / mask.sum()

    def forward(
        self, imgs: torch.Tensor, mask_ratio: float | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Returns (loss, pred (N, L, p*p*C), mask (N, L))."""
        ratio = self.mask_ratio if mask_ratio is None else mask_ratio
        latent, mask, ids_restore = self.forward_encoder(imgs, ratio)
        pred = self.forward_decoder(latent, ids_restore)
        loss = self.forward_loss(imgs, pred, mask)
        return loss, pred, mask

    # -- the encoder as a timm ViT -----------------------------------------------------------------
    def encoder_state_dict(self) -> dict[str, torch.Tensor]:
        """The encoder's weights under timm VisionTransformer names (no decoder, no mask token)."""
        return {
            k: v
            for k, v in self.state_dict().items()
            if not k.startswith("decoder_") and k != "mask_token"
        }

    def no_weight_decay(self) -> set[str]:
        """Tokens and position embeddings are not decayed (nor norms and biases, by shape)."""
        return {"cls_token", "mask_token", "pos_embed", "decoder_pos_embed"}


def build_mae(
    preset: str, mask_ratio: float = 0.75, norm_pix_loss: bool = True, img_size: int = 0
) -> MaskedAutoencoderViT:
    """An MAE of a named size (see MAE_PRESETS); `img_size` (0: the preset's) changes the image
    side and with it the token count, the patch size staying the preset's."""
    if preset not in MAE_PRESETS:
        raise ValueError(f"unknown MAE preset '{preset}'; choose one of: {', '.join(MAE_PRESETS)}")
    arch = MAE_PRESETS[preset]
    if img_size:
        if img_size % arch.patch_size:
            raise ValueError(
                f"image size {img_size} is not a multiple of {preset}'s patch size "
                f"{arch.patch_size}; choose a multiple of {arch.patch_size}"
            )
        arch = replace(arch, img_size=img_size)
    return MaskedAutoencoderViT(**asdict(arch), mask_ratio=mask_ratio, norm_pix_loss=norm_pix_loss)


# -- encoder export --------------------------------------------------------------------------------
def encoder_spec(model: MaskedAutoencoderViT, mean=IMAGENET_MEAN, std=IMAGENET_STD) -> WeightSpec:
    """The encoder of `model` as a weights spec: the generic timm ViT of its sizes, its mean/std."""
    meta = mae_arch_metadata(asdict(model.arch), "MAE encoder (mvp pretrain)", mean, std)
    return spec_from_metadata(meta, "mae", "encoder.safetensors")


def save_encoder(
    path: str | os.PathLike,
    model: MaskedAutoencoderViT,
    mean: tuple[float, float, float] = IMAGENET_MEAN,
    std: tuple[float, float, float] = IMAGENET_STD,
    **extra: Any,
) -> None:
    """Write the encoder as safetensors in the encoders' one file format (architecture, mean/std
    and `extra`, e.g. the preset and step, in its metadata), atomically."""
    save_encoder_weights(path, model.encoder_state_dict(), encoder_spec(model, mean, std), **extra)
