"""`mvp bench train`: env-steps/s of the whole PPO loop (rollout + update), in one run next to
the parts it is made of: the env alone and, for pixels, the frozen encoder alone.

With `--obs pixels` the loop is also the memory benchmark: the peak resident memory of the
process (and of the GPU, where there is one) is recorded, so that `--num-envs` can be raised until
it no longer fits.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import torch

from mvp.bench.common import machine, peak_rss_mib, sync, write_result
from mvp.encoders.settings import EncoderSettings, encoder_settings
from mvp.envs import PixMCEnv
from mvp.envs.core import IMAGE_SIZE
from mvp.rl.config import TrainConfig, obs_keys
from mvp.rl.ppo import PPOConfig
from mvp.rl.runner import Runner
from mvp.runs.checks import check_numbers


@dataclass
class TrainBenchConfig(EncoderSettings):
    """Benchmark PPO training throughput against its parts, in one run. The frozen encoder's
    flags are `mvp train`'s (mvp.encoders.settings.EncoderSettings)."""

    task: str = "FrankaReach"
    """Task to train on."""
    obs: Literal["state", "pixels"] = "state"
    """Oracle `state`, or `pixels` through the frozen `--encoder`."""
    num_envs: int = 256
    """Envs (the paper's 256)."""
    iterations: int = 5
    """Measured PPO iterations (after one warm-up iteration)."""
    steps_per_iteration: int = 32
    """Rollout length per iteration (the paper's 32); fewer keeps a 224 px ViT-S run short."""
    encoder: str = "vit_tiny_patch16.random"
    """Frozen encoder for pixels (a registered name or a checkpoint file)."""
    image_size: int = IMAGE_SIZE
    """Wrist-camera (and encoder input) side for pixels."""
    unfreeze: bool = False
    """Train the encoder end to end (pixels only): the update runs the ViT forward and backward."""
    rollout_threads: int = 1
    """torch threads of the policy in the rollout (0: torch's default); see `mvp train --help`."""
    device: str = "cpu"
    """Torch device of the networks and the encoder."""
    renderer: Literal["mujoco", "batch", "auto"] = "mujoco"
    """How the wrist frames are drawn (`mvp train --renderer`)."""
    out: str = "out/bench_train.json"
    """Where the JSON results are written."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_numbers(
            self,
            positive=("num_envs", "iterations", "steps_per_iteration", "image_size"),
            non_negative=("rollout_threads",),
        )


def _train_config(cfg: TrainBenchConfig, run_dir: str) -> TrainConfig:
    return TrainConfig(
        task=cfg.task,
        obs=cfg.obs,
        num_envs=cfg.num_envs,
        iterations=10**6,
        run_dir=run_dir,
        progress=False,
        tensorboard=False,
        image_size=cfg.image_size,
        **encoder_settings(cfg, pixels=cfg.obs == "pixels"),
        unfreeze=cfg.unfreeze,
        device=cfg.device,
        rollout_threads=cfg.rollout_threads,
        renderer=cfg.renderer,
        ppo=PPOConfig(num_steps=cfg.steps_per_iteration),
    )


def _env_only(cfg: TrainBenchConfig, train_cfg: TrainConfig) -> float:
    steps = cfg.iterations * cfg.steps_per_iteration
    with PixMCEnv(
        cfg.task,
        cfg.num_envs,
        obs=obs_keys(train_cfg),
        image_size=cfg.image_size,
        renderer=cfg.renderer,
    ) as env:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (16, cfg.num_envs, env.action_dim))
        env.step(actions[0])
        start = time.perf_counter()
        for i in range(steps):
            env.step(actions[i % 16])
        return steps * cfg.num_envs / (time.perf_counter() - start)


def _encoder_only(runner: Runner, cfg: TrainBenchConfig) -> float:
    """Images/s of the run's own encoder on batches of num_envs frames (as in the rollout)."""
    encoder = runner.encoder
    images = runner.obs["pixels"]
    batches = max(2, cfg.iterations * cfg.steps_per_iteration // 4)
    with torch.no_grad():
        encoder(images)
        sync(runner.device)
        start = time.perf_counter()
        for _ in range(batches):
            encoder(images)
        sync(runner.device)
    return batches * images.shape[0] / (time.perf_counter() - start)


def run(cfg: TrainBenchConfig) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        train_cfg = _train_config(cfg, tmp)
        env_only = _env_only(cfg, train_cfg)
        runner = Runner(train_cfg)
        try:
            encoder_only = _encoder_only(runner, cfg) if cfg.obs == "pixels" else None
            if runner.device.type == "cuda":
                torch.cuda.reset_peak_memory_stats(runner.device)
            runner.train_iteration()
            rows = [runner.train_iteration() for _ in range(cfg.iterations)]
            gpu_peak = (
                torch.cuda.max_memory_allocated(runner.device) / 2**20
                if runner.device.type == "cuda"
                else None
            )
        finally:
            runner.close()
    total = sum(r["iteration_time"] for r in rows)
    update = sum(r["update_time"] for r in rows)
    rollout = sum(r["rollout_time"] for r in rows)
    train_sps = cfg.iterations * cfg.steps_per_iteration * cfg.num_envs / total
    result: dict = {
        "config": asdict(cfg),
        "machine": machine(
            device=torch.cuda.get_device_name(cfg.device)
            if cfg.device.startswith("cuda")
            else "cpu"
        ),
        "env_only_steps_per_s": round(env_only, 1),
        "train_steps_per_s": round(train_sps, 1),
        "train_over_env_only": round(train_sps / env_only, 3),
    }
    if encoder_only is not None:
        # Env and encoder run one after the other on the same cores: this is the loop's bound.
        sequential = 1 / (1 / env_only + 1 / encoder_only)
        result |= {
            "encoder_only_images_per_s": round(encoder_only, 1),
            "train_over_encoder_only": round(train_sps / encoder_only, 3),
            "env_then_encoder_steps_per_s": round(sequential, 1),
            "train_over_env_then_encoder": round(train_sps / sequential, 3),
        }
    # The iteration by part (the runner's own timers, means over the measured iterations):
    # render, encode, physics and the update are the work; the rest is overhead.
    keys = sorted({k for r in rows for k in r if k.startswith("time/")})
    by_part = {k[5:]: sum(r.get(k, 0.0) for r in rows) / cfg.iterations for k in keys}
    by_part["update"] = update / cfg.iterations
    per_iteration = total / cfg.iterations
    result |= {
        "seconds_per_iteration": round(per_iteration, 3),
        "by_part_s": {k: round(v, 4) for k, v in by_part.items()},
        "by_part_share": {k: round(v / per_iteration, 4) for k, v in by_part.items()},
    }
    result |= {
        "update_share": round(update / total, 3),
        "rollout_share": round(rollout / total, 3),
        "update_s_per_iteration": round(update / cfg.iterations, 3),
        "rollout_s_per_iteration": round(rollout / cfg.iterations, 3),
        "peak_rss_mib": round(peak_rss_mib(), 1),
        "peak_gpu_mib": None if gpu_peak is None else round(gpu_peak, 1),
    }
    for k, v in result.items():
        if k not in ("config", "machine", "by_part_s", "by_part_share"):
            print(f"{k:<30}{v}")
    print("per iteration, by part:")
    for k, v in by_part.items():
        print(f"  {k:<26}{v:8.3f} s  {v / per_iteration:6.1%}")
    write_result(result, cfg.out)
    return result
