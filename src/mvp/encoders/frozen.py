"""The frozen encoder: uint8 images → one feature vector per image, read out of a backbone.

MVP (docs/encoders.md) feeds the policy the CLS token *before* the ViT's final LayerNorm and puts a
trainable LayerNorm, initialised from that final norm, in front of the policy's first Linear. So
the encoder keeps its final norm aside (`norm`, frozen) for the policy to copy
(`trainable_norm()`), and runs the blocks only.

Other backbones are frozen the same way through a declared readout (`READOUTS`): a ViT's CLS
token (`cls`, MVP's), its patch tokens averaged (`mean`: MAE's global-pool variants, whose
checkpoints hold `fc_norm`, the norm that follows the pooling), or any timm model's last feature
map averaged over space (`pool`: a ResNet, a ConvNeXt); a backbone without a final norm gives the
policy a fresh LayerNorm.
"""

from __future__ import annotations

import copy
import hashlib
import os
import warnings
from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from timm.models.vision_transformer import VisionTransformer
from torch import nn

from mvp.encoders.loading import (
    TIMM_IMAGE_SIZE,
    TIMM_PREFIX,
    LoadReport,
    load_timm_backbone,
    load_vit,
)
from mvp.machine import cpu_flags

DType = Literal["auto", "fp32", "bf16"]
Readout = Literal["auto", "cls", "mean", "pool"]
READOUTS = ("auto", "cls", "mean", "pool")
"""How features are read out of the backbone's last layer (before any final norm): `cls`, a
ViT's class token; `mean`, a ViT's patch tokens averaged; `pool`, a feature map (N, C, h, w)
averaged over space; `auto`, `cls` for a ViT (`mean` where its weights hold `fc_norm`), `pool`
for any other backbone."""


def bf16_native(device: torch.device) -> bool:
    """Whether `device` computes bf16 matmuls natively (so bf16 autocast is a speed-up).

    CPUs: oneDNN and AVX512-BF16 or AMX (without them bf16 is emulated, slower than fp32).
    """
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        native = {"avx512_bf16", "amx_bf16"} & cpu_flags()
        return torch.backends.mkldnn.is_available() and bool(native)
    return False


DEFAULT_CHUNK = {"cpu": 128, "cuda": 256}
"""Images per forward pass by device type, where the caller names none. On 2 CPU cores
`cpu_tiny` at 64 px encodes 256 images 1.37x faster in chunks of 128 than in one pass, with
bitwise the same features (docs/benchmarks.md, "Pixel PPO without native bf16")."""


class FrozenEncoder(nn.Module):
    """A frozen backbone that turns uint8 images (N, 3, H, W) into features (N, D).

    Images are resized to `image_size` if needed, scaled to [0, 1], normalised with the weights'
    own mean/std, and run in chunks of `chunk_size` without gradients; with `dtype="auto"`, under
    bf16 autocast where the hardware has native bf16. Features are float32, read out by
    `readout` (`READOUTS`). `backbone` is a timm VisionTransformer, or any timm model whose
    `forward_features` returns a feature map (then `image_size` names its input side).

    `compile=True` runs the backbone through `torch.compile` (inductor, the frozen weights
    folded into the graph, attention as plain matrix products, which beat the fused kernel at
    these token counts on a CPU): the same features as eager within float rounding (fp32:
    a relative 1e-6, tests/encoders/test_frozen.py), faster once compiled (docs/benchmarks.md,
    "The frozen encoder at its bound"), and each new chunk shape costs a compilation of some
    seconds. Where compilation fails (no C++ compiler, say), it says so once and runs eager.
    """

    def __init__(
        self,
        vit: nn.Module,
        mean: Sequence[float],
        std: Sequence[float],
        chunk_size: int | None = None,
        dtype: DType = "auto",
        name: str = "",
        load_report: LoadReport | None = None,
        compile: bool = False,
        readout: Readout = "auto",
        image_size: int | None = None,
    ):
        super().__init__()
        if dtype not in ("auto", "fp32", "bf16"):
            raise ValueError(f"dtype must be 'auto', 'fp32' or 'bf16', not {dtype!r}")
        if chunk_size is not None and chunk_size < 1:
            raise ValueError(f"chunk_size must be positive (or None), got {chunk_size}")
        self.name = name
        self.chunk_size = chunk_size
        self.dtype_mode = dtype
        self.load_report = load_report
        self.readout = _resolve_readout(vit, readout, load_report, name)
        if isinstance(vit, VisionTransformer):
            # The final norm (fc_norm after pooling in global-pool ViTs): frozen here, copied
            # trainable by the policy; replaced so forward_features ends at the last block.
            if self.readout == "mean" and not isinstance(vit.fc_norm, nn.Identity):
                self.norm, vit.fc_norm = vit.fc_norm, nn.Identity()
            else:
                self.norm = vit.norm
            vit.norm = nn.Identity()
            self._side = vit.patch_embed.img_size[0]
            self._dim = vit.embed_dim
        else:
            if image_size is None:
                raise ValueError(f"{name or type(vit).__name__}: give its input image_size")
            self.norm = None  # no final norm: the policy starts a LayerNorm of its own
            self._side = image_size
            self._dim = vit.num_features
        self.vit = vit
        self.register_buffer(
            "mean", torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1), False
        )
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1), False)
        self.requires_grad_(False)
        self.trainable = False
        self.compiled = compile
        self._compiled_features = None  # made on first use, on the encoder's final device
        if compile:
            for block in getattr(vit, "blocks", ()):
                if hasattr(block.attn, "fused_attn"):
                    block.attn.fused_attn = False
        self.eval()

    def unfreeze(self) -> FrozenEncoder:
        """Let gradients reach the backbone (end-to-end training, the paper's ablation).

        Not the final norm: it stays aside, as the policy trains its own copy.
        """
        if self.compiled:
            raise ValueError(
                "a compiled encoder (--encoder-compile) is frozen into its graph: train end to "
                "end (--unfreeze) without --encoder-compile"
            )
        self.vit.requires_grad_(True)
        self.trainable = True
        return self

    def fingerprint(self) -> str:
        """SHA-256 of the weights (names, shapes, dtypes and values): the encoder's identity."""
        digest = hashlib.sha256()
        for key, tensor in sorted(self.state_dict().items()):
            t = tensor.detach().to("cpu").contiguous()
            digest.update(f"{key}:{tuple(t.shape)}:{t.dtype};".encode())
            digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
        return digest.hexdigest()

    @property
    def out_dim(self) -> int:
        return self._dim

    @property
    def image_size(self) -> int:
        return self._side

    @property
    def device(self) -> torch.device:
        return self.mean.device

    @property
    def uses_bf16(self) -> bool:
        if self.dtype_mode == "auto":
            return bf16_native(self.device)
        return self.dtype_mode == "bf16"

    @property
    def precision(self) -> str:
        """What the features are computed in: "bf16" or "fp32" (`auto` resolved)."""
        return "bf16" if self.uses_bf16 else "fp32"

    def train(self, mode: bool = True) -> FrozenEncoder:
        # Frozen means eval mode always: a parent's .train() must not switch on dropout etc.
        return super().train(False)

    def trainable_norm(self) -> nn.LayerNorm:
        """A trainable copy of the backbone's final LayerNorm (for the policy's input layer); a
        fresh LayerNorm where the backbone has none."""
        if self.norm is None:
            return nn.LayerNorm(self.out_dim)
        return copy.deepcopy(self.norm).requires_grad_(True)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 (N, 3, H, W) → float32 (N, D)."""
        if images.dtype != torch.uint8 or images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(
                f"expected uint8 images (N, 3, H, W), got {images.dtype} {tuple(images.shape)}"
            )
        if images.shape[0] == 0:
            return torch.zeros(0, self.out_dim, device=self.device)
        # no_grad rather than inference_mode: features are stored and later fed to trainable
        # layers, and inference-mode tensors cannot be saved for backward. Unfrozen, gradients
        # flow wherever the caller enables them (the PPO update; not the rollout).
        with torch.set_grad_enabled(self.trainable and torch.is_grad_enabled()):
            chunk = self.chunk_size
            if chunk is None:
                chunk = DEFAULT_CHUNK.get(self.device.type, 256)
            return torch.cat([self._features(c) for c in images.split(chunk)])

    def _features(self, images: torch.Tensor) -> torch.Tensor:
        x = images.to(self.device, non_blocking=True).float()  # (n, 3, H, W) in [0, 255]
        size = self.image_size
        if x.shape[-2:] != (size, size):
            x = F.interpolate(x, (size, size), mode="bilinear", antialias=True, align_corners=False)
        x = (x / 255.0 - self.mean) / self.std
        with torch.autocast(self.device.type, torch.bfloat16, enabled=self.uses_bf16):
            out = self._blocks(x)  # ViT: (n, prefix + L, D) before the final norm; else a map
        if self.readout == "cls":
            return out[:, 0].float()  # (n, D): the class token
        if self.readout == "mean":
            return out[:, self.vit.num_prefix_tokens :].float().mean(1)  # the patch tokens
        # timm's own pooling of the model's last features (a spatial mean for CNNs, whatever
        # its layout), before any classifier.
        return self.vit.forward_head(out.float(), pre_logits=True)

    def _blocks(self, x: torch.Tensor) -> torch.Tensor:
        if not self.compiled or torch.is_grad_enabled():
            return self.vit.forward_features(x)
        # torch's compiler stack only once compilation is asked for
        from torch._dynamo.exc import BackendCompilerFailed
        from torch._inductor.exc import InductorError  # as above

        if self._compiled_features is None:
            # Freezing folds the weights into the graph (constants, pre-packed for the matmul
            # library): right for a frozen encoder, and why compiled encoders are never unfrozen.
            self._compiled_features = torch.compile(
                self.vit.forward_features, dynamic=False, options={"freezing": True}
            )
        try:
            return self._compiled_features(x)
        except (BackendCompilerFailed, InductorError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            warnings.warn(
                f"torch.compile could not compile the encoder ({first}); it runs eager from "
                "here on, with the same features, at eager speed (a C++ compiler on PATH, or "
                "CXX naming one, lets inductor compile; or drop --encoder-compile)",
                RuntimeWarning,
                stacklevel=2,
            )
            self.compiled = False
            return self.vit.forward_features(x)


def _resolve_readout(
    backbone: nn.Module, readout: str, report: LoadReport | None, name: str
) -> str:
    if readout not in READOUTS:
        raise ValueError(f"unknown readout {readout!r}; choose one of {', '.join(READOUTS)}")
    vit = isinstance(backbone, VisionTransformer)
    if readout == "auto":
        if not vit:
            return "pool"
        pooled = (report is not None and report.norm_from == "fc_norm") or not isinstance(
            backbone.fc_norm, nn.Identity
        )  # a global-pool ViT: its final norm follows the tokens' mean
        return "cls" if backbone.has_class_token and not pooled else "mean"
    if vit and readout == "pool":
        raise ValueError(f"{name}: a ViT's tokens are read by `cls` or `mean`, not `pool`")
    if not vit and readout != "pool":
        raise ValueError(
            f"{name}: {type(backbone).__name__} gives a feature map, read by `pool` "
            f"(not `{readout}`)"
        )
    if vit and readout == "cls" and not backbone.has_class_token:
        raise ValueError(f"{name} has no class token: read it by `mean`")
    return readout


def load_encoder(
    name_or_path: str | os.PathLike,
    image_size: int | None = None,
    *,
    path: str | os.PathLike | None = None,
    num_heads: int | None = None,
    seed: int = 0,
    random_weights: bool = False,
    chunk_size: int | None = None,
    dtype: DType = "auto",
    device: str | torch.device = "cpu",
    compile: bool = False,
    readout: Readout = "auto",
) -> FrozenEncoder:
    """The frozen encoder of registered weights (`mvp encoders list`) or of a checkpoint file.

    Args:
        name_or_path: `arch.tag` (or timm's name of the same weights), or a checkpoint path.
        image_size: encoder input side (default: the weights' own); position embeddings are
            resampled, and images of another size are resized to it.
        path: the local file of a registered name (else $MVP_WEIGHTS_DIR, else the hub).
        num_heads: head count of a file loaded by path that does not state it.
        seed: seed of `random` weights.
        random_weights: the architecture of `name_or_path` with random weights from `seed`.
        chunk_size: images per forward pass; None: the device's (`DEFAULT_CHUNK`).
        dtype: `auto` (bf16 autocast where native), `fp32` or `bf16`.
        device: where the encoder runs.
        compile: run the blocks through `torch.compile` (FrozenEncoder).
        readout: how features are read out (`READOUTS`).

    `timm:MODEL` names any timm backbone (e.g. `timm:resnet18`), with its weights from `path`
    (a state dict: .safetensors, or a .pth read with weights_only) or random from `seed`;
    nothing is downloaded.
    """
    if os.fspath(name_or_path).startswith(TIMM_PREFIX):
        model, mean, std, report = load_timm_backbone(
            os.fspath(name_or_path), path=path, seed=seed, random_weights=random_weights
        )
        side = image_size or TIMM_IMAGE_SIZE
        return FrozenEncoder(
            model,
            mean,
            std,
            chunk_size,
            dtype,
            os.fspath(name_or_path),
            report,
            compile,
            readout,
            image_size=side,
        ).to(device)
    vit, spec, report = load_vit(
        name_or_path,
        image_size,
        path=path,
        num_heads=num_heads,
        seed=seed,
        random_weights=random_weights,
    )
    return FrozenEncoder(
        vit,
        spec.mean,
        spec.std,
        chunk_size,
        dtype,
        name=spec.name,
        load_report=report,
        compile=compile,
        readout=readout,
    ).to(device)
