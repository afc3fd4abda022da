"""Run by torchrun from test_two_processes_keep_identical_parameters (not collected by pytest)."""

from __future__ import annotations

import json
import os
import sys

import torch

from mvp.rl.config import TrainConfig
from mvp.rl.ppo import PPOConfig
from mvp.rl.runner import Runner
from mvp.runs.distributed import all_mean_dict

out = sys.argv[1]
rank = int(os.environ["RANK"])
cfg = TrainConfig(
    task="FrankaReach",
    num_envs=4,
    iterations=3,
    run_dir=os.path.join(out, "run"),
    progress=False,
    tensorboard=False,
    ppo=PPOConfig(
        num_steps=8, epochs=2, num_minibatches=2, normalize_obs=True, normalize_value=True
    ),
)
runner = Runner(cfg)
torch.save(torch.get_rng_state(), os.path.join(out, f"rng_{rank}.pt"))  # its exploration noise
torch.save(
    {k: v.clone() for k, v in runner.model.state_dict().items()},
    os.path.join(out, f"initial_{rank}.pt"),
)
summary = runner.train()
torch.save(runner.model.state_dict(), os.path.join(out, f"params_{rank}.pt"))
means = all_mean_dict({"a": float(rank), "b": 2.0 * rank + 1}, torch.device("cpu"))
if rank == 0:
    with open(os.path.join(out, "ranks.json"), "w") as f:
        json.dump({**summary, "means": means}, f)
runner.close()
