"""Every registered name: builds, has consistent facts; hub entries agree with timm's own data."""

from __future__ import annotations

import re

import pytest
import timm
import torch
from torch import nn

from mvp.cli import main as cli_main
from mvp.encoders import VIT_BUILDERS, WEIGHTS, build_vit, find_weights, load_encoder
from mvp.encoders.loading import build_for_spec
from mvp.encoders.weights import IMAGENET_MEAN, IMAGENET_STD

NAMES = list(WEIGHTS)
HUB = [n for n in NAMES if WEIGHTS[n].source == "hub"]


@pytest.mark.parametrize("name", NAMES)
def test_every_name_builds(name):
    """The architecture of every entry (hub and file ones too: no weights needed), on meta."""
    spec = WEIGHTS[name]
    with torch.device("meta"):
        vit = build_for_spec(spec)
    assert vit.embed_dim == spec.feature_dim
    assert vit.patch_embed.img_size == (spec.input_size, spec.input_size)
    assert isinstance(vit.norm, nn.LayerNorm) and vit.num_prefix_tokens >= 1  # CLS token
    # loading gives storage with to_empty() and fills it with a strict load: no buffers allowed
    assert not list(vit.buffers())
    assert len(spec.mean) == len(spec.std) == 3
    assert spec.source == "random" or spec.local_file_name
    if spec.source == "file" and spec.tag.startswith(("mae_", "sup_", "mocov3")):
        assert (spec.mean, spec.std) == (IMAGENET_MEAN, IMAGENET_STD)


# Real weights for the small ones only: timm's init of a ViT-B/L takes seconds on a CPU.
@pytest.mark.parametrize(
    "name", [n for n in NAMES if WEIGHTS[n].source == "random" and WEIGHTS[n].feature_dim <= 384]
)
def test_random_names_run(name):
    encoder = load_encoder(name, image_size=32)
    features = encoder(torch.zeros(2, 3, 32, 32, dtype=torch.uint8))
    assert features.shape == (2, WEIGHTS[name].feature_dim) and features.isfinite().all()


def test_mvp_vit_s_presets_have_12_heads():
    for tag in ("mae_hoi", "mae_imagenet", "sup_imagenet", "random"):
        spec = WEIGHTS[f"vit_small_patch16.{tag}"]
        assert spec.num_heads == 12 and spec.feature_dim == 384
    assert WEIGHTS["vit_base_patch16.mae_egosoup"].num_heads == 12
    large = WEIGHTS["vit_large_patch16.mae_egosoup_256"]
    assert (large.num_heads, large.feature_dim, large.input_size) == (16, 1024, 256)


@pytest.mark.parametrize("name", HUB)
def test_hub_entries_match_timm(name):
    """Same modules as timm's model, and timm's own pretrained config (read offline)."""
    spec = WEIGHTS[name]
    with torch.device("meta"):
        theirs = timm.create_model(spec.timm_name.split(".")[0], pretrained=False, num_classes=0)
        ours = build_for_spec(spec)
    assert str(ours) == str(theirs)  # includes activation, norm eps, LayerScale, pre-norm
    cfg = timm.models.get_pretrained_cfg(spec.timm_name)
    assert cfg.hf_hub_id == spec.hub_repo
    assert cfg.input_size == (3, spec.input_size, spec.input_size)
    assert tuple(cfg.mean) == spec.mean and tuple(cfg.std) == spec.std


def test_timm_names_are_aliases():
    assert find_weights("vit_base_patch16_224.mae").name == "vit_base_patch16.mae_in1k"
    assert find_weights("vit_base_patch16_clip_224.openai").name == "vit_base_patch16.clip_openai"
    assert find_weights("vit_small_patch16_224.augreg_in21k_ft_in1k").source == "hub"
    assert find_weights("nothing") is None


def test_builders_take_patch_size_image_size_and_heads():
    assert set(VIT_BUILDERS) == {"vit", "vit_tiny", "vit_small", "vit_base", "vit_large"}
    with torch.device("meta"):
        vit = build_vit("vit_small_patch8", img_size=64, num_heads=12)
    assert vit.patch_embed.grid_size == (8, 8) and vit.blocks[0].attn.num_heads == 12
    assert vit.blocks[0].norm1.eps == 1e-6 and vit.blocks[0].attn.qkv.bias is not None
    with pytest.raises(ValueError, match="unknown ViT architecture"):
        build_vit("vit_huge_patch14")


def test_encoders_list_cli(capsys):
    cli_main(["encoders", "list"])
    out = capsys.readouterr().out
    for spec in WEIGHTS.values():
        line = next(x for x in out.splitlines() if x.startswith(spec.name + " "))
        assert spec.source_text in line
        assert line.split()[-2:] == [str(spec.input_size), str(spec.feature_dim)]


PACKAGE = [n for n in NAMES if WEIGHTS[n].source == "package"]


@pytest.mark.parametrize("name", PACKAGE)
def test_shipped_weights_load_and_are_checked(name, tmp_path, monkeypatch):
    """A `package` entry loads offline from the file shipped in the package, whose SHA-256 must
    be the registered one: a changed file is refused with the rebuild command."""
    import shutil

    from mvp.encoders import loading
    from mvp.encoders.loading import EncoderWeightsError

    spec = WEIGHTS[name]
    encoder = load_encoder(name)
    frames = torch.randint(0, 256, (2, 3, spec.input_size, spec.input_size), dtype=torch.uint8)
    assert encoder(frames).shape == (2, spec.feature_dim)
    damaged = tmp_path / "released"
    shutil.copytree(loading.RELEASED_DIR, damaged)
    with open(damaged / spec.file_name, "r+b") as f:
        f.seek(-4, 2)
        f.write(b"\0\0\0\0")
    monkeypatch.setattr(loading, "RELEASED_DIR", str(damaged))
    rebuild = re.escape(f"rebuild it with `{spec.rebuild}`")  # its own script, e.g. release_sup
    with pytest.raises(EncoderWeightsError, match=f"SHA-256 .* not the released .*{rebuild}"):
        load_encoder(name)
    (damaged / spec.file_name).unlink()
    with pytest.raises(EncoderWeightsError, match=f"is missing; {rebuild}"):
        load_encoder(name)


def test_a_package_entry_names_its_hash_and_rebuild_command():
    from mvp.encoders.weights import WeightSpec

    with pytest.raises(ValueError, match="needs its sha256 and rebuild command"):
        WeightSpec(
            "vit_patch8.mine",
            "package",
            {"embed_dim": 128, "depth": 4, "num_heads": 4},
            file_name="mine.safetensors",
            sha256="0" * 64,
        )
