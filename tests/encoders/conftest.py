"""Tiny ViTs and checkpoint files built in the test: no download, a few milliseconds each."""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from functools import partial

import pytest
import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

# embed 32, depth 2, patch 8: 16 patches at 32 px.
TINY = dict(img_size=32, patch_size=8, embed_dim=32, depth=2, num_heads=2)


def make_timm_vit(seed: int = 0, **overrides: object) -> VisionTransformer:
    """A timm ViT as MAE/MVP build it (LayerNorm eps 1e-6), with random weights everywhere.

    Built on the meta device and filled with normal noise: much faster than timm's init for the
    ViT-S-sized ones, and no parameter is left at a constant (norms, tokens) that could hide a bug.
    """
    g = torch.Generator().manual_seed(seed)
    kwargs = {**TINY, "num_classes": 0, "norm_layer": partial(nn.LayerNorm, eps=1e-6), **overrides}
    with torch.device("meta"):
        vit = VisionTransformer(**kwargs)
    vit = vit.to_empty(device="cpu")
    with torch.no_grad():
        for module in vit.modules():
            for name, p in module.named_parameters(recurse=False):
                if isinstance(module, nn.LayerNorm) and name == "weight":
                    p.uniform_(0.5, 1.5, generator=g)
                elif isinstance(module, nn.LayerNorm):
                    p.uniform_(-0.5, 0.5, generator=g)
                else:
                    p.normal_(std=0.02 if p.ndim > 1 else 0.1, generator=g)
    return vit.eval()


def reference_features(vit: VisionTransformer, x: torch.Tensor) -> torch.Tensor:
    """CLS token of the last block before the final norm, written out by hand. x: (N, 3, H, W)."""
    tokens = vit.patch_embed(x)  # (N, L, D)
    cls = vit.cls_token.expand(len(tokens), -1, -1)  # (N, 1, D)
    tokens = torch.cat([cls, tokens], dim=1) + vit.pos_embed  # (N, 1 + L, D)
    for block in vit.blocks:
        tokens = block(tokens)
    return tokens[:, 0]  # (N, D)


def normalise(images: torch.Tensor, mean: tuple, std: tuple) -> torch.Tensor:
    """(N, 3, H, W) in [0, 255] (uint8 or float) → float, normalised with mean/std."""
    m = torch.tensor(mean).view(1, 3, 1, 1)
    s = torch.tensor(std).view(1, 3, 1, 1)
    return (images.float() / 255 - m) / s


def random_images(n: int, size: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, 3, size, size), dtype=torch.uint8, generator=g)


@pytest.fixture
def mvp_file(tmp_path: pathlib.Path) -> Callable[..., tuple[pathlib.Path, VisionTransformer]]:
    """`mvp_file(name="x.pth", extra=None, **vit_overrides)`: an MVP-format pickle of a tiny ViT,
    with an MAE decoder beside the encoder, as MVP's released files have."""

    def make(
        name: str = "tiny_mvp.pth", extra: dict | None = None, **overrides: object
    ) -> tuple[pathlib.Path, VisionTransformer]:
        vit = make_timm_vit(**overrides)
        state = dict(vit.state_dict())
        state["mask_token"] = torch.zeros(1, 1, 16)
        state["decoder_embed.weight"] = torch.zeros(16, vit.embed_dim)
        state["decoder_blocks.0.norm1.weight"] = torch.ones(16)
        path = tmp_path / name
        torch.save({"model": state, "epoch": 3, **(extra or {})}, path)
        return path, vit

    return make
