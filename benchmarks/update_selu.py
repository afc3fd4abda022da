"""Time one PPO update (the paper's: 10 epochs x 4 minibatches of 2,048) with torch's SELU and
with mvp's, alternating in one process, on a synthetic 256-env x 32-step rollout of 40-d state.

Usage: python benchmarks/update_selu.py [--repeats 3] [--out docs/bench/bench_update_selu.json]
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn
from update_precision import synthetic_storage  # benchmarks/, this script's folder

from mvp.bench.common import machine, write_result
from mvp.rl.networks import SELU, ActorCritic, StateInput
from mvp.rl.ppo import PPO, PPOConfig


def build(activation: type[nn.Module]) -> PPO:
    torch.manual_seed(0)
    model = ActorCritic(StateInput(40), action_dim=9)
    for mlp in (model.actor, model.critic):
        for i, layer in enumerate(mlp):
            if isinstance(layer, SELU):
                mlp[i] = activation()
    return PPO(model, PPOConfig(), total_iterations=1000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default="out/bench_update_selu.json")
    args = parser.parse_args()
    storage = synthetic_storage()
    runs = {"torch nn.SELU": build(nn.SELU), "mvp SELU": build(SELU)}
    times: dict[str, list[float]] = {name: [] for name in runs}
    for ppo in runs.values():
        ppo.update(storage)  # warm-up
    for _ in range(args.repeats):
        for name, ppo in runs.items():
            start = time.perf_counter()
            ppo.update(storage)
            times[name].append(round(time.perf_counter() - start, 4))
    for name, ts in times.items():
        print(f"{name:14s} update: {', '.join(f'{t:.3f}' for t in ts)} s")
    write_result({"update_s": times, "machine": machine(), "repeats": args.repeats}, args.out)


if __name__ == "__main__":
    main()
