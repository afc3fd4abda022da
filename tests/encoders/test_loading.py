"""Checkpoint formats, architecture checks and the errors users see; all files built here."""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import warnings

import pytest
import safetensors.torch
import torch
from conftest import TINY, make_timm_vit, normalise, random_images, reference_features
from huggingface_hub.errors import LocalEntryNotFoundError
from safetensors import safe_open

from mvp.cli import main as cli_main
from mvp.encoders import (
    WEIGHTS_DIR_ENV,
    EncoderWeightsError,
    convert_checkpoint,
    load_encoder,
    load_vit,
    loading,
    read_checkpoint,
    read_encoder_metadata,
    save_encoder_weights,
)
from mvp.encoders.weights import IMAGENET_MEAN, IMAGENET_STD, WEIGHTS

HEADS = TINY["num_heads"]


class Unpicklable:
    """A class the weights-only unpickler does not know: stands for any non-tensor object."""


def test_mvp_file_gives_the_last_block_cls_token_before_the_final_norm(mvp_file):
    path, vit = mvp_file()
    encoder = load_encoder(path, num_heads=HEADS, dtype="fp32")
    images = random_images(5, 32)
    with torch.no_grad():
        expected = reference_features(vit, normalise(images, IMAGENET_MEAN, IMAGENET_STD))
    torch.testing.assert_close(encoder(images), expected, rtol=1e-5, atol=1e-5)
    # ... and not the final-norm output (that LayerNorm is the policy's, trainable)
    assert not torch.allclose(encoder(images), vit.norm(expected), atol=1e-3)
    torch.testing.assert_close(encoder.norm.weight, vit.norm.weight)
    assert encoder.out_dim == 32 and encoder.image_size == 32


def test_ignored_keys_are_listed(mvp_file):
    path, _ = mvp_file()
    _, _, report = load_vit(path, num_heads=HEADS)
    assert sorted(report.ignored) == [
        "decoder_blocks.0.norm1.weight",
        "decoder_embed.weight",
        "mask_token",
    ]
    assert "decoder_blocks.* (1)" in report.summary() and report.format == "mvp"


def test_namespace_beside_the_weights_loads_safely(mvp_file):
    """MAE's save_model stores its args: allowed, the weights-only reader rebuilds a Namespace."""
    path, _ = mvp_file(extra={"args": argparse.Namespace(lr=1e-3, output_dir="out")})
    vit, _, _ = load_vit(path, num_heads=HEADS)
    assert vit.embed_dim == 32


def test_other_python_objects_are_refused_with_the_convert_command(mvp_file):
    path, vit = mvp_file(extra={"whatever": Unpicklable()})
    with pytest.raises(
        EncoderWeightsError, match=r"(?s)Unpicklable.*mvp encoders convert .* --trust"
    ):
        load_vit(path, num_heads=HEADS)
    # convert refuses it too unless trusted, then writes a file that loads by path alone
    out = path.with_suffix(".safetensors")
    with pytest.raises(EncoderWeightsError, match="--trust"):
        convert_checkpoint(path, out, num_heads=HEADS)
    spec, report = convert_checkpoint(path, out, num_heads=HEADS, trust=True)
    assert "mask_token" in report.ignored
    loaded, spec2, _ = load_vit(out)  # no num_heads: the metadata says 2
    assert loaded.blocks[0].attn.num_heads == HEADS and spec2.mean == IMAGENET_MEAN
    for k, v in vit.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)


class RunsAShellCommand:
    """Unpickled, it would call os.system: torch's weights-only reader blocks its module."""

    def __reduce__(self):
        return (os.system, ("echo unpickled >&2",))


def test_a_blocked_global_is_refused_as_code_not_called_corrupt(mvp_file):
    path, _ = mvp_file(extra={"payload": RunsAShellCommand()})
    with pytest.raises(EncoderWeightsError) as err:
        load_vit(path, num_heads=HEADS)
    message = str(err.value)
    assert "system" in message and "run arbitrary code" in message and "corrupt" not in message


def test_registered_mvp_name_from_a_path_and_from_the_weights_dir(tmp_path, monkeypatch):
    """vit_small_patch16.mae_hoi: a real ViT-S/16 with 12 heads, MVP's file name, at 32 px."""
    spec = WEIGHTS["vit_small_patch16.mae_hoi"]
    vit = make_timm_vit(embed_dim=384, depth=12, num_heads=12, patch_size=16, img_size=224)
    torch.save({"model": vit.state_dict()}, tmp_path / spec.file_name)
    images = random_images(2, 32)
    by_path = load_encoder(spec.name, image_size=32, path=tmp_path / spec.file_name, dtype="fp32")
    monkeypatch.setenv(WEIGHTS_DIR_ENV, str(tmp_path))
    by_dir = load_encoder(spec.name, image_size=32, dtype="fp32")
    # the file name alone also selects the registered spec (so its 12 heads)
    by_file = load_encoder(tmp_path / spec.file_name, image_size=32, dtype="fp32")
    assert by_dir.vit.blocks[0].attn.num_heads == 12 == by_file.vit.blocks[0].attn.num_heads
    assert by_dir.load_report.pos_embed_resampled == ((14, 14), (2, 2))
    torch.testing.assert_close(by_path(images), by_dir(images))
    torch.testing.assert_close(by_path(images), by_file(images))


def test_moco_v3_prefix_and_momentum_encoder(tmp_path):
    vit = make_timm_vit()
    state = {f"module.base_encoder.{k}": v for k, v in vit.state_dict().items()}
    state["module.base_encoder.head.0.weight"] = torch.zeros(64, 32)
    state |= {f"module.momentum_encoder.{k}": v for k, v in vit.state_dict().items()}
    state["module.predictor.0.weight"] = torch.zeros(64, 256)
    torch.save({"state_dict": state, "epoch": 300, "arch": "vit_small"}, tmp_path / "moco.pth.tar")
    loaded, _, report = load_vit(tmp_path / "moco.pth.tar", num_heads=HEADS)
    assert report.format == "moco"
    assert "head.0.weight" in report.ignored and "module.predictor.0.weight" in report.ignored
    assert sum(k.startswith("module.momentum_encoder.") for k in report.ignored) == len(
        vit.state_dict()
    )
    for k, v in vit.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)


def test_plain_and_ddp_state_dicts(tmp_path):
    vit = make_timm_vit()
    torch.save(vit.state_dict(), tmp_path / "plain.pth")
    torch.save({f"module.{k}": v for k, v in vit.state_dict().items()}, tmp_path / "ddp.pt")
    for name in ("plain.pth", "ddp.pt"):
        loaded, _, _ = load_vit(tmp_path / name, num_heads=HEADS)
        torch.testing.assert_close(loaded.pos_embed, vit.pos_embed)


def test_head_count_is_assumed_with_a_warning(mvp_file):
    path, _ = mvp_file()
    with pytest.warns(UserWarning, match="head count cannot be read"):
        vit, _, _ = load_vit(path)
    assert vit.blocks[0].attn.num_heads == 1  # 32 channels, one head per 64 (at least one)


def test_safetensors_round_trip_keeps_architecture_and_preprocessing(tmp_path, mvp_file):
    path, vit = mvp_file()
    mvp_vit, spec, _ = load_vit(path, num_heads=HEADS)
    custom = type(spec)(spec.name, "file", spec.arch_kwargs, 32, (0.1, 0.2, 0.3), (0.3, 0.2, 0.1))
    out = tmp_path / "own.safetensors"
    save_encoder_weights(out, mvp_vit.state_dict(), custom)
    ckpt = read_checkpoint(out)
    assert ckpt.format == "safetensors" and ckpt.metadata["num_heads"] == HEADS
    encoder = load_encoder(out, dtype="fp32")
    assert encoder.name == "vit_patch8.own"
    torch.testing.assert_close(encoder.mean.flatten(), torch.tensor([0.1, 0.2, 0.3]))
    images = random_images(3, 32)
    with torch.no_grad():
        expected = reference_features(vit, normalise(images, (0.1, 0.2, 0.3), (0.3, 0.2, 0.1)))
    torch.testing.assert_close(encoder(images), expected, rtol=1e-5, atol=1e-5)


def test_safetensors_without_metadata(tmp_path):
    vit = make_timm_vit()
    safetensors.torch.save_file(dict(vit.state_dict()), tmp_path / "bare.safetensors")
    loaded, spec, _ = load_vit(tmp_path / "bare.safetensors", num_heads=HEADS)
    assert spec.mean == IMAGENET_MEAN and spec.input_size == 32
    torch.testing.assert_close(loaded.cls_token, vit.cls_token)


def test_a_safetensors_header_length_that_starts_like_a_pickle_is_still_safetensors(tmp_path):
    """The file starts with its header length, little-endian: 0x80 first for a header of 128,
    384, ... bytes, the byte that opens a pickle too. Read as a pickle, the file loaded without
    its metadata, and the architecture it states (the head count) was guessed instead."""
    vit = make_timm_vit()
    path = tmp_path / "header80.safetensors"
    for pad in range(512):  # some length of extra metadata gives a header of 128 mod 256 bytes
        save_encoder_weights(path, vit.state_dict(), _tiny_spec(), note="x" * pad)
        if path.read_bytes()[0] == 0x80:
            break
    assert path.read_bytes()[0] == 0x80
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "head count cannot be read" guess
        loaded, spec, _ = load_vit(path)
    assert loaded.blocks[0].attn.num_heads == HEADS != 1 and spec.input_size == 32
    torch.testing.assert_close(loaded.cls_token, vit.cls_token)


def test_mae_encoder_export_of_mvp_pretrain_loads(tmp_path):
    """The same metadata keys as mvp.pretrain writes for its encoder.safetensors."""
    mae = pytest.importorskip("mvp.pretrain.mae")
    model = mae.MaskedAutoencoderViT(
        img_size=32,
        patch_size=8,
        embed_dim=32,
        depth=2,
        num_heads=4,
        decoder_embed_dim=16,
        decoder_depth=1,
        decoder_num_heads=2,
    )
    mae.save_encoder(tmp_path / "encoder.safetensors", model)
    encoder = load_encoder(tmp_path / "encoder.safetensors", dtype="fp32")
    assert encoder.vit.blocks[0].attn.num_heads == 4
    torch.testing.assert_close(encoder.vit.pos_embed, model.pos_embed)
    # One format and one writer for both: the export's file converts to the same bytes of weights.
    with safe_open(tmp_path / "encoder.safetensors", framework="pt") as f:
        meta, weights = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    assert json.loads(meta["format"]) == "mvp.vit_encoder.v1"
    convert_checkpoint(tmp_path / "encoder.safetensors", tmp_path / "converted.safetensors")
    converted = load_encoder(tmp_path / "converted.safetensors", dtype="fp32")
    assert converted.fingerprint() == encoder.fingerprint()
    assert read_encoder_metadata(tmp_path / "converted.safetensors")["depth"] == 2
    # A file of another tag (or none) has no architecture to read: it is not ours.
    meta["format"] = json.dumps("mvp.mae_encoder.v1")
    safetensors.torch.save_file(weights, tmp_path / "other.safetensors", meta)
    with pytest.raises(EncoderWeightsError, match="has no mvp.vit_encoder.v1 metadata"):
        read_encoder_metadata(tmp_path / "other.safetensors")


def test_random_weights_keep_the_architecture_of_a_file(tmp_path):
    path = tmp_path / "tiny.safetensors"
    save_encoder_weights(path, make_timm_vit().state_dict(), _tiny_spec())
    trained = load_encoder(path, dtype="fp32")
    random_a = load_encoder(path, dtype="fp32", random_weights=True, seed=1)
    random_b = load_encoder(path, dtype="fp32", random_weights=True, seed=1)
    random_c = load_encoder(path, dtype="fp32", random_weights=True, seed=2)
    assert random_a.load_report.format == "random"
    assert random_a.vit.blocks[0].attn.num_heads == trained.vit.blocks[0].attn.num_heads
    assert [p.shape for p in random_a.parameters()] == [p.shape for p in trained.parameters()]
    # The fingerprint is the weights' identity: same seed same hash, else different.
    assert random_a.fingerprint() == random_b.fingerprint()
    assert len({trained.fingerprint(), random_a.fingerprint(), random_c.fingerprint()}) == 3


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"embed_dim": 48, "num_heads": 2}, r"embed_dim 48 \(expected 32\)"),
        ({"depth": 3}, r"depth 3 \(expected 2\)"),
        ({"patch_size": 4}, r"patch_size 4 \(expected 8\)"),
        ({"mlp_ratio": 2.0}, r"mlp_hidden 64 \(expected 128\)"),
        ({"qkv_bias": False}, r"qkv_bias False \(expected True\)"),
    ],
)
def test_wrong_architecture_is_an_error(tmp_path, overrides, match):
    torch.save({"model": make_timm_vit(**overrides).state_dict()}, tmp_path / "other.pth")
    spec_path = tmp_path / "tiny.safetensors"
    save_encoder_weights(spec_path, make_timm_vit().state_dict(), _tiny_spec())
    with pytest.raises(EncoderWeightsError, match=match):
        loading.fit_state_dict(
            load_vit(spec_path)[0], read_checkpoint(tmp_path / "other.pth"), "tiny"
        )


def test_vit_ti_file_into_vit_s_names_both(tmp_path):
    """The same check as a ViT-B file into ViT-S (embed 768 ≠ 384), on a smaller file."""
    vit_ti = make_timm_vit(embed_dim=192, depth=12, num_heads=3, patch_size=16, img_size=32)
    path = tmp_path / "vit_ti.pth"
    torch.save({"model": vit_ti.state_dict()}, path)
    with pytest.raises(
        EncoderWeightsError, match=r"embed_dim 192 \(expected 384\).*looks like a vit_tiny_patch16"
    ):
        load_vit("vit_small_patch16.mae_hoi", image_size=32, path=path)


def test_head_count_stated_in_metadata_is_checked(tmp_path):
    vit = make_timm_vit(embed_dim=384, depth=12, num_heads=6, patch_size=16, img_size=32)
    deit_s = WEIGHTS["vit_small_patch16.augreg_in21k_ft_in1k"]  # 6 heads
    path = tmp_path / "six_heads.safetensors"
    save_encoder_weights(path, vit.state_dict(), type(deit_s)(deit_s.name, "file", {}, 32))
    with pytest.raises(EncoderWeightsError, match=r"num_heads 6 \(expected 12\)"):
        load_vit("vit_small_patch16.mae_hoi", image_size=32, path=path)


def test_missing_and_unexpected_keys_are_named(tmp_path):
    state = dict(make_timm_vit().state_dict())
    del state["blocks.1.attn.proj.bias"]
    state["blocks.0.attn.q_norm.weight"] = torch.ones(16)
    torch.save(state, tmp_path / "odd.pth")
    with pytest.raises(
        EncoderWeightsError,
        match=r"missing blocks\.1\.attn\.proj\.bias; unexpected blocks\.0\.attn\.q_norm\.weight",
    ):
        load_vit(tmp_path / "odd.pth", num_heads=HEADS)


def test_not_a_vit(tmp_path):
    torch.save(torch.nn.Linear(3, 4).state_dict(), tmp_path / "linear.pth")
    with pytest.raises(EncoderWeightsError, match="not a timm-style ViT state dict"):
        load_vit(tmp_path / "linear.pth")
    torch.save([1, 2, 3], tmp_path / "list.pth")
    with pytest.raises(EncoderWeightsError, match="holds a list, not a dict"):
        load_vit(tmp_path / "list.pth")


@pytest.mark.parametrize(
    "kind", ["garbage", "pickle_garbage", "truncated_zip", "truncated_safetensors", "empty"]
)
def test_corrupt_files(tmp_path, mvp_file, kind):
    path, vit = mvp_file()
    bad = tmp_path / ("bad.safetensors" if "safetensors" in kind else "bad.pth")
    if kind == "garbage":
        bad.write_bytes(b"this is not a checkpoint at all" * 10)
    elif kind == "pickle_garbage":  # a pickle's opening byte, then junk (torch: IndexError)
        bad.write_bytes(b"\x80garbage")
    elif kind == "truncated_zip":
        bad.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif kind == "truncated_safetensors":
        safetensors.torch.save_file(dict(vit.state_dict()), tmp_path / "full.safetensors")
        data = (tmp_path / "full.safetensors").read_bytes()
        bad.write_bytes(data[: len(data) - 100])
    else:
        bad.write_bytes(b"")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(EncoderWeightsError, match=r"corrupt or truncated\?"):
            load_vit(bad, num_heads=HEADS)
    assert not [w for w in caught if "pickle protocol" in str(w.message)]


def test_missing_file_names_the_file_and_how_to_point_at_it(monkeypatch, tmp_path):
    monkeypatch.delenv(WEIGHTS_DIR_ENV, raising=False)
    with pytest.raises(
        EncoderWeightsError,
        match=rf"mae_pretrain_hoi_vit_small\.pth.*{WEIGHTS_DIR_ENV} is not set.*path=",
    ):
        load_vit("vit_small_patch16.mae_hoi")
    monkeypatch.setenv(WEIGHTS_DIR_ENV, str(tmp_path))
    with pytest.raises(EncoderWeightsError, match=f"looked in {WEIGHTS_DIR_ENV}="):
        load_vit("vit_small_patch16.mae_hoi")
    with pytest.raises(EncoderWeightsError, match="no such weights file"):
        load_vit("vit_small_patch16.mae_hoi", path=tmp_path / "nope.pth")
    with pytest.raises(EncoderWeightsError, match="no such weights file"):
        load_vit(tmp_path / "nope.pth")


def test_unknown_name_suggests_close_ones():
    with pytest.raises(EncoderWeightsError, match="Did you mean vit_small_patch16.mae_hoi"):
        load_vit("vit_small_patch16.mae_hio")


def test_hub_offline_error_says_how_to_use_a_local_file(monkeypatch, tmp_path):
    def offline(repo_id: str, filename: str) -> str:
        raise LocalEntryNotFoundError("cannot find the requested files in the local cache")

    monkeypatch.setattr(loading, "hub_download", offline)
    monkeypatch.delenv(WEIGHTS_DIR_ENV, raising=False)
    with pytest.raises(
        EncoderWeightsError,
        match=r"(?s)could not download timm/vit_base_patch16_224\.mae/model\.safetensors.*"
        r"LocalEntryNotFoundError.*hf download.*MVP_WEIGHTS_DIR/vit_base_patch16_224\.mae",
    ):
        load_vit("vit_base_patch16.mae_in1k")


def test_hub_entry_prefers_a_local_file(monkeypatch, tmp_path):
    """A hub entry's local copy (timm's own file, a plain state dict) is used without the hub."""

    def no_network(repo_id: str, filename: str) -> str:
        raise AssertionError("the hub must not be asked when a local file exists")

    monkeypatch.setattr(loading, "hub_download", no_network)
    spec = WEIGHTS["vit_small_patch16.augreg_in21k_ft_in1k"]
    vit = make_timm_vit(embed_dim=384, depth=12, num_heads=6, patch_size=16, img_size=32)
    state = dict(vit.state_dict()) | {"head.weight": torch.zeros(1000, 384)}
    safetensors.torch.save_file(state, tmp_path / spec.local_file_name)
    monkeypatch.setenv(WEIGHTS_DIR_ENV, str(tmp_path))
    encoder = load_encoder(spec.name, image_size=32)
    assert encoder.load_report.ignored == ["head.weight"]
    torch.testing.assert_close(encoder.mean.flatten(), torch.tensor(spec.mean))


def test_pos_embed_interpolates_to_other_sizes(mvp_file):
    path, vit = mvp_file()
    for size, grid in ((48, 6), (16, 2), (64, 8)):
        encoder = load_encoder(path, image_size=size, num_heads=HEADS)
        assert encoder.vit.pos_embed.shape == (1, 1 + grid * grid, 32)
        assert encoder.load_report.pos_embed_resampled == ((4, 4), (grid, grid))
        assert encoder(random_images(2, size)).shape == (2, 32)
        torch.testing.assert_close(encoder.vit.cls_token, vit.cls_token)
    with pytest.raises(ValueError, match="not a multiple of the patch size"):
        load_encoder(path, image_size=36, num_heads=HEADS)


def test_random_weights_are_seeded_and_keep_the_global_rng():
    state = torch.get_rng_state()
    a, _, _ = load_vit("vit_tiny_patch16.random", image_size=32, seed=1)
    b, _, _ = load_vit("vit_tiny_patch16.random", image_size=32, seed=1)
    c, _, _ = load_vit("vit_tiny_patch16.random", image_size=32, seed=2)
    assert torch.equal(torch.get_rng_state(), state)
    torch.testing.assert_close(a.blocks[0].attn.qkv.weight, b.blocks[0].attn.qkv.weight)
    assert not torch.equal(a.blocks[0].attn.qkv.weight, c.blocks[0].attn.qkv.weight)


def test_random_weights_of_a_registered_name_read_no_file(monkeypatch, tmp_path):
    """--encoder-random builds the named weights' architecture without looking for the weights
    file, reading it or downloading it (none is here: the weights folder is empty)."""
    import mvp.encoders.loading as loading

    def no_reading(*args, **kwargs):
        raise AssertionError("random weights read a file")

    monkeypatch.setenv("MVP_WEIGHTS_DIR", str(tmp_path))
    monkeypatch.setattr(loading, "read_checkpoint", no_reading)
    monkeypatch.setattr(loading, "hub_download", no_reading)
    vit, spec, report = load_vit("vit_small_patch16.mae_hoi", image_size=32, random_weights=True)
    assert (spec.name, report.format, vit.embed_dim) == ("vit_small_patch16.mae_hoi", "random", 384)
    with pytest.raises(EncoderWeightsError, match="needs the weights file"):
        load_vit("vit_small_patch16.mae_hoi", image_size=32)  # looked for otherwise


def _tiny_spec():
    from mvp.encoders import WeightSpec

    return WeightSpec("vit_patch8.tiny", "file", {"embed_dim": 32, "depth": 2, "num_heads": 2}, 32)


def test_path_objects_and_strings_agree(mvp_file):
    path, _ = mvp_file()
    a, _, _ = load_vit(path, num_heads=HEADS)
    b, _, _ = load_vit(str(path), num_heads=HEADS)
    assert isinstance(path, pathlib.Path)
    torch.testing.assert_close(a.pos_embed, b.pos_embed)


def test_convert_cli(mvp_file, capsys):
    path, _ = mvp_file(extra={"whatever": Unpicklable()})
    out = path.with_suffix(".safetensors")
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["encoders", "convert", str(path), str(out), "--num-heads", "2"])
    assert exit_info.value.code == 1 and "--trust" in capsys.readouterr().err
    cli_main(["encoders", "convert", str(path), str(out), "--num-heads", "2", "--trust"])
    assert "wrote" in capsys.readouterr().out
    assert load_vit(out)[0].blocks[0].attn.num_heads == 2


def test_a_folder_given_as_weights_says_to_name_the_file_in_it(tmp_path) -> None:
    from mvp.encoders import EncoderWeightsError, load_vit

    with pytest.raises(EncoderWeightsError, match="is a folder, not a weights file; name the"):
        load_vit(tmp_path)
