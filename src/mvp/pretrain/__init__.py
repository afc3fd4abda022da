"""MAE pre-training: the model (mae), image and video data (data), the loop (engine), figures."""

from __future__ import annotations

from mvp.pretrain.mae import MAE_PRESETS, MaskedAutoencoderViT, build_mae

__all__ = ["MAE_PRESETS", "MaskedAutoencoderViT", "build_mae"]
