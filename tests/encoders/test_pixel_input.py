"""PixelInput: the pixel actor-critic's trainable input layers over stored frozen features."""

from __future__ import annotations

import torch
from conftest import make_timm_vit

from mvp.encoders import FrozenEncoder, PixelInput
from mvp.rl.networks import ActorCritic


def _encoder() -> FrozenEncoder:
    return FrozenEncoder(make_timm_vit(), (0.5,) * 3, (0.5,) * 3, dtype="fp32")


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
