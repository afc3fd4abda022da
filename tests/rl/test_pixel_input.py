"""PixelInput: the pixel actor-critic's trainable input layers over stored frozen features."""

from __future__ import annotations

from functools import partial

import torch
from timm.models.vision_transformer import VisionTransformer
from torch import nn

from mvp.encoders import FrozenEncoder
from mvp.rl.networks import ActorCritic
from mvp.rl.pixel_input import PixelInput


def _encoder() -> FrozenEncoder:
    torch.manual_seed(0)
    vit = VisionTransformer(
        img_size=32,
        patch_size=8,
        embed_dim=32,
        depth=2,
        num_heads=2,
        num_classes=0,
        norm_layer=partial(nn.LayerNorm, eps=1e-6),
    )
    with torch.no_grad():  # a final norm that is not the identity, so its copy can be checked
        vit.norm.weight.uniform_(0.5, 1.5)
        vit.norm.bias.uniform_(-0.5, 0.5)
    return FrozenEncoder(vit, (0.5,) * 3, (0.5,) * 3, dtype="fp32")


def test_shapes_and_keys():
    net = PixelInput.from_encoder(_encoder(), proprio_dim=9)
    assert net.keys == ("features", "proprio") and net.out_dim == 256
    out = net({"features": torch.randn(5, 32), "proprio": torch.randn(5, 9)})
    assert out.shape == (5, 256)


def test_layernorm_is_trainable_and_initialised_from_the_encoder():
    encoder = _encoder()
    net = PixelInput.from_encoder(encoder, proprio_dim=9)
    torch.testing.assert_close(net.norm.weight, encoder.norm.weight)
    torch.testing.assert_close(net.norm.bias, encoder.norm.bias)
    assert net.norm.eps == encoder.norm.eps
    assert all(p.requires_grad for p in net.parameters())
    features = encoder(torch.randint(0, 256, (4, 3, 32, 32), dtype=torch.uint8))
    net({"features": features, "proprio": torch.randn(4, 9)}).square().sum().backward()
    assert net.norm.weight.grad is not None and net.norm.weight.grad.abs().sum() > 0
    assert encoder.norm.weight.grad is None  # the frozen encoder's norm is another tensor


def test_plugs_into_the_actor_critic():
    model = ActorCritic(PixelInput.from_encoder(_encoder(), proprio_dim=9), action_dim=7)
    assert model.obs_keys == ("features", "proprio")
    obs = {"features": torch.randn(3, 32), "proprio": torch.randn(3, 9)}
    actions, log_probs, values = model.act(obs)
    assert actions.shape == (3, 7) and log_probs.shape == values.shape == (3,)
