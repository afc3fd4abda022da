"""`mvp bench train`: env-steps/s of the whole PPO loop (rollout + update) next to the env alone."""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from mvp.envs import PixMCEnv
from mvp.rl.runner import Runner, TrainConfig


@dataclass
class TrainBenchConfig:
    """Benchmark PPO training throughput against env-only throughput, in one run."""

    task: str = "FrankaReach"
    """Task to train on."""
    num_envs: int = 256
    """Envs (the paper's 256)."""
    iterations: int = 5
    """Measured PPO iterations (after one warm-up iteration)."""
    out: str = "out/bench_train.json"
    """Where the JSON results are written."""


def run(cfg: TrainBenchConfig) -> dict:
    steps = 32
    with PixMCEnv(cfg.task, cfg.num_envs, obs=("state",)) as env:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (steps, cfg.num_envs, env.action_dim))
        env.step(actions[0])
        start = time.perf_counter()
        for i in range(cfg.iterations * steps):
            env.step(actions[i % steps])
        env_only = cfg.iterations * steps * cfg.num_envs / (time.perf_counter() - start)
    with tempfile.TemporaryDirectory() as tmp:
        runner = Runner(
            TrainConfig(
                task=cfg.task,
                num_envs=cfg.num_envs,
                iterations=10**6,
                run_dir=tmp,
                progress=False,
                tensorboard=False,
            )
        )
        try:
            runner.train_iteration()
            rows = [runner.train_iteration() for _ in range(cfg.iterations)]
        finally:
            runner.close()
    total = sum(r["iteration_time"] for r in rows)
    update = sum(r["update_time"] for r in rows)
    rollout = sum(r["rollout_time"] for r in rows)
    train_sps = cfg.iterations * steps * cfg.num_envs / total
    result = {
        "config": asdict(cfg),
        "machine": {
            "cpus": len(os.sched_getaffinity(0)),
            "platform": platform.platform(),
            "torch_threads": torch.get_num_threads(),
        },
        "env_only_steps_per_s": round(env_only, 1),
        "train_steps_per_s": round(train_sps, 1),
        "train_over_env_only": round(train_sps / env_only, 3),
        "update_share": round(update / total, 3),
        "rollout_share": round(rollout / total, 3),
        "update_s_per_iteration": round(update / cfg.iterations, 3),
        "rollout_s_per_iteration": round(rollout / cfg.iterations, 3),
    }
    for k, v in result.items():
        if k not in ("config", "machine"):
            print(f"{k:<28}{v}")
    os.makedirs(os.path.dirname(os.path.abspath(cfg.out)), exist_ok=True)
    with open(cfg.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {cfg.out}")
    return result
