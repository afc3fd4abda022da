"""`mvp data frames`: video frames for pre-training; `mvp data synthetic`: a synthetic set;
`mvp data collect`: in-domain wrist-camera frames rendered from PixMC tasks."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Literal

import tyro

from mvp.envs.core import IMAGE_SIZE
from mvp.pretrain.data import FRAME_RATES, make_synthetic_images, sample_frames
from mvp.runs.checks import check_numbers


@dataclass
class FramesConfig:
    """Write JPEG frames of every video under a folder at a fixed rate (MVP's HOI data)."""

    video_dir: tyro.conf.Positional[str]
    """Folder of videos (searched recursively: mp4, mkv, avi, webm, mov, m4v)."""
    out: str
    """Output folder: <out>/<video path without extension>/<frame>.jpg."""
    fps: float = 0.0
    """Frames per second to keep; 0 takes the preset's."""
    preset: Literal["epic_kitchens", "something_something"] = "epic_kitchens"
    """MVP's rates: Epic-Kitchens 1 fps, Something-Something 0.3 fps."""
    max_side: int = 0
    """Shrink frames so their longer side is at most this (0 keeps the size)."""
    quality: int = 90
    """JPEG quality."""

    def __post_init__(self) -> None:
        check_numbers(self, non_negative=("fps", "max_side"), ranges={"quality": (1, 100)})

    @property
    def rate(self) -> float:
        return self.fps or FRAME_RATES[self.preset]


def main_frames(cfg: FramesConfig) -> None:
    stats = sample_frames(cfg.video_dir, cfg.out, cfg.rate, cfg.max_side, cfg.quality)
    for failure in stats.failures:
        print(f"mvp data frames: skipped unreadable video {failure}", file=sys.stderr)
    print(
        f"{stats.videos} videos: {stats.sampled} sampled ({stats.frames} frames at {cfg.rate:g} "
        f"fps), {stats.already_done} already done, {stats.failed} unreadable"
    )
    if stats.videos == 0:
        print(f"mvp data frames: no videos under {cfg.video_dir}", file=sys.stderr)
        raise SystemExit(1)


@dataclass
class SyntheticConfig:
    """Write procedurally rendered images (PIL shapes and textures, not photographs) for a CPU
    quick start of MAE pre-training."""

    out: str = "data/synthetic"
    """Output folder (gets a SYNTHETIC.txt saying what the images are)."""
    count: int = 2000
    """Number of images."""
    image_size: int = IMAGE_SIZE
    """Image side in pixels."""
    seed: int = 0
    """Seed of the generator."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("count",), ranges={"image_size": (16, 4096)})


def main_synthetic(cfg: SyntheticConfig) -> None:
    paths = make_synthetic_images(cfg.out, cfg.count, cfg.image_size, cfg.seed)
    size = cfg.image_size
    print(f"wrote {len(paths)} synthetic {size}x{size} images to {cfg.out}")


@dataclass
class CollectConfig:
    """Render in-domain wrist-camera frames from PixMC tasks into tar shards for MAE
    pre-training (scripted-solver and random-action episodes mixed)."""

    out: str = "data/pixmc"
    """Output folder: shard-*.tar of PNG frames and manifest.json."""
    tasks: tuple[str, ...] = ()
    """Tasks to render (none given: all eight, both robots)."""
    frames: int = 7680
    """Frames in all, split evenly over the tasks."""
    image_size: int = IMAGE_SIZE
    """Frame side in pixels."""
    seed: int = 0
    """Seed of the episodes (each task gets its own, from it)."""
    num_envs: int = 16
    """Envs per task stepped together."""
    every: int = 4
    """Keep each env's frame every this many steps."""
    scripted_fraction: float = 0.5
    """Share of episodes driven by the scripted solver (the rest: a smoothed random walk)."""
    shard_size: int = 1024
    """Frames per tar shard."""
    task_version: int = -1
    """Rule version of the tasks (-1: the benchmark's)."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=("frames", "num_envs", "every", "shard_size"),
            fractions=("scripted_fraction",),
            ranges={"image_size": (16, 4096)},
        )


def main_collect(cfg: CollectConfig) -> None:
    from mvp.pretrain.collect import collect_frames

    manifest = collect_frames(
        cfg.out,
        cfg.tasks,
        cfg.frames,
        cfg.image_size,
        cfg.seed,
        cfg.num_envs,
        cfg.every,
        cfg.scripted_fraction,
        cfg.shard_size,
        None if cfg.task_version == -1 else cfg.task_version,
        cfg.progress,
    )
    counts = ", ".join(f"{t} {m['frames']}" for t, m in manifest["tasks"].items())
    print(
        f"wrote {cfg.frames} frames ({cfg.image_size} px) in {len(manifest['shards'])} shards "
        f"to {cfg.out}: {counts}"
    )
