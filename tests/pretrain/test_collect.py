"""`mvp data collect`: in-domain wrist frames from PixMC tasks, written as tar shards that the
pre-training data reader takes, with a manifest; a killed collection continues where it stopped."""

from __future__ import annotations

import json
import os
import tarfile

import numpy as np
import pytest
from PIL import Image

from mvp.cli import main
from mvp.pretrain.collect import collect_frames, task_frames
from mvp.pretrain.data import build_dataset, eval_transform


def test_frames_are_split_over_tasks_into_readable_shards(tmp_path) -> None:
    out = tmp_path / "frames"
    tasks = ["FrankaReach", "KukaPick"]
    manifest = collect_frames(
        str(out),
        tasks,
        frames=21,
        image_size=32,
        num_envs=4,
        every=2,
        shard_size=8,
        progress=False,
    )
    assert manifest["tasks"]["FrankaReach"]["frames"] == 11
    assert manifest["tasks"]["KukaPick"]["frames"] == 10
    assert manifest["task_version"] == 1 and manifest["image_size"] == 32
    assert manifest["shards"] == ["shard-00000.tar", "shard-00001.tar", "shard-00002.tar"]
    assert json.loads((out / "manifest.json").read_text()) == manifest
    names, images = [], []
    for shard in manifest["shards"]:
        with tarfile.open(out / shard) as tar:
            for member in tar:
                names.append(member.name)
                images.append(np.asarray(Image.open(tar.extractfile(member))))
    assert len(names) == 21 and len(set(names)) == 21
    assert sum(n.startswith("FrankaReach/") for n in names) == 11
    assert all(img.shape == (32, 32, 3) and img.dtype == np.uint8 for img in images)
    assert len({img.tobytes() for img in images}) > 15  # frames of a moving scene, not one image
    dataset = build_dataset([str(out)], "auto", eval_transform(32))  # as `mvp pretrain train`
    image, skipped = next(iter(dataset))
    assert image.shape == (3, 32, 32) and skipped == []


def test_a_killed_collection_continues_and_settings_must_match(tmp_path) -> None:
    out = tmp_path / "frames"
    kw = dict(frames=12, image_size=16, num_envs=3, every=1, shard_size=4, progress=False)
    full = collect_frames(str(tmp_path / "whole"), ["FrankaReach"], **kw)
    collect_frames(str(out), ["FrankaReach"], **kw)
    os.remove(out / "manifest.json")  # as if killed after two of three shards
    os.remove(out / "shard-00002.tar")
    before = (out / "shard-00000.tar").stat().st_mtime_ns
    assert collect_frames(str(out), ["FrankaReach"], **kw) == full
    assert (out / "shard-00000.tar").stat().st_mtime_ns == before  # kept, not rewritten
    for shard in full["shards"]:  # the continued collection has the same frames
        assert (out / shard).read_bytes() == (tmp_path / "whole" / shard).read_bytes()
    with pytest.raises(FileExistsError, match="other settings"):
        collect_frames(str(out), ["FrankaReach"], **{**kw, "image_size": 24})


def test_bad_collect_arguments(tmp_path, capsys) -> None:
    with pytest.raises(ValueError, match="registered tasks: FrankaReach"):
        collect_frames(str(tmp_path), ["FrankReach"], frames=4, progress=False)
    with pytest.raises(ValueError, match="scripted_fraction"):
        collect_frames(str(tmp_path), ["FrankaReach"], frames=4, scripted_fraction=2.0)
    with pytest.raises(SystemExit) as err:
        main(["data", "collect", "--out", str(tmp_path), "--frames", "0", "--no-progress"])
    assert err.value.code == 2 and "--frames must be positive, got 0" in capsys.readouterr().err
    assert task_frames(7, ["a", "b", "c"]) == {"a": 3, "b": 2, "c": 2}
