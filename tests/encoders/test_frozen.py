"""The frozen encoder: preprocessing, chunking, precision, and that nothing in it trains."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from conftest import make_timm_vit, normalise, random_images, reference_features

from mvp.encoders import FrozenEncoder, bf16_native
from mvp.encoders.frozen import DEFAULT_CHUNK

MEAN, STD = (0.2, 0.4, 0.6), (0.1, 0.2, 0.3)


@pytest.fixture
def pair():
    """(encoder, an identical timm ViT kept intact for reference)."""
    return FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="fp32"), make_timm_vit()


def test_uint8_input_is_scaled_and_normalised_with_the_weights_mean_std(pair):
    encoder, vit = pair
    images = random_images(4, 32)
    with torch.no_grad():
        expected = reference_features(vit, normalise(images, MEAN, STD))
        imagenet = reference_features(vit, normalise(images, (0.485, 0.456, 0.406), (0.229,) * 3))
    torch.testing.assert_close(encoder(images), expected, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(encoder(images), imagenet, atol=1e-3)


def test_other_image_sizes_are_resized(pair):
    encoder, vit = pair
    images = random_images(3, 48)
    resized = F.interpolate(
        images.float(), (32, 32), mode="bilinear", antialias=True, align_corners=False
    )
    with torch.no_grad():
        expected = reference_features(vit, normalise(resized, MEAN, STD))  # float input
    torch.testing.assert_close(encoder(images), expected, rtol=1e-5, atol=1e-5)


def test_chunks_give_the_same_features_as_one_batch(pair):
    encoder, _ = pair
    images = random_images(7, 32)
    whole = encoder(images)
    encoder.chunk_size = 3  # 3 + 3 + 1
    torch.testing.assert_close(encoder(images), whole, rtol=1e-5, atol=1e-5)
    assert encoder(images[:0]).shape == (0, 32)


def test_without_a_chunk_size_a_cpu_encoder_runs_in_the_cpu_default(pair, monkeypatch):
    encoder, _ = pair
    assert encoder.chunk_size is None and DEFAULT_CHUNK["cpu"] == 128
    sizes = []
    features = encoder._features
    monkeypatch.setattr(encoder, "_features", lambda c: sizes.append(len(c)) or features(c))
    encoder(random_images(300, 32))
    assert sizes == [128, 128, 44]
    with pytest.raises(ValueError, match="chunk_size must be positive"):
        FrozenEncoder(make_timm_vit(), MEAN, STD, chunk_size=0)


def test_nothing_requires_grad_and_it_stays_in_eval_mode(pair):
    encoder, _ = pair
    assert not any(p.requires_grad for p in encoder.parameters())
    encoder.train()
    assert not encoder.training and not any(m.training for m in encoder.modules())
    features = encoder(random_images(2, 32))
    assert not features.requires_grad and features.dtype == torch.float32
    # the stored features can feed trainable layers (no inference-mode tensors)
    layer = torch.nn.Linear(32, 2)
    layer(features).sum().backward()
    assert layer.weight.grad is not None


def test_final_norm_is_exposed_and_a_trainable_copy_is_separate(pair):
    encoder, vit = pair
    torch.testing.assert_close(encoder.norm.weight, vit.norm.weight)
    norm = encoder.trainable_norm()
    assert all(p.requires_grad for p in norm.parameters())
    with torch.no_grad():
        norm.weight.add_(1.0)
    torch.testing.assert_close(encoder.norm.weight, vit.norm.weight)  # the encoder's is untouched
    assert not encoder.norm.weight.requires_grad
    assert encoder.out_dim == 32 and encoder.image_size == 32


def test_bf16_autocast_is_close_to_fp32():
    vit = make_timm_vit()
    fp32 = FrozenEncoder(vit, MEAN, STD, dtype="fp32")
    bf16 = FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="bf16")
    images = random_images(4, 32)
    a, b = fp32(images), bf16(images)
    assert b.dtype == torch.float32 and bf16.uses_bf16 and not fp32.uses_bf16
    assert (a - b).abs().max() < 0.05 * a.abs().max()
    auto = FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="auto")
    assert auto.uses_bf16 == bf16_native(torch.device("cpu"))


def test_bad_input_and_options_are_refused(pair):
    encoder, _ = pair
    with pytest.raises(ValueError, match="expected uint8 images"):
        encoder(torch.zeros(1, 3, 32, 32))
    with pytest.raises(ValueError, match="expected uint8 images"):
        encoder(torch.zeros(1, 32, 32, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="dtype must be"):
        FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="fp16")


def test_a_compiled_encoder_gives_eager_features_and_stays_frozen():
    eager = FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="fp32")
    compiled = FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="fp32", compile=True)
    images = random_images(6, 32)
    torch.testing.assert_close(compiled(images), eager(images), rtol=1e-5, atol=1e-5)
    assert compiled.compiled and compiled._compiled_features is not None
    assert all(not p.requires_grad for p in compiled.parameters())
    with pytest.raises(ValueError, match="without --encoder-compile"):
        compiled.unfreeze()


def test_a_compilation_that_fails_says_so_and_runs_eager(monkeypatch):
    import torch._dynamo.exc

    def fails(*args, **kwargs):
        raise torch._dynamo.exc.BackendCompilerFailed(fails, RuntimeError("no C++ compiler"), None)

    monkeypatch.setattr(torch, "compile", lambda fn, **kwargs: fails)
    encoder = FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="fp32", compile=True)
    eager = FrozenEncoder(make_timm_vit(), MEAN, STD, dtype="fp32")
    images = random_images(3, 32)
    with pytest.warns(RuntimeWarning, match="could not compile the encoder.*runs eager"):
        features = encoder(images)
    torch.testing.assert_close(features, eager(images), rtol=1e-5, atol=1e-5)
    assert not encoder.compiled


# -- other backbones, through a declared readout ---------------------------------------------------
def test_a_timm_resnet_is_frozen_through_its_pooled_feature_map(tmp_path):
    """Any timm backbone: a small ResNet at 64 px, its weights from a state dict file (its
    classifier ignored), read out as the spatial mean of its last feature map; the policy's input
    layer gets a LayerNorm of its own, since a ResNet has no final norm."""
    import safetensors.torch
    import timm

    from mvp.encoders import load_encoder
    from mvp.rl.pixel_input import PixelInput

    torch.manual_seed(3)
    reference = timm.create_model("resnet10t", pretrained=False, num_classes=5).eval()
    path = tmp_path / "resnet10t.safetensors"
    safetensors.torch.save_file(reference.state_dict(), str(path))
    encoder = load_encoder("timm:resnet10t", image_size=64, path=str(path), dtype="fp32")
    assert (encoder.readout, encoder.out_dim, encoder.image_size) == ("pool", 512, 64)
    images = random_images(3, 64)
    cfg = reference.pretrained_cfg
    with torch.no_grad():
        x = normalise(images, cfg["mean"], cfg["std"])
        expected = reference.forward_head(reference.forward_features(x), pre_logits=True)
    torch.testing.assert_close(encoder(images), expected, rtol=1e-5, atol=1e-5)
    assert sorted(encoder.load_report.ignored) == ["fc.bias", "fc.weight"]
    assert not any(p.requires_grad for p in encoder.parameters())
    norm = encoder.trainable_norm()
    assert norm.normalized_shape == (512,) and norm.weight.requires_grad
    head = PixelInput.from_encoder(encoder, proprio_dim=7)
    out = head({"features": encoder(images), "proprio": torch.zeros(3, 7)})
    assert out.shape == (3, head.out_dim)


def test_random_timm_backbones_are_seeded_and_weights_are_never_downloaded():
    from mvp.encoders import EncoderWeightsError, load_encoder

    a = load_encoder("timm:resnet10t", image_size=64, random_weights=True, seed=1)
    b = load_encoder("timm:resnet10t", image_size=64, random_weights=True, seed=1)
    c = load_encoder("timm:resnet10t", image_size=64, random_weights=True, seed=2)
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()
    with pytest.raises(EncoderWeightsError, match="--encoder-path FILE.*--encoder-random"):
        load_encoder("timm:resnet10t", image_size=64)
    with pytest.raises(EncoderWeightsError, match="timm has no model 'resnet_nosuch'"):
        load_encoder("timm:resnet_nosuch", random_weights=True)


def test_a_global_pool_vit_checkpoint_loads_with_its_fc_norm_and_the_token_mean(tmp_path):
    """MAE's global-pool variants hold `fc_norm` (after the patch tokens' mean) and no `norm`:
    such a file loads, reads the mean of the patch tokens, and the policy's LayerNorm starts as
    that fc_norm, so LayerNorm(features) is what timm's own pooled head computes."""
    import timm

    from mvp.encoders import load_encoder

    torch.manual_seed(4)
    kwargs = dict(patch_size=8, embed_dim=48, depth=2, num_heads=3, img_size=32)
    vit = timm.create_model(
        "vit_tiny_patch16_224",
        pretrained=False,
        global_pool="avg",
        fc_norm=True,
        num_classes=0,
        **kwargs,
    ).eval()
    assert "fc_norm.weight" in vit.state_dict() and "norm.weight" not in vit.state_dict()
    path = tmp_path / "globalpool.pth"
    torch.save({"model": vit.state_dict()}, path)
    encoder = load_encoder(str(path), image_size=32, num_heads=3, dtype="fp32")
    assert encoder.readout == "mean" and encoder.load_report.norm_from == "fc_norm"
    assert "fc_norm" in encoder.load_report.summary()
    images = random_images(2, 32)
    mean, std = encoder.mean.flatten().tolist(), encoder.std.flatten().tolist()
    with torch.no_grad():
        expected = vit.forward_head(vit.forward_features(normalise(images, mean, std)), True)
        got = encoder.trainable_norm()(encoder(images))
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_readouts_that_do_not_fit_the_backbone_are_refused():
    from mvp.encoders import load_encoder

    with pytest.raises(ValueError, match="unknown readout 'max'.*auto, cls, mean, pool"):
        FrozenEncoder(make_timm_vit(), MEAN, STD, readout="max")
    with pytest.raises(ValueError, match="read by `cls` or `mean`, not `pool`"):
        FrozenEncoder(make_timm_vit(), MEAN, STD, readout="pool")
    with pytest.raises(ValueError, match="feature map, read by `pool`"):
        load_encoder("timm:resnet10t", image_size=64, random_weights=True, readout="cls")


def test_the_mean_readout_of_a_vit_averages_its_patch_tokens():
    vit, reference = make_timm_vit(), make_timm_vit()
    encoder = FrozenEncoder(vit, MEAN, STD, dtype="fp32", readout="mean")
    images = random_images(2, 32)
    with torch.no_grad():
        reference.norm = torch.nn.Identity()
        tokens = reference.forward_features(normalise(images, MEAN, STD))
    expected = tokens[:, reference.num_prefix_tokens :].mean(1)
    torch.testing.assert_close(encoder(images), expected, rtol=1e-5, atol=1e-5)


def test_a_vit_without_a_class_token_is_read_by_its_token_mean(tmp_path) -> None:
    """`auto` reads a ViT that has no class token (or a global-pool head) by the mean of its
    tokens, and refuses `cls` for it; a random draw of a global-pool file keeps that readout."""
    import timm

    from mvp.encoders import load_encoder

    kwargs = dict(patch_size=8, embed_dim=48, depth=2, num_heads=3, img_size=32, num_classes=0)
    no_cls = timm.create_model(
        "vit_tiny_patch16_224", class_token=False, global_pool="avg", **kwargs
    )
    assert FrozenEncoder(no_cls, MEAN, STD).readout == "mean"
    with pytest.raises(ValueError, match="has no class token: read it by `mean`"):
        FrozenEncoder(
            timm.create_model(
                "vit_tiny_patch16_224", class_token=False, global_pool="avg", **kwargs
            ),
            MEAN,
            STD,
            readout="cls",
        )
    pooled = timm.create_model("vit_tiny_patch16_224", global_pool="avg", fc_norm=True, **kwargs)
    path = tmp_path / "globalpool.pth"
    torch.save({"model": pooled.state_dict()}, path)
    drawn = load_encoder(str(path), image_size=32, num_heads=3, random_weights=True)
    assert drawn.readout == "mean" and drawn.load_report.format == "random"
