"""Run by torchrun from test_two_processes_resume_exactly (not collected by pytest): a 3-iteration
run, and the same run stopped after iteration 2 and resumed, in one process pair."""

from __future__ import annotations

import os
import sys

import torch

from mvp.rl.config import TrainConfig
from mvp.rl.ppo import PPOConfig
from mvp.rl.runner import Runner

out = sys.argv[1]
rank = int(os.environ["RANK"])


def config(name: str) -> TrainConfig:
    return TrainConfig(
        task="FrankaReach",
        num_envs=4,
        iterations=3,
        run_dir=os.path.join(out, name),
        progress=False,
        tensorboard=False,
        ppo=PPOConfig(num_steps=8, epochs=2, num_minibatches=2),
    )


full = Runner(config("full"))
full.train()
full.close()
part = Runner(config("part"))
part.train_iteration()
part.train_iteration()
part.save()  # every rank sends its own state
part.close()  # "killed" after iteration 2
resumed = Runner(TrainConfig(resume=os.path.join(out, "part"), progress=False))
resumed.train()
resumed.close()
if rank == 0:
    torch.save(
        {"full": full.model.state_dict(), "resumed": resumed.model.state_dict()},
        os.path.join(out, "params.pt"),
    )
