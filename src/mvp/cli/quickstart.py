"""`mvp quickstart`: the paper's pipeline at CPU scale, offline, in one command.

1. a synthetic image set (PIL shapes and textures; not real-world images, see SYNTHETIC.txt),
2. MAE pre-training of a small ViT on it (`cpu_tiny`: 64 px, patch 8),
3. the reconstruction figure (masked | reconstruction | original),
4. PPO on FrankaReach from 64 x 64 wrist-camera pixels through the frozen encoder,
5. evaluation (mean actions, 200 episodes) with a video, a success curve and report.md.

It is a smoke-scale rehearsal of the method, not a reproduction of the paper's numbers: the
pre-training images are synthetic and every budget is a few minutes.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass

from mvp.rl.plots import plot_success


@dataclass
class QuickstartConfig:
    """Pre-train a small MAE, freeze it, train FrankaReach from pixels, write a report."""

    out: str = "out/quickstart"
    """Output folder (images/, mae/, ppo/, report.md, figures)."""
    images: int = 2000
    """Synthetic pre-training images (64 x 64)."""
    pretrain_steps: int = 1500
    """MAE optimizer steps (batch 64)."""
    task: str = "FrankaReach"
    """Task to learn from pixels."""
    num_envs: int = 64
    """Envs for PPO."""
    iterations: int = 100
    """PPO iterations (num_envs x 32 steps each)."""
    eval_episodes: int = 200
    """Episodes of the final evaluation."""
    seed: int = 0
    """Seed of every step."""


def main(cfg: QuickstartConfig) -> None:
    from mvp.cli import main as mvp

    out = os.path.abspath(cfg.out)
    images, mae, ppo = (os.path.join(out, d) for d in ("images", "mae", "ppo"))
    timings: dict[str, float] = {}

    def step(name: str, argv: list[str]) -> None:
        print(f"\n== {name}: mvp {' '.join(argv)}", flush=True)
        start = time.perf_counter()
        mvp(argv)
        timings[name] = time.perf_counter() - start

    s = str(cfg.seed)
    step("images", ["data", "synthetic", "--out", images, "--count", str(cfg.images), "--seed", s])
    step(
        "pretrain",
        [
            "pretrain",
            "train",
            "--data",
            images,
            "--model",
            "cpu_tiny",
            "--batch-size",
            "64",
            "--steps",
            str(cfg.pretrain_steps),
            "--run-dir",
            mae,
            "--seed",
            s,
        ],
    )
    figure = os.path.join(out, "reconstructions.png")
    step("figure", ["pretrain", "visualize", "--run", mae, "--images", images, "--out", figure])
    step(
        "ppo",
        [
            "train",
            "--task",
            cfg.task,
            "--obs",
            "pixels",
            "--image-size",
            "64",
            "--encoder",
            os.path.join(mae, "encoder.safetensors"),
            "--num-envs",
            str(cfg.num_envs),
            "--iterations",
            str(cfg.iterations),
            "--run-dir",
            ppo,
            "--seed",
            s,
            "--no-progress",
        ],
    )
    step(
        "eval",
        ["eval", "--run", ppo, "--episodes", str(cfg.eval_episodes), "--video-episodes", "2"],
    )
    curve = os.path.join(out, "success_curve.png")
    plot_success([("MAE (synthetic images), frozen", ppo)], curve, title=f"{cfg.task} from pixels")
    with open(os.path.join(ppo, "eval.json")) as f:
        result = json.load(f)
    lo, hi = result["success_ci95"]
    report = f"""# Quick start report

CPU-scale rehearsal of MVP: MAE pre-training of a small ViT (`cpu_tiny`: 64 px, patch 8, width
128, depth 4) on {cfg.images} **synthetic** images (PIL shapes and textures, see
`images/SYNTHETIC.txt`; not the paper's real-world images), frozen, then PPO on {cfg.task} from
64 x 64 wrist-camera pixels with {cfg.num_envs} envs for {cfg.iterations} iterations
({result["env_steps"]:,} env steps). The paper trains for 4.1 M steps with a ViT-S pre-trained on
700 k real images; this run says that the pipeline works end to end, not how good MVP is.

- Evaluation ({result["episodes"]} episodes, mean actions): success rate
  **{result["success_rate"]:.3f}** (95 % CI {lo:.3f}-{hi:.3f}), mean return
  {result["mean_return"]:.2f}.
- Success curve over training: `success_curve.png`. Video of evaluation episodes (wrist and
  third-person views): `ppo/eval.mp4`. MAE reconstructions (masked | reconstruction | original):
  `reconstructions.png`.
- Wall-clock per stage (s): {", ".join(f"{k} {v:.0f}" for k, v in timings.items())}.

![success](success_curve.png)
![reconstructions](reconstructions.png)
"""
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report)
    print(f"\nwrote {os.path.join(out, 'report.md')}")
