"""An encoder's identity (name, source, weights hash), the check that a frozen encoder still
loads the weights a policy was trained on, and the random weights a checkpoint keeps."""

from __future__ import annotations

from typing import Any

import torch

from mvp.errors import CheckpointError


def encoder_identity(encoder: Any) -> dict[str, Any] | None:
    """What a checkpoint records of its encoder: name, source, weights hash, trained or not."""
    if encoder is None:
        return None
    report = encoder.load_report
    return {
        "name": encoder.name,
        "source": report.source if report else "",
        "sha256": encoder.fingerprint(),
        "trained": encoder.trainable,
    }


RANDOM_WEIGHTS_MAX_BYTES = 256 * 2**20
"""Largest random encoder a checkpoint keeps the weights of (ViT-S is 88 MB in fp32, ViT-B 344
MB); a larger one is drawn again from its seed, and `check_encoder` refuses it if the draw
differs."""


def random_encoder_weights(encoder: Any) -> dict[str, torch.Tensor] | None:
    """The weights of a frozen encoder with random weights, for the run's checkpoint: evaluation
    and `--resume` then use the very weights the policy was trained on instead of drawing them
    again from the seed (a training process once drew other weights than every later draw of the
    same seed, docs/notes/bc-ranking.md). None for loaded weights (their file is the record),
    unfrozen encoders (part of the model's state) and encoders over RANDOM_WEIGHTS_MAX_BYTES."""
    report = getattr(encoder, "load_report", None)
    if encoder is None or encoder.trainable or report is None or report.format != "random":
        return None
    state = encoder.state_dict()
    if sum(t.numel() * t.element_size() for t in state.values()) > RANDOM_WEIGHTS_MAX_BYTES:
        return None
    return {k: t.detach().to("cpu") for k, t in state.items()}  # frozen: no copy needed


def restore_random_encoder(encoder: Any, saved: dict[str, torch.Tensor] | None) -> None:
    """Put a checkpoint's random encoder weights (`random_encoder_weights`) into `encoder`."""
    if encoder is None or not saved:
        return
    try:
        encoder.load_state_dict(saved)
    except RuntimeError as err:
        raise CheckpointError(
            f"the checkpoint's random encoder weights do not fit {encoder.name}: {err}"
        ) from err


def restore_and_check_encoder(ckpt: dict[str, Any], encoder: Any, cfg: Any) -> None:
    """The checkpoint's random encoder weights put back into `encoder` (if it kept them), then
    `check_encoder` of the result against the identity the checkpoint recorded."""
    restore_random_encoder(encoder, ckpt.get("encoder_weights"))
    check_encoder(ckpt.get("encoder"), encoder_identity(encoder), cfg)


def check_encoder(saved: dict[str, Any] | None, current: dict[str, Any] | None, cfg: Any) -> None:
    """Refuse a frozen encoder whose weights differ from those the policy was trained on.

    `saved` and `current` are `encoder_identity` records (the checkpoint's, the rebuilt
    encoder's). A moved or rewritten weights file, a changed hub file or timm init would
    otherwise give a policy features it has never seen. Unfrozen encoders are restored from the
    checkpoint.
    """
    if saved is None or current is None or saved["trained"]:
        return
    now = current["sha256"]
    if now != saved["sha256"]:
        raise CheckpointError(
            f"the run's encoder {cfg.encoder!r} now loads other weights (sha256 {now[:12]}) "
            f"than the policy was trained on ({saved['name']} from {saved['source']}, sha256 "
            f"{saved['sha256'][:12]}); put the original file back where the run's config says "
            "(mvp train --resume, mvp eval and mvp demos read the encoder from it)"
        )
