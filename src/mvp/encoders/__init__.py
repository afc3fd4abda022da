"""Visual encoders: ViT builders, named weight sources, safe loading, the frozen encoder.

from mvp.encoders import load_encoder

encoder = load_encoder("vit_small_patch16.mae_hoi", image_size=64)  # $MVP_WEIGHTS_DIR
features = encoder(obs["pixels"])  # uint8 (N, 3, H, W) → (N, 384), once per env step

The policy's trainable input layers over these features are `mvp.rl.pixel_input.PixelInput`.
"""

from __future__ import annotations

from mvp.encoders.frozen import FrozenEncoder, bf16_native, load_encoder
from mvp.encoders.loading import (
    Checkpoint,
    EncoderWeightsError,
    LoadReport,
    convert_checkpoint,
    load_vit,
    read_checkpoint,
    read_encoder_metadata,
    save_encoder_weights,
)
from mvp.encoders.vit import VIT_BUILDERS, build_vit, register_vit
from mvp.encoders.weights import (
    WEIGHTS,
    WEIGHTS_DIR_ENV,
    WeightSpec,
    find_weights,
    register_weights,
)

__all__ = [
    "VIT_BUILDERS",
    "WEIGHTS",
    "WEIGHTS_DIR_ENV",
    "Checkpoint",
    "EncoderWeightsError",
    "FrozenEncoder",
    "LoadReport",
    "WeightSpec",
    "bf16_native",
    "build_vit",
    "convert_checkpoint",
    "find_weights",
    "load_encoder",
    "load_vit",
    "read_checkpoint",
    "read_encoder_metadata",
    "register_vit",
    "register_weights",
    "save_encoder_weights",
]
