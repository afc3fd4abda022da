"""State-only env stepping speed, the env alone: FrankaReach, 256 envs, 300 steps of one fixed
random action after 20 warm-up steps. `python benchmarks/env_state_step.py LABEL` prints
env-steps/s; run it from two checkouts in turns (PYTHONPATH=<checkout>/src) to compare them."""

import sys
import time

import numpy as np
import torch

from mvp.envs import PixMCEnv, make_task

env = PixMCEnv(make_task("FrankaReach"), 256, obs=("state",), seed=0)
env.reset(seed=0)
action = torch.as_tensor(
    np.random.default_rng(0).uniform(-1, 1, (256, env.action_dim)).astype(np.float32)
)
for _ in range(20):
    env.step(action)
steps = 300
start = time.perf_counter()
for _ in range(steps):
    env.step(action)
seconds = time.perf_counter() - start
print(f"{sys.argv[1] if len(sys.argv) > 1 else ''} {256 * steps / seconds:.0f} env-steps/s")
env.close()
