"""`mvp quickstart`: the paper's pipeline at CPU scale, offline, in one command.

1. in-domain frames: wrist-camera images rendered from every PixMC task (`mvp data collect`),
2. MAE pre-training of a small ViT on them (`cpu_tiny`: 64 px, patch 8),
3. the reconstruction figure on held-out frames (masked | reconstruction | original),
4. PPO on FrankaReach from 64 x 64 wrist-camera pixels through the frozen encoder,
5. evaluation (mean actions, 200 episodes) with a video, a success curve and report.md.

It is a CPU-scale rehearsal of the method, not a reproduction of the paper's numbers: the paper
pre-trains on 700 k real-world images and trains for 4.1 M env steps; here the images are the
tasks' own frames and every budget is minutes. `--encoder NAME` freezes a released encoder in
place of stages 1-3 (the released `vit_patch8.mae_pixmc_cpu_tiny` is what they make).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

from mvp.encoders.weights import WEIGHTS, find_weights
from mvp.rl.plots import plot_success
from mvp.runs import RunFolderError
from mvp.runs.checks import check_numbers
from mvp.runs.folder import held_run_files

MIN_FRAMES = 128
"""The fewest frames the pre-training stage can make a step of (2 workers x batch 64)."""


@dataclass
class QuickstartConfig:
    """Pre-train a small MAE on in-domain frames, freeze it, train FrankaReach from pixels,
    write a report."""

    out: str = "out/quickstart"
    """Output folder (frames/, heldout/, mae/, ppo/, report.md, figures)."""
    frames: int = 7680
    """In-domain pre-training frames (64 x 64), split over the eight tasks."""
    pretrain_steps: int = 1500
    """MAE optimizer steps (batch 64)."""
    task: str = "FrankaReach"
    """Task to learn from pixels."""
    num_envs: int = 256
    """Envs for PPO."""
    iterations: int = 70
    """PPO iterations (num_envs x 32 steps each). 256 x 70 (0.57 M env steps) fills the 25
    minutes the whole quick start should take on a 2-core CPU (docs/notes/pixels-v1.md, "The
    quick start"); the policy begins to learn there (0.040 success, one run). The 200-iteration
    run of docs/results.md ("From pixels") passed 0.50 at 1.25 M steps: about 40 minutes here in
    all, not measured as a quick start."""
    eval_episodes: int = 200
    """Episodes of the final evaluation."""
    encoder: str = ""
    """A released encoder to freeze instead of pre-training one here (`mvp encoders list`, e.g.
    `vit_patch8.mae_pixmc_cpu_tiny`, which is what the pre-training stage makes:
    benchmarks/release_mae_pixmc.sh): the frames, pre-training and reconstruction stages are
    skipped and the report names the encoder. Unset: the whole chain runs here."""
    image_size: int = 0
    """Wrist-frame side for PPO; 0: the encoder's own (64 for the one pre-trained here, 128 for
    `vit_patch16.mae_pixmc_cpu_tiny_128`)."""
    seed: int = 0
    """Seed of every step."""
    progress: bool = True
    """Progress bars in every stage."""

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=("frames", "pretrain_steps", "num_envs", "iterations", "eval_episodes"),
            non_negative=("image_size",),
        )
        if self.encoder:  # a name of the registry, checked before any stage
            spec = find_weights(self.encoder)
            if spec is None:
                names = ", ".join(n for n, w in WEIGHTS.items() if w.source == "package")
                raise ValueError(
                    f"--encoder {self.encoder!r} is no registered encoder; the released ones "
                    f"(no download): {names}; all of them: `mvp encoders list`"
                )
            if not self.image_size:
                self.image_size = spec.input_size
        elif not self.image_size:
            self.image_size = 64
        # The stages' settings checked together before the first one runs: pre-training reads
        # the frames in two data-loader workers, each making whole batches of 64.
        if not self.encoder and self.frames < MIN_FRAMES:
            raise ValueError(
                f"--frames {self.frames} is too few for pre-training's batches (two readers x 64 "
                f"frames a step); give at least {MIN_FRAMES}"
            )


def main(cfg: QuickstartConfig) -> None:
    from mvp.cli import main as mvp

    out = os.path.abspath(cfg.out)
    mae, ppo = (os.path.join(out, d) for d in ("mae", "ppo"))
    # A quick start never writes over an earlier one's runs: refused before any stage starts.
    held = [os.path.join(os.path.basename(d), n) for d in (mae, ppo) for n in held_run_files(d)]
    if held:
        raise RunFolderError(
            f"{cfg.out} already holds a quick start ({', '.join(held)}); remove it "
            "or choose another --out"
        )
    timings: dict[str, float] = {}

    def step(name: str, argv: list[str]) -> None:
        print(f"\n== {name}: mvp {' '.join(argv)}", flush=True)
        start = time.perf_counter()
        mvp(argv)
        timings[name] = time.perf_counter() - start

    s = str(cfg.seed)
    bar = [] if cfg.progress else ["--no-progress"]
    figure = os.path.join(out, "reconstructions.png")
    if cfg.encoder:
        encoder = cfg.encoder  # released: nothing to pre-train here
    else:
        encoder = os.path.join(mae, "encoder.safetensors")
        _pretrain(cfg, step, out, mae, figure, s, bar)
    step(
        "ppo",
        [
            "train",
            "--task",
            cfg.task,
            "--obs",
            "pixels",
            "--image-size",
            str(cfg.image_size),
            "--encoder",
            encoder,
            "--num-envs",
            str(cfg.num_envs),
            "--iterations",
            str(cfg.iterations),
            "--run-dir",
            ppo,
            "--seed",
            s,
            # the batched renderer where it can draw the scene (the same frames, faster)
            "--renderer",
            "auto",
            *bar,
        ],
    )
    step(
        "eval",
        ["eval", "--run", ppo, "--episodes", str(cfg.eval_episodes), "--video-episodes", "2"],
    )
    curve = os.path.join(out, "success_curve.png")
    label = f"{cfg.encoder}, frozen" if cfg.encoder else "MAE (in-domain frames), frozen"
    plot_success([(label, ppo)], curve, title=f"{cfg.task} from pixels")
    with open(os.path.join(ppo, "eval.json")) as f:
        result = json.load(f)
    lo, hi = result["success_ci95"]
    if cfg.encoder:
        what = f"""the released encoder `{cfg.encoder}` (`mvp encoders list`, docs/encoders.md; not
pre-trained here: `mvp quickstart` without `--encoder` runs the whole chain), frozen, then PPO"""
        figures = ""
    else:
        what = f"""MAE pre-training of a small ViT (`cpu_tiny`: 64 px, patch 8,
width 128, depth 4) on {cfg.frames} **in-domain** wrist-camera frames rendered from the eight
PixMC tasks (`frames/manifest.json`; not the paper's real-world images), frozen, then PPO"""
        figures = """ MAE reconstructions of held-out frames (masked |
  reconstruction with the visible patches pasted in | original): `reconstructions.png`."""
    px = cfg.image_size
    report = f"""# Quick start report

CPU-scale rehearsal of MVP: {what} on
{cfg.task} from {px} x {px} wrist-camera pixels with {cfg.num_envs} envs for {cfg.iterations}
iterations ({result["env_steps"]:,} env steps). The paper trains for 4.1 M steps with a ViT-S
pre-trained on 700 k real-world images; this run shows the method end to end at CPU scale.

- Evaluation ({result["episodes"]} episodes, mean actions): success rate
  **{result["success_rate"]:.3f}** (95 % CI {lo:.3f}-{hi:.3f}), mean return
  {result["mean_return"]:.2f}.
- Success curve over training: `success_curve.png`. Video of evaluation episodes (wrist and
  third-person views): `ppo/eval.mp4`.{figures}
- Wall-clock per stage (s): {", ".join(f"{k} {v:.0f}" for k, v in timings.items())}.

![success](success_curve.png)
""" + ("" if cfg.encoder else "![reconstructions](reconstructions.png)\n")
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report)
    print(f"\nwrote {os.path.join(out, 'report.md')}")


def _pretrain(
    cfg: QuickstartConfig,
    step: Callable[[str, list[str]], None],
    out: str,
    mae: str,
    figure: str,
    s: str,
    bar: list[str],
) -> None:
    """The chain's first stages: in-domain frames, MAE pre-training, the reconstruction figure."""
    frames, heldout = os.path.join(out, "frames"), os.path.join(out, "heldout")
    step(
        "frames",
        ["data", "collect", "--out", frames, "--frames", str(cfg.frames), "--seed", s, *bar],
    )
    step(
        "pretrain",
        [
            "pretrain",
            "train",
            "--data",
            frames,
            "--model",
            "cpu_tiny",
            "--batch-size",
            "64",
            "--steps",
            str(cfg.pretrain_steps),
            # A run of minutes, not the paper's 1600 epochs: one warm-up epoch, not 40 (which
            # would outlast the run), and a larger base rate (docs/pretrain.md).
            "--warmup-epochs",
            "1",
            "--blr",
            "4e-3",
            "--run-dir",
            mae,
            "--seed",
            s,
            *bar,
        ],
    )
    held = ["--frames", "8", "--tasks", "FrankaReach", "KukaPick", "FrankaCabinet", "KukaMove"]
    step(
        "heldout",
        ["data", "collect", "--out", heldout, *held, "--seed", str(cfg.seed + 7919), *bar],
    )
    step("figure", ["pretrain", "visualize", "--run", mae, "--images", heldout, "--out", figure])
