"""Images for MAE pre-training: folders, file lists and tar shards; video frames; a synthetic set.

Every dataset item is `(image, skipped)`: the augmented image (3, S, S) and the files that were
unreadable and skipped on the way to it, as (path, reason) pairs. Carrying them with the samples
(instead of a counter in the worker) makes the count exact with any number of DataLoader workers.

Augmentations are seeded per sample from (seed, epoch, sample id), so a resumed run sees the same
crops as an uninterrupted one whatever the worker count.
"""

from __future__ import annotations

import csv
import glob
import io
import math
import os
import random
import shutil
import tarfile
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFilter
from torch.utils.data import DataLoader, Dataset, IterableDataset, Sampler, get_worker_info
from torchvision import transforms

from mvp.encoders.weights import IMAGENET_MEAN, IMAGENET_STD
from mvp.errors import UserError

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".ppm", ".tif", ".tiff")
VIDEO_EXTENSIONS = (".mp4", ".mkv", ".avi", ".webm", ".mov", ".m4v")

# RandomResizedCrop area ranges: MAE's ImageNet setting, and MVP's for HOI frames (tighter crops,
# never the whole frame: egocentric frames are wide and mostly background).
CROP_SCALES: dict[str, tuple[float, float]] = {"imagenet": (0.2, 1.0), "hoi": (0.1, 0.75)}
# Frames per second sampled from the HOI videos in MVP.
FRAME_RATES: dict[str, float] = {"epic_kitchens": 1.0, "something_something": 0.3}

DataKind = Literal["auto", "folder", "list", "tar"]
Skipped = list[tuple[str, str]]
Sample = tuple[torch.Tensor, Skipped]
Transform = Callable[[Image.Image], torch.Tensor]


# -- transforms ------------------------------------------------------------------------------------
def train_transform(img_size: int, crop: str = "imagenet") -> Transform:
    """RandomResizedCrop (scale preset) + horizontal flip, ImageNet normalisation (MAE's)."""
    if crop not in CROP_SCALES:
        raise ValueError(f"unknown crop preset '{crop}'; choose one of: {', '.join(CROP_SCALES)}")
    return transforms.Compose(
        [
            transforms.RandomResizedCrop(
                img_size,
                scale=CROP_SCALES[crop],
                interpolation=transforms.InterpolationMode.BICUBIC,
            ),
            transforms.RandomHorizontalFlip(),
            transforms.ToTensor(),
            transforms.Normalize(IMAGENET_MEAN, IMAGENET_STD),
        ]
    )


def eval_transform(img_size: int) -> Transform:
    """Resize the short side, centre crop, normalise: deterministic, for figures."""
    return transforms.Compose(
        [
            transforms.Resize(img_size, interpolation=transforms.InterpolationMode.BICUBIC),
            transforms.CenterCrop(img_size),
            transforms.ToTensor(),
            transforms.Normalize(IMAGENET_MEAN, IMAGENET_STD),
        ]
    )


def stable_seed(*parts: int) -> int:
    """A stable 63-bit seed from integers (Python's hash() of tuples is not stable across runs)."""
    h = 1469598103934665603
    for p in parts:
        h = ((h ^ (p & 0xFFFFFFFFFFFFFFFF)) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h >> 1


def _seeded(transform: Transform, img: Image.Image, seed: int) -> torch.Tensor:
    # torchvision's random transforms draw from the global torch RNG; fork it so the sample's
    # crop depends on its seed alone and the caller's RNG stream is left untouched.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return transform(img)


# -- decoding --------------------------------------------------------------------------------------
class UnreadableDataError(UserError, RuntimeError):
    """So many unreadable files in a row that the data path is likely wrong."""


class UnreadableImageError(ValueError):
    """A file is not a decodable image (corrupt, truncated, or another format)."""


MIN_IMAGE_SIDE = 8
"""Images with a side shorter than this (a 1 x 1 placeholder, a thumbnail strip) hold nothing a
crop could learn from: they are skipped and reported like unreadable files."""


def open_image(source: str | os.PathLike | bytes) -> Image.Image:
    """Decode fully into RGB; any decoding problem, or an image with a side under
    MIN_IMAGE_SIDE, becomes UnreadableImageError."""
    try:
        f = io.BytesIO(source) if isinstance(source, bytes) else open(source, "rb")  # noqa: SIM115
        with f, Image.open(f) as img:
            img.load()  # decode now: a truncated file fails here, not later inside a transform
            rgb = img.convert("RGB")
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as err:
        raise UnreadableImageError(f"{type(err).__name__}: {err}") from err
    if min(rgb.size) < MIN_IMAGE_SIDE:
        w, h = rgb.size
        raise UnreadableImageError(f"too small: {w} x {h} px (at least {MIN_IMAGE_SIDE} a side)")
    return rgb


def is_image_name(name: str) -> bool:
    return name.lower().endswith(IMAGE_EXTENSIONS)


# -- finding files ---------------------------------------------------------------------------------
def find_images(root: str | os.PathLike) -> list[str]:
    """All image files under a folder (recursively, sorted), or the file itself."""
    root = os.fspath(root)
    if os.path.isfile(root):
        return [root] if is_image_name(root) else []
    found = []
    for folder, dirs, files in os.walk(root, followlinks=True):
        dirs.sort()
        found.extend(os.path.join(folder, f) for f in sorted(files) if is_image_name(f))
    return found


def read_file_list(path: str | os.PathLike) -> list[str]:
    """Image paths from a text file, one a line; relative paths are relative to the list's folder.
    Blank lines and lines starting with # are ignored."""
    base = os.path.dirname(os.path.abspath(path))
    with open(path) as f:
        lines = [line.strip() for line in f]
    return [os.path.join(base, p) for p in lines if p and not p.startswith("#")]


def find_shards(spec: str | os.PathLike) -> list[str]:
    """Tar shards from a folder (its *.tar files, recursively), a glob, or one .tar file."""
    spec = os.fspath(spec)
    if os.path.isdir(spec):
        return sorted(glob.glob(os.path.join(spec, "**", "*.tar"), recursive=True))
    return sorted(glob.glob(spec, recursive=True))


def detect_kind(path: str) -> Literal["folder", "list", "tar"]:
    """tar: a .tar file, a glob, or a folder holding .tar files; list: another file; else folder."""
    if path.endswith(".tar") or any(c in path for c in "*?["):
        return "tar"
    if os.path.isfile(path):
        return "list"
    if os.path.isdir(path):
        if glob.glob(os.path.join(path, "**", "*.tar"), recursive=True):
            return "tar"
        return "folder"
    raise FileNotFoundError(f"no data at {path}")


# -- map-style: image files ------------------------------------------------------------------------
class ImageFiles(Dataset):
    """Image files by path. An unreadable file is skipped: the next file takes its place."""

    max_tries = 64
    """Consecutive unreadable files tolerated before giving up (the data is likely wrong)."""

    def __init__(
        self,
        paths: Sequence[str],
        transform: Transform,
        seed: int = 0,
        labels: Labels | None = None,
    ):
        if not paths:
            raise ValueError("no image files given")
        self.paths = list(paths)
        self.transform = transform
        self.seed = seed
        self.epoch = 0
        self.labels = labels

    def set_epoch(self, epoch: int) -> None:
        """New crops every epoch (read by DataLoader workers when they start)."""
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index: int) -> Sample:
        skipped: Skipped = []
        for k in range(min(self.max_tries, len(self.paths))):
            path = self.paths[(index + k) % len(self.paths)]
            try:
                img = open_image(path)
            except (UnreadableImageError, FileNotFoundError) as err:
                skipped.append((path, str(err)))
                continue
            x = _seeded(self.transform, img, stable_seed(self.seed, self.epoch, index))
            return (x if self.labels is None else (x, self.labels.of(path))), skipped
        raise UnreadableDataError(
            f"{len(skipped)} consecutive unreadable images starting at {self.paths[index]} "
            f"(last: {skipped[-1][0]}: {skipped[-1][1]}); is the data path right?"
        )


class EpochSampler(Sampler[int]):
    """This rank's indices of a seeded permutation per epoch (rank-strided), cut to equal length
    on every rank, optionally starting part-way in (to resume mid-epoch)."""

    def __init__(self, num_samples: int, rank: int = 0, world_size: int = 1, seed: int = 0):
        if num_samples < world_size:
            raise ValueError(f"{num_samples} images cannot be split over {world_size} ranks")
        self.num_samples, self.rank, self.world_size, self.seed = (
            num_samples,
            rank,
            world_size,
            seed,
        )
        self.epoch = 0
        self.start = 0

    @property
    def per_rank(self) -> int:
        return self.num_samples // self.world_size

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = epoch, start

    def __iter__(self) -> Iterator[int]:
        g = torch.Generator().manual_seed(stable_seed(self.seed, self.epoch))
        perm = torch.randperm(self.num_samples, generator=g)
        mine = perm[self.rank :: self.world_size][: self.per_rank]
        return iter(mine[self.start :].tolist())

    def __len__(self) -> int:
        return self.per_rank - self.start


# -- iterable: tar shards --------------------------------------------------------------------------
class TarShards(IterableDataset):
    """WebDataset-style shards: .tar files of images, read sequentially with tarfile.

    The shard order is shuffled each epoch; each (rank, worker) stream reads its own shards when
    there are at least as many shards as streams, else every stream reads all shards and keeps
    every S-th image. A buffer of raw bytes shuffles images across the shards being read.
    Non-image members (labels, json) are ignored; an unreadable image or shard is skipped.

    `sources` (lists of shards, e.g. photographs and in-domain frames) are read side by side:
    each stream reads its part of every source as above, and draws its next image from a source
    with a probability proportional to the images that source has left in the stream, so the
    sources are mixed through the whole epoch (not one after the other, shard by shard) and
    every image is still read once per epoch; the mix is the sources' sizes (equal sizes: half
    and half). One source (the default: all of `shards`) reads as it always has.
    """

    def __init__(
        self,
        shards: Sequence[str],
        transform: Transform,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        shuffle_buffer: int = 1000,
        labels: Labels | None = None,
        sources: Sequence[Sequence[str]] | None = None,
    ):
        if not shards:
            raise ValueError("no tar shards given")
        self.shards = list(shards)
        groups = [list(g) for g in sources] if sources else [self.shards]
        if [x for g in groups for x in g] != self.shards or not all(groups):
            raise ValueError("sources must split `shards`, in their order, into non-empty lists")
        # each source as indices into self.shards (sample ids and names stay per shard)
        start = [0]
        for g in groups:
            start.append(start[-1] + len(g))
        self.sources = [list(range(a, b)) for a, b in zip(start, start[1:], strict=False)]
        self._counts: list[int] | None = None
        self.transform = transform
        self.seed, self.rank, self.world_size = seed, rank, world_size
        self.shuffle_buffer = shuffle_buffer
        self.epoch = 0
        self.labels = labels

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def count_images(self) -> int:
        """Image members over all shards (reads the tar headers only)."""
        return sum(self.shard_counts())

    def shard_counts(self) -> list[int]:
        """Image members of each shard (tar headers only; read once)."""
        if self._counts is None:
            counts = []
            for shard in self.shards:
                n = 0
                # Member by member, so that a shard cut short (a copy or a write that stopped)
                # still counts the images before the cut; it is reported when read for training.
                try:
                    with tarfile.open(shard, "r|*") as tar:
                        for member in tar:
                            if member.isfile() and is_image_name(member.name):
                                n += 1
                except (tarfile.TarError, OSError, EOFError):
                    pass
                counts.append(n)
            self._counts = counts
        return self._counts

    def _members(self, stream: int, streams: int) -> Iterator[tuple[int, str, bytes | None, str]]:
        """(sample id, name, bytes or None, problem) in reading order for this stream."""
        g = torch.Generator().manual_seed(stable_seed(self.seed, self.epoch))
        plans = []  # per source: this stream's shards in reading order, and whether it has them
        for src in self.sources:
            order = [src[k] for k in torch.randperm(len(src), generator=g).tolist()]
            by_shard = len(src) >= streams
            plans.append((order[stream::streams] if by_shard else order, by_shard))
        if len(plans) == 1:
            yield from self._read(*plans[0], stream, streams)
            return
        # Several sources: each read as one would be, drawn from by what each has left here.
        counts = self.shard_counts()
        left = [
            sum(counts[i] for i in mine) // (1 if by_shard else streams) for mine, by_shard in plans
        ]
        parts = [self._read(mine, by_shard, stream, streams) for mine, by_shard in plans]
        rng = random.Random(stable_seed(self.seed, self.epoch, stream, len(plans)))
        alive = list(range(len(parts)))
        while alive:
            i = rng.choices(alive, [max(left[k], 1) for k in alive])[0]
            item = next(parts[i], None)
            if item is None:
                alive.remove(i)
                continue
            left[i] -= 1
            yield item

    def _read(
        self, mine: list[int], by_shard: bool, stream: int, streams: int
    ) -> Iterator[tuple[int, str, bytes | None, str]]:
        """The members of shards `mine` in order (every `streams`-th image from `stream` on
        where the stream does not have shards of its own)."""
        ordinal = 0
        for shard_index in mine:
            shard = self.shards[shard_index]
            try:
                # "r|" streams the file front to back: no seeks, as on a network file system.
                with tarfile.open(shard, "r|*") as tar:
                    for member in tar:
                        if not (member.isfile() and is_image_name(member.name)):
                            continue
                        ordinal += 1
                        if not by_shard and (ordinal - 1) % streams != stream:
                            continue
                        f = tar.extractfile(member)
                        data = f.read() if f is not None else None
                        yield stable_seed(shard_index, ordinal), f"{shard}/{member.name}", data, ""
            except (tarfile.TarError, OSError, EOFError) as err:
                yield -1, shard, None, f"unreadable shard ({type(err).__name__}: {err})"

    def __iter__(self) -> Iterator[Sample]:
        info = get_worker_info()
        workers, worker = (info.num_workers, info.id) if info is not None else (1, 0)
        streams = self.world_size * workers
        stream = self.rank * workers + worker
        rng = random.Random(stable_seed(self.seed, self.epoch, stream))
        buffer: list[tuple[int, str, bytes | None, str]] = []
        held: Sample | None = None
        pending: Skipped = []

        def shuffled() -> Iterator[tuple[int, str, bytes | None, str]]:
            if self.shuffle_buffer <= 1:
                yield from self._members(stream, streams)
                return
            for item in self._members(stream, streams):
                if len(buffer) < self.shuffle_buffer:
                    buffer.append(item)
                    continue
                j = rng.randrange(len(buffer))
                buffer[j], item = item, buffer[j]
                yield item
            rng.shuffle(buffer)
            yield from buffer

        # One sample is held back so files skipped after it can still be reported with it.
        for sample_id, name, data, problem in shuffled():
            if data is None:
                (held[1] if held else pending).append((name, problem or "no data"))
                continue
            try:
                img = open_image(data)
            except UnreadableImageError as err:
                (held[1] if held else pending).append((name, str(err)))
                continue
            if held is not None:
                yield held
            x = _seeded(self.transform, img, stable_seed(self.seed, self.epoch, sample_id))
            if self.labels is not None:
                x = (x, self.labels.of(name))
            held, pending = (x, pending), []
        if held is not None:
            yield held
        elif pending:
            warnings.warn(
                f"{len(pending)} unreadable files in a data stream with no readable image "
                f"(first: {pending[0][0]})",
                stacklevel=2,
            )


def collate(batch: list[Sample]) -> tuple[torch.Tensor, Skipped]:
    """Stack images (N, 3, S, S); concatenate the skipped-file reports."""
    images = torch.stack([x for x, _ in batch])
    skipped = [s for _, sk in batch for s in sk]
    return images, skipped


def collate_labelled(
    batch: list[tuple[tuple[torch.Tensor, int], Skipped]],
) -> tuple[torch.Tensor, torch.Tensor, Skipped]:
    """Stack images (N, 3, S, S) and their labels (N,) of a labelled dataset; concatenate the
    skipped-file reports."""
    images = torch.stack([x for (x, _), _ in batch])
    labels = torch.tensor([y for (_, y), _ in batch], dtype=torch.long)
    return images, labels, [s for _, sk in batch for s in sk]


class LabelError(UserError, KeyError):
    """An image without a label in the labels file."""

    def __str__(self) -> str:  # (KeyError's str() is the repr of its message)
        return str(self.args[0]) if self.args else ""


class Labels:
    """Class labels of images by file name, from a TSV file with a header naming a `member`
    column (an image's file name: its tar member name, or the file's name in a folder) and a
    `class` column (an integer, 0 to num_classes - 1), e.g. Tiny ImageNet's labels.tsv."""

    def __init__(self, path: str | os.PathLike):

        path = os.fspath(path)
        try:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f, delimiter="\t"))
        except OSError as err:
            raise FileNotFoundError(f"cannot read the labels file {path}: {err}") from err
        if not rows or not {"member", "class"} <= set(rows[0]):
            raise ValueError(
                f"{path} is not a labels file: it needs a header line with tab-separated "
                "'member' and 'class' columns and one line per image"
            )
        self.path = path
        self.by_name: dict[str, int] = {}
        for k, row in enumerate(rows, start=2):
            try:
                label = int(row["class"])
            except (TypeError, ValueError):
                raise ValueError(
                    f"{path} line {k}: class {row['class']!r} is not an integer"
                ) from None
            self.by_name[os.path.basename(row["member"])] = label
        self.num_classes = max(self.by_name.values()) + 1

    def of(self, name: str) -> int:
        """The label of the image named `name` (a path or shard/member: its last part)."""
        try:
            return self.by_name[os.path.basename(name)]
        except KeyError:
            raise LabelError(
                f"{self.path} has no label for {name}: labels and images must come from one "
                "data set"
            ) from None


def build_dataset(
    paths: Sequence[str],
    kind: DataKind,
    transform: Transform,
    seed: int = 0,
    rank: int = 0,
    world_size: int = 1,
    shuffle_buffer: int = 1000,
    labels: Labels | None = None,
) -> ImageFiles | TarShards:
    """One dataset over several sources of the same kind (folders and lists may be mixed);
    with `labels`, its samples are (image, class) pairs."""
    if not paths:
        raise ValueError("no data paths given")
    kinds = [detect_kind(p) if kind == "auto" else kind for p in paths]
    if "tar" in kinds:
        if set(kinds) != {"tar"}:
            raise ValueError("tar shards cannot be mixed with image folders or lists")
        # Each folder or glob is one source, read side by side with the others (TarShards);
        # shards named one by one (a glob the shell expanded) join their folder's source.
        groups: dict[tuple[str, str], list[str]] = {}
        for p in paths:
            found = find_shards(p)
            if not found:
                raise FileNotFoundError(f"no .tar files at {p}")
            one_file = os.path.isfile(p) and p.endswith(".tar")
            key = ("folder", os.path.dirname(os.path.abspath(p))) if one_file else ("spec", p)
            group = groups.setdefault(key, [])
            group += [s for s in found if s not in group]
        sources = list(groups.values())
        shards = [s for found in sources for s in found]
        ds = TarShards(shards, transform, seed, rank, world_size, shuffle_buffer, labels, sources)
        if len(sources) > 1:
            ds.shard_counts()  # once, here: the loader's workers get the counts with the dataset
        return ds
    files: list[str] = []
    for p, k in zip(paths, kinds, strict=True):
        if k == "list" and is_image_name(p):
            found = [p] if os.path.isfile(p) else []  # one image file
        elif k == "list":
            try:
                found = read_file_list(p)
            except UnicodeDecodeError:
                raise ValueError(
                    f"{p} is neither an image file (by its extension) nor a text file listing "
                    "image paths; give images, a folder of them, a list or tar shards"
                ) from None
        else:
            found = find_images(p)
        if not found:
            raise FileNotFoundError(f"no images at {p}")
        files.extend(found)
    return ImageFiles(files, transform, seed, labels)


def held_out_images(sources: Sequence[str], img_size: int, count: int) -> torch.Tensor:
    """The first `count` readable images of `sources` (as for `build_dataset`, in their order),
    resized and centre-cropped to `img_size` and normalised: (N, 3, S, S), for a held-out loss."""
    dataset = build_dataset(sources, "auto", eval_transform(img_size), shuffle_buffer=1)
    loader = DataLoader(dataset, batch_size=min(count, 250), collate_fn=collate, num_workers=0)
    chunks: list[torch.Tensor] = []
    have = 0
    for imgs, _ in loader:
        chunks.append(imgs[: count - have])
        have += len(chunks[-1])
        if have >= count:
            break
    if not have:
        raise FileNotFoundError(f"no readable held-out images at {', '.join(sources)}")
    return torch.cat(chunks)


# -- video frames ----------------------------------------------------------------------------------
@dataclass
class FrameStats:
    """What sample_frames did."""

    videos: int = 0
    """Video files found."""
    sampled: int = 0
    """Videos whose frames were written by this call."""
    already_done: int = 0
    """Videos skipped because their frame folder exists (an earlier call wrote it)."""
    failed: int = 0
    """Unreadable videos (nothing is kept from them)."""
    frames: int = 0
    """JPEG frames written by this call."""
    failures: list[str] = field(default_factory=list)
    """"path: reason" of each unreadable video."""


def find_videos(root: str | os.PathLike) -> list[str]:
    root = os.fspath(root)
    found = []
    for folder, dirs, files in os.walk(root, followlinks=True):
        dirs.sort()
        found.extend(
            os.path.join(folder, f) for f in sorted(files) if f.lower().endswith(VIDEO_EXTENSIONS)
        )
    return found


def video_frames(path: str, fps: float) -> Iterator[Image.Image]:
    """Decoded frames at times 0, 1/fps, 2/fps, ... from the first frame (the first frame at or
    after each time)."""
    import av  # optional: only video sources need it

    with av.open(path) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        rate = float(stream.average_rate or 0) or 25.0
        t0: float | None = None
        next_k = 0
        for i, frame in enumerate(container.decode(stream)):
            t = frame.time if frame.time is not None else i / rate
            if t0 is None:
                t0 = t
            if (t - t0) * fps + 1e-6 >= next_k:
                yield frame.to_image()  # converted only when kept: most frames are dropped
                next_k = math.floor((t - t0) * fps + 1e-6) + 1


def sample_frames(
    video_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    fps: float,
    max_side: int = 0,
    quality: int = 90,
) -> FrameStats:
    """Write JPEG frames of every video under video_dir at `fps` (Epic-Kitchens 1, Something-
    Something 0.3 in MVP) to out_dir/<video path without extension>/<frame>.jpg.

    Each video is written into a `.partial` folder renamed when complete, so an interrupted call
    can be rerun and continues with the videos not yet done. Unreadable videos are skipped and
    counted. max_side > 0 shrinks frames so their longer side is at most that.
    """
    import av  # optional: only video sources need it

    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    video_dir, out_dir = os.fspath(video_dir), os.fspath(out_dir)
    stats = FrameStats()
    for path in find_videos(video_dir):
        stats.videos += 1
        rel = os.path.splitext(os.path.relpath(path, video_dir))[0]
        final = os.path.join(out_dir, rel)
        if os.path.isdir(final):
            stats.already_done += 1
            continue
        partial = final + ".partial"
        shutil.rmtree(partial, ignore_errors=True)
        os.makedirs(partial)
        n = 0
        try:
            for img in video_frames(path, fps):
                if max_side and max(img.size) > max_side:
                    img.thumbnail((max_side, max_side), Image.Resampling.BICUBIC)
                img.save(os.path.join(partial, f"{n:06d}.jpg"), quality=quality)
                n += 1
            if n == 0:
                raise ValueError("no decodable frames")
        except (av.FFmpegError, OSError, ValueError, IndexError) as err:
            shutil.rmtree(partial, ignore_errors=True)
            stats.failed += 1
            stats.failures.append(f"{path}: {type(err).__name__}: {err}")
            continue
        os.replace(partial, final)
        stats.sampled += 1
        stats.frames += n
    return stats


# -- a synthetic image set -------------------------------------------------------------------------
SYNTHETIC_NOTE = """\
SYNTHETIC IMAGES, generated by `mvp data synthetic` (mvp.pretrain.data.make_synthetic_images).

Procedurally rendered with PIL: colour gradients and stripe/checker/noise textures with random
ellipses, rectangles and polygons on top. They are not photographs and contain no real objects,
hands or scenes. They exist so MAE pre-training can be run end to end on a CPU in minutes; an
encoder trained on them is not a useful visual representation for control.
"""


def _background(rng: np.random.Generator, size: int) -> Image.Image:
    yy, xx = np.mgrid[0:size, 0:size] / max(size - 1, 1)
    c0, c1 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
    style = rng.integers(4)
    if style == 0:  # linear gradient at a random angle
        a = rng.uniform(0, 2 * np.pi)
        t = (np.cos(a) * xx + np.sin(a) * yy - min(0, np.cos(a)) - min(0, np.sin(a))) / (
            abs(np.cos(a)) + abs(np.sin(a))
        )
    elif style == 1:  # stripes
        a, freq = rng.uniform(0, np.pi), rng.uniform(2, 10)
        t = 0.5 + 0.5 * np.sin(2 * np.pi * freq * (np.cos(a) * xx + np.sin(a) * yy))
    elif style == 2:  # checkerboard
        k = int(rng.integers(2, 9))
        t = ((np.floor(xx * k) + np.floor(yy * k)) % 2).astype(float)
    else:  # smooth noise: upsampled random grid
        k = int(rng.integers(3, 8))
        small = Image.fromarray((rng.uniform(0, 255, (k, k))).astype(np.uint8))
        t = np.asarray(small.resize((size, size), Image.Resampling.BICUBIC), dtype=float) / 255
    rgb = c0[None, None] * (1 - t[..., None]) + c1[None, None] * t[..., None]
    rgb += rng.normal(0, 6, rgb.shape)  # sensor-like grain
    return Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8))


def synthetic_image(rng: np.random.Generator, size: int) -> Image.Image:
    """One procedurally rendered image: a textured background with 1-5 coloured shapes."""
    img = _background(rng, size)
    draw = ImageDraw.Draw(img)
    for _ in range(int(rng.integers(1, 6))):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        outline = tuple(int(c) for c in rng.integers(0, 256, 3))
        cx, cy = rng.uniform(0, size, 2)
        r = rng.uniform(0.08, 0.35) * size
        box = [cx - r, cy - r * rng.uniform(0.5, 1.5), cx + r, cy + r * rng.uniform(0.5, 1.5)]
        box = [min(box[0], box[2]), min(box[1], box[3]), max(box[0], box[2]), max(box[1], box[3])]
        width = int(rng.integers(0, max(2, size // 32)))
        shape = rng.integers(3)
        if shape == 0:
            draw.ellipse(box, fill=colour, outline=outline, width=width)
        elif shape == 1:
            draw.rectangle(box, fill=colour, outline=outline, width=width)
        else:
            k = int(rng.integers(3, 7))
            angles = np.sort(rng.uniform(0, 2 * np.pi, k))
            radii = r * rng.uniform(0.5, 1.0, k)
            pts = [
                (cx + q * np.cos(a), cy + q * np.sin(a)) for a, q in zip(angles, radii, strict=True)
            ]
            draw.polygon(pts, fill=colour, outline=outline)
    if rng.uniform() < 0.3:
        img = img.filter(ImageFilter.GaussianBlur(rng.uniform(0.3, 1.2)))
    return img


def make_synthetic_images(
    out_dir: str | os.PathLike, count: int, size: int = 64, seed: int = 0
) -> list[str]:
    """Write `count` synthetic JPEGs (size x size) and a SYNTHETIC.txt saying what they are."""
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "SYNTHETIC.txt"), "w") as f:
        f.write(SYNTHETIC_NOTE)
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(count):
        path = os.path.join(out_dir, f"{i // 1000:04d}", f"synthetic_{i:07d}.jpg")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        synthetic_image(rng, size).save(path, quality=92)
        paths.append(path)
    return paths
