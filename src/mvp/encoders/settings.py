"""The frozen-encoder settings every command shares (`mvp train`, `mvp bc train`, benches): one
set of flags, their checks, and the one call that loads the encoder they name."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import Any

import torch

from mvp.encoders.frozen import READOUTS, FrozenEncoder, load_encoder


@dataclass(kw_only=True)
class EncoderSettings:
    """The frozen encoder of a pixel run (flags `--encoder*`)."""

    encoder: str = ""
    """Frozen encoder for `--obs pixels`: a registered name (`mvp encoders list`), a checkpoint
    file (MVP .pth, MoCo-v3, our MAE .safetensors), or `timm:MODEL` (any timm backbone, e.g.
    `timm:resnet18`, its weights from --encoder-path or random)."""
    encoder_path: str = ""
    """Local weights file of a registered encoder name (else $MVP_WEIGHTS_DIR, else the hub) or
    of a `timm:` backbone (a state dict)."""
    encoder_random: bool = False
    """Keep --encoder's architecture but initialise it at random (seeded by --seed), without
    reading its weights: the paper's random-weights ablation, e.g. for our own MAE's
    architecture."""
    encoder_dtype: str = "auto"
    """Frozen-encoder precision: `auto` (bf16 where the hardware computes it natively), `fp32`
    or `bf16`; the precision it resolves to is recorded with the run."""
    encoder_compile: bool = False
    """Run the frozen encoder through `torch.compile` (inductor; its weights folded into the
    graph): the same features within float rounding, faster after a compilation of some seconds
    per batch shape (docs/benchmarks.md, "The frozen encoder at its bound"); needs a C++
    compiler, else it says so and runs eager. Not with --unfreeze."""
    encoder_readout: str = "auto"
    """How features are read out of the encoder (docs/encoders.md): `cls` (a ViT's class token
    before its final norm: MVP's), `mean` (a ViT's patch tokens averaged), `pool` (a feature
    map averaged: CNNs), `auto` (`cls` for a ViT, `mean` where its weights hold `fc_norm`,
    `pool` otherwise)."""

    def __post_init__(self) -> None:
        # An encoder file named relative to here: stored absolute, so that `mvp eval` and
        # --resume from another folder find it (registered names are left as they are).
        for name in ("encoder", "encoder_path"):
            value = getattr(self, name)
            if value and os.path.isfile(value):
                setattr(self, name, os.path.abspath(value))
        if self.encoder_dtype not in ("auto", "fp32", "bf16"):
            raise ValueError(
                f"--encoder-dtype {self.encoder_dtype!r}: choose one of auto, fp32, bf16"
            )
        if self.encoder_readout not in READOUTS:
            raise ValueError(
                f"--encoder-readout {self.encoder_readout!r}: choose one of {', '.join(READOUTS)}"
            )

    def check_encoder_obs(self, obs: str) -> None:
        """Refuse encoder flags on a state run, and a pixel run without an encoder."""
        if obs != "pixels" and (self.encoder or self.encoder_random):
            raise ValueError("--encoder is for --obs pixels; --obs state uses the oracle state")
        for flag, on in (
            ("--encoder-compile", self.encoder_compile),
            ("--encoder-readout", self.encoder_readout != "auto"),
        ):
            if obs != "pixels" and on:
                raise ValueError(f"{flag} is for pixel runs: it needs --obs pixels")
        if obs == "pixels" and not self.encoder:
            raise ValueError("--obs pixels needs --encoder NAME_OR_PATH (see `mvp encoders list`)")

    def load_encoder(
        self, image_size: int, seed: int, device: str | torch.device = "cpu", **kwargs: Any
    ) -> FrozenEncoder:
        """The frozen encoder these settings name, for `image_size` images (random weights
        seeded by `seed`); `kwargs` go to `mvp.encoders.load_encoder` (chunk_size)."""
        return load_encoder(
            self.encoder,
            image_size=image_size,
            path=self.encoder_path or None,
            dtype=self.encoder_dtype,  # type: ignore[arg-type]
            device=device,
            compile=self.encoder_compile,
            seed=seed,
            random_weights=self.encoder_random,
            readout=self.encoder_readout,  # type: ignore[arg-type]
            **kwargs,
        )


def encoder_settings(settings: EncoderSettings, pixels: bool = True) -> dict[str, Any]:
    """`settings`' encoder fields as keywords for another EncoderSettings (a bench's for the run
    it builds); with `pixels` False, none (a state run reads no encoder)."""
    if not pixels:
        return {}
    return {f.name: getattr(settings, f.name) for f in dataclasses.fields(EncoderSettings)}
