"""`mvp render`: what the wrist camera sees — a PNG grid of frames and an MP4 of one episode."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from mvp.runs.checks import check_numbers


@dataclass
class RenderConfig:
    """Render a task: a grid of wrist-camera frames of reset envs, and one episode as a video."""

    task: str = "FrankaReach"
    """Registered task name (see `mvp tasks`)."""
    out: str = "out/render"
    """Output folder; it receives wrist_grid.png and episode.mp4."""
    grid: int = 4
    """The PNG holds grid x grid frames, one per env after reset."""
    image_size: int = 224
    """Wrist-camera image side in pixels."""
    video_size: int = 352
    """Height of each view in the MP4 (wrist and third-person side by side); a multiple of 16."""
    steps: int = 0
    """Steps in the video; 0 means one full episode."""
    visual: str = "fast"
    """Visual mode: `fast` (decimated meshes, no shadows) or `full` (original meshes with shadows,
    for figures; about 30x slower on a CPU)."""
    seed: int = 0
    """Reset and action seed."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("grid", "image_size", "video_size"), non_negative=("steps",))


def main(cfg: RenderConfig) -> None:
    import imageio.v3 as iio

    from mvp.envs import PixMCEnv

    os.makedirs(cfg.out, exist_ok=True)
    n = cfg.grid * cfg.grid
    with PixMCEnv(
        cfg.task, n, obs=("pixels",), image_size=cfg.image_size, visual=cfg.visual, seed=cfg.seed
    ) as env:
        pixels = env.reset(seed=cfg.seed)["pixels"].permute(0, 2, 3, 1).numpy()
        s = cfg.image_size
        grid = pixels.reshape(cfg.grid, cfg.grid, s, s, 3).transpose(0, 2, 1, 3, 4)
        grid_path = os.path.join(cfg.out, "wrist_grid.png")
        iio.imwrite(grid_path, grid.reshape(cfg.grid * s, cfg.grid * s, 3))

        # Random actions, smoothed so that the arm sweeps instead of jittering.
        rng = np.random.default_rng(cfg.seed)
        action = np.zeros((n, env.action_dim))
        frames = []
        h = cfg.video_size
        steps = cfg.steps or env.episode_length
        for _ in range(steps):
            wrist = env.render_camera(0, "wrist", (h, h))
            third = env.render_camera(0, "third", (h, (h * 4 // 3) // 16 * 16))
            frames.append(np.concatenate([wrist, third], axis=1))
            action = 0.9 * action + 0.1 * rng.uniform(-1, 1, action.shape) * 3
            _, _, terminated, truncated, _ = env.step(action)
            if bool(terminated[0] | truncated[0]):
                break
    video_path = os.path.join(cfg.out, "episode.mp4")
    iio.imwrite(video_path, np.stack(frames), fps=30, codec="libx264")
    print(f"wrote {grid_path} ({n} wrist frames) and {video_path} ({len(frames)} frames)")
