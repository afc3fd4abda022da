"""Image sources (folders, lists, tar shards), skipped unreadable files, frames from videos, the
synthetic set."""

from __future__ import annotations

import io
import os
import pathlib
import tarfile

import numpy as np
import pytest
import torch
from conftest import write_corrupt
from PIL import Image
from torch.utils.data import DataLoader

from mvp.cli import main
from mvp.pretrain.data import (
    CROP_SCALES,
    EpochSampler,
    ImageFiles,
    TarShards,
    build_dataset,
    collate,
    detect_kind,
    eval_transform,
    find_images,
    make_synthetic_images,
    read_file_list,
    sample_frames,
    train_transform,
)


def test_crop_presets() -> None:
    assert CROP_SCALES == {"imagenet": (0.2, 1.0), "hoi": (0.1, 0.75)}
    crop = train_transform(64, "hoi").transforms[0]
    assert crop.scale == (0.1, 0.75) and crop.size == (64, 64)
    assert train_transform(32, "imagenet").transforms[0].scale == (0.2, 1.0)
    assert type(train_transform(32).transforms[1]).__name__ == "RandomHorizontalFlip"
    with pytest.raises(ValueError):
        train_transform(32, "coco")


def test_folder_items_are_deterministic_per_epoch(images: pathlib.Path) -> None:
    ds = build_dataset([str(images)], "auto", train_transform(32), seed=3)
    assert isinstance(ds, ImageFiles) and len(ds) == 16
    x, skipped = ds[5]
    assert x.shape == (3, 32, 32) and skipped == []
    torch.manual_seed(123)  # the global RNG does not matter ...
    assert torch.equal(ds[5][0], x)
    ds.set_epoch(1)  # ... the epoch does
    assert not torch.equal(ds[5][0], x)


def test_images_too_small_to_crop_are_skipped_like_unreadable_ones(
    images: pathlib.Path, tmp_path
) -> None:
    tiny = tmp_path / "tiny.png"
    Image.new("RGB", (1, 1), (200, 10, 10)).save(tiny)
    good = find_images(images)[0]
    x, skipped = ImageFiles([str(tiny), good], eval_transform(32))[0]
    assert x.shape == (3, 32, 32)
    assert skipped == [(str(tiny), "too small: 1 x 1 px (at least 8 a side)")]


def test_unreadable_images_are_skipped_and_reported(images: pathlib.Path, tmp_path) -> None:
    bad = write_corrupt(tmp_path / "bad")
    paths = [str(p) for p in find_images(images)[:3]]
    ds = ImageFiles([paths[0], *bad, paths[1]], eval_transform(32))
    x, skipped = ds[1]  # garbage -> truncated -> paths[1]
    assert x.shape == (3, 32, 32)
    assert [path for path, _ in skipped] == bad
    loader = DataLoader(ds, batch_size=2, num_workers=1, collate_fn=collate)
    reports = [s for _, sk in loader for s in sk]
    assert len(reports) == 3  # item 1 meets both, item 2 meets the truncated one
    only_bad = ImageFiles(bad, eval_transform(32))
    with pytest.raises(RuntimeError, match="consecutive unreadable images"):
        only_bad[0]


def test_file_list(images: pathlib.Path, tmp_path) -> None:
    files = find_images(images)
    listing = tmp_path / "train.txt"
    rel = [os.path.relpath(f, tmp_path) for f in files[:4]]
    listing.write_text("# four images\n" + "\n".join(rel) + "\n\n" + files[4] + "\n")
    assert [os.path.realpath(p) for p in read_file_list(listing)] == [
        os.path.realpath(f) for f in files[:5]
    ]
    assert detect_kind(str(listing)) == "list"
    ds = build_dataset([str(listing), str(images)], "auto", eval_transform(32))
    assert len(ds) == 5 + 16
    assert ds[0][0].shape == (3, 32, 32)


def test_one_image_file_is_a_data_set_of_one_and_a_binary_file_is_refused(
    images: pathlib.Path, tmp_path
) -> None:
    one = find_images(images)[0]
    ds = build_dataset([one], "auto", eval_transform(32))
    assert len(ds) == 1 and ds[0][0].shape == (3, 32, 32)
    binary = tmp_path / "weights.bin"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ValueError, match="neither an image file .* nor a text file listing"):
        build_dataset([str(binary)], "auto", eval_transform(32))


def _write_shards(folder: pathlib.Path, images: pathlib.Path, n_shards: int) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    files = find_images(images)
    shards = []
    for s in range(n_shards):
        path = folder / f"shard-{s:03d}.tar"
        with tarfile.open(path, "w") as tar:
            for i, f in enumerate(files[s::n_shards]):
                tar.add(f, arcname=f"{s:03d}{i:04d}.jpg")
                label = f"{i}".encode()
                info = tarfile.TarInfo(f"{s:03d}{i:04d}.cls")
                info.size = len(label)
                tar.addfile(info, io.BytesIO(label))
            if s == 0:
                junk = b"not a jpeg" * 10
                info = tarfile.TarInfo("broken.jpg")
                info.size = len(junk)
                tar.addfile(info, io.BytesIO(junk))
        shards.append(str(path))
    return shards


def _fingerprints(batches) -> tuple[list[float], list[str]]:
    sums, skipped = [], []
    for x, sk in batches:
        sums.extend(round(float(v), 3) for v in x.flatten(1).sum(1))
        skipped.extend(sk)
    return sums, skipped


@pytest.mark.parametrize("n_shards", [1, 4])
def test_tar_shards_cover_every_image_once_over_ranks_and_workers(
    images: pathlib.Path, tmp_path, n_shards: int
) -> None:
    _write_shards(tmp_path / "shards", images, n_shards)
    assert detect_kind(str(tmp_path / "shards")) == "tar"
    assert detect_kind(str(tmp_path / "shards" / "*.tar")) == "tar"
    ref = ImageFiles(find_images(images), eval_transform(32))
    expected = sorted(round(float(ref[i][0].sum()), 3) for i in range(len(ref)))
    seen, skipped = [], []
    for rank in range(2):
        ds = build_dataset(
            [str(tmp_path / "shards")], "auto", eval_transform(32), rank=rank, world_size=2
        )
        assert isinstance(ds, TarShards) and ds.count_images() == 17  # 16 + the broken one
        loader = DataLoader(ds, batch_size=None, num_workers=2, collate_fn=None)
        s, sk = _fingerprints((x[None], k) for x, k in loader)
        seen += s
        skipped += sk
    assert sorted(seen) == expected
    assert len(skipped) == 1 and skipped[0][0].endswith("shard-000.tar/broken.jpg")


def test_a_truncated_shard_still_counts_the_images_before_the_cut(
    images: pathlib.Path, tmp_path
) -> None:
    (shard,) = _write_shards(tmp_path / "shards", images, 1)
    data = pathlib.Path(shard).read_bytes()
    pathlib.Path(shard).write_bytes(data[: len(data) // 2])  # a copy that stopped half way
    ds = build_dataset([str(tmp_path / "shards")], "auto", eval_transform(32))
    assert 4 <= ds.count_images() < 17  # of its 16 images and the broken one


def test_tar_sources_are_read_side_by_side(images: pathlib.Path, tmp_path) -> None:
    # Photographs and in-domain frames, say: each path one source. Every image of both is read
    # once per epoch over the streams, the two drawn from through the whole stream (not one
    # after the other, shard by shard); one path alone reads shard after shard, as it always has.
    a = _write_shards(tmp_path / "a", images, 4)
    b = _write_shards(tmp_path / "b", images, 2)
    ds = build_dataset([str(tmp_path / "a"), str(tmp_path / "b")], "auto", eval_transform(32))
    assert isinstance(ds, TarShards) and len(ds.sources) == 2
    assert ds.count_images() == 34 and ds.shard_counts()[0] == 5  # shard 0 has the broken one
    seen = []
    for stream in range(2):
        names = [name for _, name, _, _ in ds._members(stream, 2)]
        source = ["/a/" in n for n in names]
        assert 0 < sum(source) < len(source)
        # both sources in each half of the stream: drawn side by side
        half = len(source) // 2
        assert len(set(source[:half])) == 2 and len(set(source[half:])) == 2
        seen += names
    assert len(seen) == len(set(seen)) == 34
    assert {n.rsplit("/", 1)[0] for n in seen} == set(a) | set(b)
    ds.set_epoch(1)
    assert sorted(n for s in range(2) for _, n, _, _ in ds._members(s, 2)) == sorted(seen)
    alone = build_dataset([str(tmp_path / "a")], "auto", eval_transform(32))
    shards = [name.rsplit("/", 1)[0] for _, name, _, _ in alone._members(0, 1)]
    assert [s for k, s in enumerate(shards) if k == 0 or s != shards[k - 1]] == [
        *dict.fromkeys(shards)
    ]  # each shard read whole before the next
    # shards named one by one (an unquoted glob) are their folder's one source
    named = build_dataset([*a, str(tmp_path / "b")], "auto", eval_transform(32))
    assert [len(g) for g in named.sources] == [4, 2]
    with pytest.raises(FileNotFoundError, match="no .tar files at .*nothing"):
        build_dataset([str(tmp_path / "a"), str(tmp_path / "nothing*.tar")], "tar", None)


def test_tar_shuffle_changes_with_the_epoch(images: pathlib.Path, tmp_path) -> None:
    shards = _write_shards(tmp_path / "shards", images, 2)
    ds = TarShards(shards, eval_transform(32), shuffle_buffer=8)
    first, _ = _fingerprints((x[None], k) for x, k in ds)
    again, _ = _fingerprints((x[None], k) for x, k in ds)
    ds.set_epoch(1)
    other, _ = _fingerprints((x[None], k) for x, k in ds)
    assert first == again and first != other and sorted(first) == sorted(other)


def test_epoch_sampler_splits_ranks_and_resumes() -> None:
    a, b = EpochSampler(10, 0, 2, seed=1), EpochSampler(10, 1, 2, seed=1)
    ia, ib = list(a), list(b)
    assert len(ia) == len(ib) == 5 and not set(ia) & set(ib)
    a.set_epoch(0, start=2)
    assert list(a) == ia[2:] and len(a) == 3
    a.set_epoch(1)
    assert list(a) != ia
    odd = EpochSampler(11, 0, 2)
    assert len(list(odd)) == 5  # equal length on every rank


def _write_video(path: pathlib.Path, seconds: float, rate: int) -> None:
    import av

    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=rate)
        stream.width, stream.height, stream.pix_fmt = 32, 32, "yuv420p"
        for i in range(int(seconds * rate)):
            arr = np.full((32, 32, 3), (i * 7) % 256, dtype=np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(arr, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def test_sample_frames_at_the_requested_fps(tmp_path) -> None:
    videos = tmp_path / "videos"
    (videos / "kitchen").mkdir(parents=True)
    _write_video(videos / "kitchen" / "P01_01.mp4", seconds=4, rate=10)
    (videos / "broken.mp4").write_bytes(os.urandom(2000))
    stats = sample_frames(videos, tmp_path / "frames", fps=2.0)
    assert (stats.videos, stats.sampled, stats.failed) == (2, 1, 1)
    assert "broken.mp4" in stats.failures[0]
    frames = sorted((tmp_path / "frames" / "kitchen" / "P01_01").glob("*.jpg"))
    assert len(frames) == stats.frames == 8  # t = 0, 0.5, ..., 3.5
    # Frame k is video frame 5k (10 fps / 2 fps); its grey level tells which one it is.
    levels = [int(np.asarray(Image.open(f)).mean().round()) for f in frames]
    assert all(abs(lv - (5 * k * 7) % 256) <= 3 for k, lv in enumerate(levels))
    assert not list((tmp_path / "frames").glob("**/*.partial"))
    again = sample_frames(videos, tmp_path / "frames", fps=2.0)
    assert again.already_done == 1 and again.frames == 0
    # Something-Something's 0.3 fps: frames at 0 s and 3.33 s of a 4 s video.
    slow = sample_frames(videos, tmp_path / "slow", fps=0.3)
    assert slow.frames == 2


def test_frames_and_synthetic_commands(tmp_path, capsys) -> None:
    videos = tmp_path / "videos"
    videos.mkdir()
    _write_video(videos / "clip.mp4", seconds=2, rate=5)
    main(["data", "frames", str(videos), "--out", str(tmp_path / "f"), "--fps", "1"])
    assert "2 frames at 1 fps" in capsys.readouterr().out
    assert len(list((tmp_path / "f" / "clip").glob("*.jpg"))) == 2
    main(
        ["data", "synthetic", "--out", str(tmp_path / "syn"), "--count", "3", "--image-size", "40"]
    )
    assert len(find_images(tmp_path / "syn")) == 3


def test_synthetic_images_are_varied_and_labelled(tmp_path) -> None:
    paths = make_synthetic_images(tmp_path, 12, 48, seed=5)
    assert "SYNTHETIC" in (tmp_path / "SYNTHETIC.txt").read_text()
    arrays = [np.asarray(Image.open(p)) for p in paths]
    assert all(a.shape == (48, 48, 3) for a in arrays)
    assert len({a.tobytes() for a in arrays}) == 12
    assert np.std([a.mean() for a in arrays]) > 5
    again = make_synthetic_images(tmp_path / "again", 12, 48, seed=5)
    assert all(
        np.array_equal(np.asarray(Image.open(p)), np.asarray(Image.open(q)))
        for p, q in zip(paths, again, strict=True)
    )
