"""The MAE model: patches, masking, loss, position embeddings, the timm-style encoder export."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from timm.models.vision_transformer import VisionTransformer

from mvp.encoders import read_encoder_metadata
from mvp.pretrain.mae import (
    MAE_PRESETS,
    MaskedAutoencoderViT,
    build_mae,
    get_2d_sincos_pos_embed,
    save_encoder,
)


def tiny(**kwargs) -> MaskedAutoencoderViT:
    defaults = dict(
        img_size=32,
        patch_size=8,
        embed_dim=32,
        depth=2,
        num_heads=2,
        decoder_embed_dim=16,
        decoder_depth=1,
        decoder_num_heads=2,
    )
    return MaskedAutoencoderViT(**{**defaults, **kwargs})


def test_patchify_unpatchify_round_trip() -> None:
    model = tiny()
    imgs = torch.randn(3, 3, 32, 32)
    patches = model.patchify(imgs)
    assert patches.shape == (3, 16, 8 * 8 * 3)
    assert torch.equal(model.unpatchify(patches), imgs)
    # Patch 1 is the second patch of the first row, pixels ordered (row, column, channel).
    assert torch.equal(patches[0, 1].view(8, 8, 3), imgs[0, :, 0:8, 8:16].permute(1, 2, 0))


@pytest.mark.parametrize("mask_ratio, kept", [(0.75, 4), (0.6, 6), (0.0, 16), (0.9, 2)])
def test_random_masking_keeps_exactly_round_of_the_ratio(mask_ratio: float, kept: int) -> None:
    model = tiny()
    x = torch.randn(5, 16, 7)  # (N, L, D)
    torch.manual_seed(0)
    x_masked, mask, ids_restore = model.random_masking(x, mask_ratio)
    assert x_masked.shape == (5, kept, 7)
    assert torch.equal(mask.sum(dim=1), torch.full((5,), 16.0 - kept))
    for n in range(5):
        visible = torch.nonzero(mask[n] == 0).squeeze(1)
        # The kept tokens are exactly the unmasked ones (in shuffled order).
        assert sorted(map(tuple, x_masked[n].tolist())) == sorted(
            map(tuple, x[n, visible].tolist())
        )
        # ids_restore puts [kept, then removed] back into patch order.
        ids_shuffle = torch.argsort(ids_restore[n])
        assert torch.equal(x[n, ids_shuffle[:kept]], x_masked[n])
        full = torch.cat([x_masked[n], torch.zeros(16 - kept, 7)])
        restored = full[ids_restore[n]]
        assert torch.equal(restored[visible], x[n, visible])
        assert torch.equal(mask[n], (ids_restore[n] >= kept).float())


def test_masks_differ_between_images() -> None:
    torch.manual_seed(1)
    _, mask, _ = tiny().random_masking(torch.randn(8, 16, 4), 0.75)
    assert len({tuple(m.tolist()) for m in mask}) > 1


def test_loss_only_on_masked_patches() -> None:
    model = tiny()
    imgs = torch.randn(2, 3, 32, 32)
    torch.manual_seed(0)
    loss, pred, mask = model(imgs)
    visible = (mask == 0).unsqueeze(-1)
    changed_visible = torch.where(visible, pred + 100.0, pred)
    assert torch.equal(model.forward_loss(imgs, changed_visible, mask), loss)
    changed_masked = torch.where(visible, pred, pred + 1.0)
    assert model.forward_loss(imgs, changed_masked, mask) > loss
    # The loss is the mean over removed patches of the per-patch MSE.
    per_patch = ((pred - model.target(imgs)) ** 2).mean(-1)
    torch.testing.assert_close(loss, per_patch[mask.bool()].mean())


def test_norm_pix_loss_target() -> None:
    imgs = torch.rand(2, 3, 32, 32) * 4 + 3
    model = tiny(norm_pix_loss=True)
    target = model.target(imgs)
    patches = model.patchify(imgs)
    expected = (patches - patches.mean(-1, keepdim=True)) / (
        patches.var(-1, keepdim=True) + 1e-6
    ).sqrt()
    torch.testing.assert_close(target, expected)
    torch.testing.assert_close(target.mean(-1), torch.zeros(2, 16), atol=1e-5, rtol=0)
    torch.testing.assert_close(target.var(-1), torch.ones(2, 16), atol=1e-3, rtol=0)
    assert torch.equal(tiny(norm_pix_loss=False).target(imgs), patches)


def _reference_sincos(embed_dim: int, grid_size: int) -> np.ndarray:
    # facebookresearch/mae util/pos_embed.py, with the CLS row.
    def one_d(d: int, pos: np.ndarray) -> np.ndarray:
        omega = 1.0 / 10000 ** (np.arange(d // 2, dtype=np.float64) / (d / 2.0))
        out = np.einsum("m,d->md", pos.reshape(-1), omega)
        return np.concatenate([np.sin(out), np.cos(out)], axis=1)

    grid = np.meshgrid(np.arange(grid_size, dtype=np.float32), np.arange(grid_size))
    grid = np.stack(grid, axis=0).reshape([2, 1, grid_size, grid_size])
    emb = np.concatenate([one_d(embed_dim // 2, grid[0]), one_d(embed_dim // 2, grid[1])], axis=1)
    return np.concatenate([np.zeros([1, embed_dim]), emb], axis=0)


def test_fixed_sincos_position_embeddings() -> None:
    torch.testing.assert_close(
        get_2d_sincos_pos_embed(64, 7, cls_token=True).double(),
        torch.from_numpy(_reference_sincos(64, 7)),
        atol=1e-6,
        rtol=0,
    )
    model = tiny()
    assert not model.pos_embed.requires_grad and not model.decoder_pos_embed.requires_grad
    torch.testing.assert_close(
        model.pos_embed[0].double(), torch.from_numpy(_reference_sincos(32, 4)).float().double()
    )


def test_presets() -> None:
    small = MAE_PRESETS["vit_small"]
    assert (small.embed_dim, small.depth, small.num_heads, small.patch_size) == (384, 12, 12, 16)
    assert (small.decoder_embed_dim, small.decoder_depth, small.decoder_num_heads) == (512, 8, 16)
    model = build_mae("cpu_tiny")
    assert model.mask_ratio == 0.75 and model.norm_pix_loss
    tiny16 = build_mae("vit_tiny")  # ViT-Ti/16 at 64 px: 16 patches, 4 visible
    loss, pred, mask = tiny16(torch.randn(2, 3, 64, 64))
    assert pred.shape == (2, 16, 16 * 16 * 3) and mask.sum(1).tolist() == [12.0, 12.0]
    assert tiny16.arch.embed_dim == 192 and len(tiny16.blocks) == 12
    with pytest.raises(ValueError, match="unknown MAE preset"):
        build_mae("vit_huge")


def test_encoder_safetensors_loads_into_timm_vit(tmp_path) -> None:
    model = tiny()
    path = tmp_path / "encoder.safetensors"
    save_encoder(path, model, step=3)
    meta = read_encoder_metadata(path)
    assert meta["embed_dim"] == 32 and meta["patch_size"] == 8 and meta["step"] == 3
    assert meta["mean"] == [0.485, 0.456, 0.406]
    from safetensors.torch import load_file

    weights = load_file(path)
    assert not any(k.startswith("decoder") or k == "mask_token" for k in weights)
    assert {"cls_token", "pos_embed", "patch_embed.proj.weight", "norm.weight"} <= set(weights)
    assert "blocks.1.attn.qkv.weight" in weights
    vit = VisionTransformer(
        img_size=meta["img_size"],
        patch_size=meta["patch_size"],
        embed_dim=meta["embed_dim"],
        depth=meta["depth"],
        num_heads=meta["num_heads"],
        mlp_ratio=meta["mlp_ratio"],
        qkv_bias=meta["qkv_bias"],
        num_classes=0,
    )
    vit.load_state_dict(weights, strict=True)
    # Same network: with nothing masked, the CLS output matches (token order does not matter).
    imgs = torch.randn(2, 3, 32, 32)
    with torch.no_grad():
        ours, _, _ = model.forward_encoder(imgs, 0.0)
        theirs = vit.forward_features(imgs)
    torch.testing.assert_close(ours[:, 0], theirs[:, 0], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("norm_pix_loss", [True, False])
def test_reconstruction_figure_pastes_the_visible_patches(norm_pix_loss: bool) -> None:
    """By default the figure's reconstruction is the original at the visible patches and the
    model's output at the masked ones; `paste_visible=False` shows the raw output everywhere."""
    from mvp.pretrain.visualize import reconstruct

    model = tiny(norm_pix_loss=norm_pix_loss).eval()
    imgs = torch.randn(2, 3, 32, 32)
    torch.manual_seed(0)
    masked, pasted, original = reconstruct(model, imgs, 0.75, paste_visible=True)
    torch.manual_seed(0)  # the same masks
    _, raw, _ = reconstruct(model, imgs, 0.75, paste_visible=False)
    visible = (masked == original).all(dim=1, keepdim=True)  # removed patches are grey in `masked`
    assert 0.1 < visible.float().mean() < 0.5  # a quarter kept
    torch.testing.assert_close(pasted * visible, original * visible)
    torch.testing.assert_close(pasted * ~visible, raw * ~visible)
    assert not torch.allclose(raw * visible, original * visible)
