"""In-domain frames for MAE pre-training: wrist-camera images rendered from PixMC tasks.

    collect_frames("data/pixmc64", tasks=["FrankaReach", "KukaPick"], frames=7680, image_size=64)

Each env's episode is driven either by the task's scripted solver (so that grasps, lifted
objects, open drawers and reached goals appear) or by a smoothed random walk (so that the arm
sweeps the scene as an untrained policy does), chosen per episode with probability
`scripted_fraction`. Every `every`-th step each env's wrist frame is kept (consecutive frames are
nearly identical). The frames are written as PNG members of tar shards (`shard-00000.tar`, ...,
the format `mvp pretrain train --data DIR` reads), with `manifest.json`: tasks, version, frame
counts, seeds, image size and the shard list. A shard is written whole under a temporary name
and then renamed, so a killed collection leaves only complete shards behind, and the same
command continues it: the shards already there are kept, and the collection goes on from the
first missing one with the same seeds.
"""

from __future__ import annotations

import io
import json
import os
import tarfile
from collections.abc import Sequence
from typing import Any

import numpy as np

from mvp.envs import TASKS, VERSION, PixMCEnv, make_task
from mvp.envs.core import IMAGE_SIZE
from mvp.envs.scripted import make_solver
from mvp.files import write_text_atomic
from mvp.runs.lock import writes_folder

MANIFEST = "manifest.json"
FORMAT = 1
RANDOM_SMOOTHING = 0.9
"""Random actions: a_t = clip(0.9 a_{t-1} + 0.3 N(0, 1), -1, 1), a walk that sweeps the arm."""


def _png(image: np.ndarray) -> bytes:
    from PIL import Image  # only when frames are written

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _write_shard(path: str, members: list[tuple[str, bytes]]) -> None:
    part = path + ".part"
    with tarfile.open(part, "w") as tar:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    os.replace(part, path)


def task_frames(frames: int, tasks: Sequence[str]) -> dict[str, int]:
    """Frames per task: an even split, the remainder to the first tasks."""
    base, extra = divmod(frames, len(tasks))
    return {t: base + (i < extra) for i, t in enumerate(tasks)}


def frame_stream(
    task: str,
    frames: int,
    image_size: int,
    seed: int,
    num_envs: int,
    every: int,
    scripted_fraction: float,
    version: int | None = None,
):
    """Yields (N, H, W, 3) uint8 batches of one task's wrist frames until `frames` are given."""

    rng = np.random.default_rng(seed)
    env = PixMCEnv(
        make_task(task, VERSION if version is None else version),
        num_envs,
        obs=("state",),
        image_size=image_size,
        seed=seed,
    )
    with env:
        solver = make_solver(env)
        env.reset(seed=seed)
        scripted = rng.random(num_envs) < scripted_fraction
        action = np.zeros((num_envs, env.action_dim))
        given, step = 0, 0
        while given < frames:
            if step % every == 0:
                batch = env.render_wrist()[: frames - given]
                given += len(batch)
                yield batch
            walk = RANDOM_SMOOTHING * action + 0.3 * rng.standard_normal(action.shape)
            action = np.clip(walk, -1.0, 1.0)
            act = np.where(scripted[:, None], solver.act(), action)
            _, _, _, _, info = env.step(act)
            done = info["done"].numpy()
            scripted[done] = rng.random(int(done.sum())) < scripted_fraction
            step += 1


@writes_folder("out", "mvp data collect")
def collect_frames(
    out: str,
    tasks: Sequence[str],
    frames: int,
    image_size: int = IMAGE_SIZE,
    seed: int = 0,
    num_envs: int = 16,
    every: int = 4,
    scripted_fraction: float = 0.5,
    shard_size: int = 1024,
    version: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Render `frames` wrist frames split over `tasks` (empty: every task) into tar shards
    under `out`; returns the manifest (also written to out/manifest.json). See the module
    docstring. One process writes the folder at a time (mvp.runs.lock)."""

    tasks = list(tasks) or list(TASKS)
    unknown = [t for t in tasks if t not in TASKS]
    if unknown or not tasks:
        raise ValueError(f"unknown tasks {unknown}; registered tasks: {', '.join(TASKS)}")
    if frames < 1 or image_size < 8 or num_envs < 1 or every < 1 or shard_size < 1:
        raise ValueError(
            "frames, num_envs, every and shard_size must be at least 1 and image_size at least 8 "
            f"(got {frames}, {num_envs}, {every}, {shard_size}, {image_size})"
        )
    if not 0.0 <= scripted_fraction <= 1.0:
        raise ValueError(f"scripted_fraction must be in [0, 1], got {scripted_fraction}")
    version = VERSION if version is None else version
    os.makedirs(out, exist_ok=True)
    counts = task_frames(frames, tasks)
    settings = {
        "format": FORMAT,
        "image_size": image_size,
        "seed": seed,
        "num_envs": num_envs,
        "every": every,
        "scripted_fraction": scripted_fraction,
        "shard_size": shard_size,
        "task_version": version,
        "tasks": {
            t: {"frames": n, "seed": seed + 1000 * i} for i, (t, n) in enumerate(counts.items())
        },
    }
    path = os.path.join(out, MANIFEST)
    if os.path.exists(path):
        with open(path) as f:
            done = json.load(f)
        if {k: v for k, v in done.items() if k != "shards"} != settings:
            raise FileExistsError(
                f"{out} holds a collection made with other settings ({path}); choose another "
                "--out or remove it"
            )
        return done
    # Frames are numbered over all tasks in order; shard k holds frames [k * size, (k+1) * size).
    shards = [f"shard-{k:05d}.tar" for k in range(-(-frames // shard_size))]
    have = {s for s in shards if os.path.exists(os.path.join(out, s))}
    bar = None
    if progress:
        from tqdm import tqdm  # only with a progress bar

        bar = tqdm(total=frames, desc="frames", unit="frame")
    members: list[tuple[str, bytes]] = []
    index = 0
    for task, meta in settings["tasks"].items():
        first, last = index // shard_size, (index + meta["frames"] - 1) // shard_size
        if all(shards[k] in have for k in range(first, last + 1)):  # this task's shards exist
            index += meta["frames"]
            members = []
            if bar:
                bar.update(meta["frames"])
            continue
        stream = frame_stream(
            task,
            meta["frames"],
            image_size,
            meta["seed"],
            num_envs,
            every,
            scripted_fraction,
            version,
        )
        for batch in stream:
            for image in batch:
                shard = shards[index // shard_size]
                if shard not in have:
                    members.append((f"{task}/{task}-{index:07d}.png", _png(image)))
                index += 1
                if index % shard_size == 0 or index == frames:
                    if shard not in have and members:
                        _write_shard(os.path.join(out, shard), members)
                    members = []
            if bar:
                bar.update(len(batch))
    if bar:
        bar.close()
    manifest = {**settings, "shards": shards}
    write_text_atomic(path, json.dumps(manifest, indent=2) + "\n")
    return manifest
