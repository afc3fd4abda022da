"""ViT builders on timm's `VisionTransformer`: one function per size, registered by name.

An architecture is named `vit_{size}_patch{P}` (timm's spelling without the image size): the
builder of that size with patch size P. Image size and head count are parameters, because the
same weights run at other image sizes (position embeddings are resampled) and because the
released MVP ViT-S checkpoints use 12 heads where DeiT/timm's ViT-S uses 6 (docs/encoders.md).
`vit_patch{P}` is the generic builder (embed dim and depth as arguments), for tests and
non-standard checkpoints.

Every model here drops the classification head (`num_classes=0`) and pools the CLS token: the
frozen encoder reads the CLS token of the last block.

`ArchFacts` are what a state dict reveals about its architecture (embed dim, depth, patch size,
MLP width, ...), read the same way from a checkpoint and from a built model, so that a checkpoint
of another architecture is an error rather than a partial load. The head count is not among them:
the qkv weights have the same shape for any head count.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from functools import partial
from typing import Any

import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

VIT_BUILDERS: dict[str, Callable[..., VisionTransformer]] = {}


def register_vit(fn: Callable[..., VisionTransformer]) -> Callable[..., VisionTransformer]:
    """Register a ViT builder under its function name (`vit_small` → `vit_small_patch{P}`)."""
    VIT_BUILDERS[fn.__name__] = fn
    return fn


@register_vit
def vit(
    embed_dim: int,
    depth: int,
    num_heads: int,
    patch_size: int = 16,
    img_size: int = 224,
    mlp_ratio: float = 4.0,
    qkv_bias: bool = True,
    norm_eps: float = 1e-6,
    act_layer: str | None = None,
    pre_norm: bool = False,
    init_values: float | None = None,
    reg_tokens: int = 0,
) -> VisionTransformer:
    """A ViT of any size, headless, CLS-pooled.

    Defaults are MAE's/MVP's: MLP ratio 4, qkv bias, LayerNorm eps 1e-6, GELU (timm's default
    for `act_layer=None`; other activations by timm name). CLIP needs
    `pre_norm=True, norm_eps=1e-5, act_layer="quick_gelu"`; DINOv2 has LayerScale (`init_values`).
    """
    if img_size % patch_size:
        raise ValueError(f"image size {img_size} is not a multiple of the patch size {patch_size}")
    return VisionTransformer(
        img_size=img_size,
        patch_size=patch_size,
        embed_dim=embed_dim,
        depth=depth,
        num_heads=num_heads,
        mlp_ratio=mlp_ratio,
        qkv_bias=qkv_bias,
        norm_layer=partial(nn.LayerNorm, eps=norm_eps),
        act_layer=act_layer,
        pre_norm=pre_norm,
        init_values=init_values,
        reg_tokens=reg_tokens,
        num_classes=0,
        global_pool="token",
    )


@register_vit
def vit_tiny(
    patch_size: int = 16, img_size: int = 224, num_heads: int = 3, **kwargs: Any
) -> VisionTransformer:
    """ViT-Ti (DeiT): embed 192, depth 12, 3 heads."""
    return vit(192, 12, num_heads, patch_size, img_size, **kwargs)


@register_vit
def vit_small(
    patch_size: int = 16, img_size: int = 224, num_heads: int = 6, **kwargs: Any
) -> VisionTransformer:
    """ViT-S: embed 384, depth 12; 6 heads as in DeiT/timm (MVP's and MoCo v3's use 12)."""
    return vit(384, 12, num_heads, patch_size, img_size, **kwargs)


@register_vit
def vit_base(
    patch_size: int = 16, img_size: int = 224, num_heads: int = 12, **kwargs: Any
) -> VisionTransformer:
    """ViT-B: embed 768, depth 12, 12 heads."""
    return vit(768, 12, num_heads, patch_size, img_size, **kwargs)


@register_vit
def vit_large(
    patch_size: int = 16, img_size: int = 224, num_heads: int = 16, **kwargs: Any
) -> VisionTransformer:
    """ViT-L: embed 1024, depth 24, 16 heads."""
    return vit(1024, 24, num_heads, patch_size, img_size, **kwargs)


_ARCH_NAME = re.compile(r"^(?P<builder>vit(?:_[a-z]+)?)_patch(?P<patch>\d+)$")


def parse_arch(arch: str) -> tuple[str, int]:
    """`vit_small_patch16` → (`vit_small`, 16)."""
    m = _ARCH_NAME.match(arch)
    if m is None or m["builder"] not in VIT_BUILDERS:
        known = ", ".join(f"{b}_patch{{P}}" for b in VIT_BUILDERS)
        raise ValueError(f"unknown ViT architecture {arch!r}; known: {known}")
    return m["builder"], int(m["patch"])


def build_vit(arch: str, **kwargs: Any) -> VisionTransformer:
    """Build `arch` (e.g. `vit_small_patch16`) with builder arguments (img_size, num_heads...)."""
    builder, patch_size = parse_arch(arch)
    return VIT_BUILDERS[builder](patch_size=patch_size, **kwargs)


@dataclass(frozen=True)
class ArchFacts:
    """What a ViT state dict says about its architecture (the head count it cannot say)."""

    embed_dim: int
    depth: int
    patch_size: int
    mlp_hidden: int
    qkv_bias: bool
    class_token: bool
    reg_tokens: int
    pre_norm: bool
    layer_scale: bool

    @property
    def mlp_ratio(self) -> float:
        return self.mlp_hidden / self.embed_dim

    def differences(self, expected: ArchFacts) -> list[str]:
        """`name: this (expected that)` for each fact that differs."""
        mine, theirs = asdict(self), asdict(expected)
        return [f"{k} {mine[k]} (expected {theirs[k]})" for k in mine if mine[k] != theirs[k]]


def arch_facts(state: Mapping[str, torch.Tensor]) -> ArchFacts:
    """Read the architecture facts from a timm-style ViT state dict (model or checkpoint)."""
    blocks = {int(m[1]) for k in state if (m := re.match(r"blocks\.(\d+)\.", k))}
    needed = ("patch_embed.proj.weight", "blocks.0.attn.qkv.weight", "blocks.0.mlp.fc1.weight")
    if not blocks or any(k not in state for k in needed):
        sample = ", ".join(list(state)[:8])
        raise ValueError(f"not a timm-style ViT state dict (keys: {sample}, ...)")
    proj = state["patch_embed.proj.weight"]  # (D, 3, P, P)
    return ArchFacts(
        embed_dim=int(proj.shape[0]),
        depth=max(blocks) + 1,
        patch_size=int(proj.shape[-1]),
        mlp_hidden=int(state["blocks.0.mlp.fc1.weight"].shape[0]),
        qkv_bias="blocks.0.attn.qkv.bias" in state,
        class_token="cls_token" in state,
        reg_tokens=int(state["reg_token"].shape[1]) if "reg_token" in state else 0,
        pre_norm="norm_pre.weight" in state,
        layer_scale="blocks.0.ls1.gamma" in state,
    )


def pos_embed_grid(pos_embed: torch.Tensor, num_prefix_tokens: int) -> tuple[int, int]:
    """Patch grid of a (1, prefix + H * W, D) position embedding, assuming a square grid."""
    n = pos_embed.shape[1] - num_prefix_tokens
    side = math.isqrt(max(n, 0))
    if side * side != n:
        raise ValueError(f"position embedding of {pos_embed.shape[1]} tokens is not a square grid")
    return side, side


@functools.cache
def _meta_vit(arch: str, kwargs_items: tuple[tuple[str, Any], ...]) -> VisionTransformer:
    # On the meta device a ViT-L builds in a fraction of a second and allocates nothing.
    with torch.device("meta"):
        return build_vit(arch, **dict(kwargs_items))


def meta_vit(arch: str, **kwargs: Any) -> VisionTransformer:
    """`arch` built on the meta device (shapes only; cached): facts, feature dim, default heads."""
    return _meta_vit(arch, tuple(sorted(kwargs.items())))


@functools.cache
def standard_sizes() -> dict[tuple[int, int], str]:
    """(embed dim, depth) → builder name, for the named sizes (`vit_tiny` ... `vit_large`)."""
    sizes = {}
    for name in VIT_BUILDERS:
        if name != "vit":
            m = meta_vit(f"{name}_patch16", img_size=32)
            sizes[(m.embed_dim, len(m.blocks))] = name
    return sizes


def guess_arch(facts: ArchFacts) -> str:
    """The architecture name a checkpoint with these facts most likely has."""
    builder = standard_sizes().get((facts.embed_dim, facts.depth), "vit")
    return f"{builder}_patch{facts.patch_size}"


def arch_kwargs_from_facts(
    facts: ArchFacts, img_size: int, num_heads: int | None
) -> tuple[str, dict[str, Any]]:
    """(arch, builder kwargs) that rebuild a checkpoint with these facts.

    The head count cannot be read from weights: `num_heads` if given, else the named size's default
    (for a non-standard size, one head per 64 channels).
    """
    arch = guess_arch(facts)
    builder, _ = parse_arch(arch)
    kwargs: dict[str, Any] = {}
    if builder == "vit":
        kwargs.update(embed_dim=facts.embed_dim, depth=facts.depth)
        kwargs["num_heads"] = num_heads or max(1, facts.embed_dim // 64)
    elif num_heads:
        kwargs["num_heads"] = num_heads
    if facts.mlp_ratio != 4.0:
        kwargs["mlp_ratio"] = facts.mlp_ratio
    if not facts.qkv_bias:
        kwargs["qkv_bias"] = False
    if facts.pre_norm:
        kwargs["pre_norm"] = True
    if facts.layer_scale:
        kwargs["init_values"] = 1e-5  # the value is overwritten by the checkpoint's gammas
    if facts.reg_tokens:
        kwargs["reg_tokens"] = facts.reg_tokens
    kwargs["img_size"] = img_size
    return arch, kwargs


def describe(arch: str, **kwargs: Any) -> str:
    """`ViT embed 384, depth 12, 12 heads, patch 16` for messages and listings."""
    m = meta_vit(arch, **{"img_size": 224, **kwargs})
    p = m.patch_embed.patch_size[0]
    heads = m.blocks[0].attn.num_heads
    return f"ViT embed {m.embed_dim}, depth {len(m.blocks)}, {heads} heads, patch {p}"
