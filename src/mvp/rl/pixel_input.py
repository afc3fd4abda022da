"""The pixel actor-critic's input layers: frozen features and proprio → one vector
(docs/encoders.md, "In the PPO runner").

The frozen encoder is not in here: it runs once per env step and the rollout stores its features,
so PPO's epochs reuse them. What is trained is the LayerNorm (initialised from the ViT's final
norm, which the frozen features skipped) and two Linear projections.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from mvp.encoders.frozen import FrozenEncoder
from mvp.rl.networks import InputModule


class PixelInput(InputModule):
    """features (B, D) → LayerNorm → Linear(D, 128); proprio (B, P) → Linear(P, 128); concat."""

    keys = ("features", "proprio")

    def __init__(
        self,
        feature_dim: int,
        proprio_dim: int,
        norm: nn.LayerNorm | None = None,
        embed_dim: int = 128,
    ):
        super().__init__()
        if norm is not None and tuple(norm.normalized_shape) != (feature_dim,):
            raise ValueError(f"norm is over {tuple(norm.normalized_shape)}, not ({feature_dim},)")
        # A copy: training it must not change the encoder's (frozen) final norm.
        self.norm = copy.deepcopy(norm) if norm is not None else nn.LayerNorm(feature_dim, eps=1e-6)
        self.norm.requires_grad_(True)
        self.feature_proj = nn.Linear(feature_dim, embed_dim)
        self.proprio_proj = nn.Linear(proprio_dim, embed_dim)
        self.out_dim = 2 * embed_dim

    @classmethod
    def from_encoder(cls, encoder: FrozenEncoder, proprio_dim: int) -> PixelInput:
        """Input layers for `encoder`'s features, the LayerNorm initialised from its final norm."""
        return cls(encoder.out_dim, proprio_dim, encoder.trainable_norm())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        features = self.feature_proj(self.norm(obs["features"]))  # (B, 128)
        proprio = self.proprio_proj(obs["proprio"])  # (B, 128)
        return torch.cat([features, proprio], dim=-1)  # (B, 256)


class EncoderPixelInput(InputModule):
    """pixels (B, 3, H, W) uint8 → the encoder, trained end to end → PixelInput's layers.

    The paper's `--unfreeze` ablation: the rollout stores images instead of features and every
    PPO minibatch runs the ViT forward and backward, so the update costs 10 epochs of encoder
    training per iteration and its activation memory grows with the minibatch.
    """

    keys = ("pixels", "proprio")

    def __init__(self, encoder: FrozenEncoder, proprio_dim: int):
        super().__init__()
        self.encoder = encoder.unfreeze()
        self.head = PixelInput.from_encoder(encoder, proprio_dim)
        self.out_dim = self.head.out_dim

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        features = self.encoder(obs["pixels"])
        return self.head({"features": features, "proprio": obs["proprio"]})
