"""Time one PPO update (the paper's: 10 epochs x 4 minibatches of 2,048) in float32, under bf16
autocast, and with the minibatch loss through torch.compile, alternating in one process, on a
synthetic 256-env x 32-step rollout of 40-d state. Also reports how far bf16 moves the PPO ratio
of the rollout's own policy from 1 (in float32 it is exactly 1 at the first minibatch).

Usage: python benchmarks/update_precision.py [--repeats 3] [--no-compile] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import contextlib
import time

import torch

from mvp.bench.common import machine, write_result
from mvp.rl.networks import ActorCritic, StateInput
from mvp.rl.ppo import PPO, PPOConfig
from mvp.rl.storage import RolloutStorage


def synthetic_storage() -> RolloutStorage:
    storage = RolloutStorage(32, 256, {"state": (40,)}, 9, torch.device("cpu"))
    for buf in (storage.obs["state"], storage.actions, storage.log_probs, storage.values):
        buf.normal_()
    storage.advantages.normal_()
    storage.returns.normal_()
    return storage


def build(compiled: bool) -> PPO:
    torch.manual_seed(0)
    ppo = PPO(ActorCritic(StateInput(40), action_dim=9), PPOConfig(), total_iterations=1000)
    if compiled:
        ppo.minibatch_loss = torch.compile(ppo.minibatch_loss)
    return ppo


def ratio_error(storage: RolloutStorage, std: float) -> float:
    """max |exp(logp_bf16 - logp_fp32) - 1| over the rollout, for a policy of action std `std`."""
    torch.manual_seed(1)
    model = ActorCritic(StateInput(40), action_dim=9)
    with torch.no_grad():
        model.log_std.fill_(float(torch.tensor(std).log()))
        obs = {"state": storage.obs["state"].reshape(-1, 40)}
        mean = model.actor(obs["state"])
        actions = mean + std * torch.randn_like(mean)
        logp32, _, _ = model.evaluate(obs, actions)
        with torch.autocast("cpu", torch.bfloat16):
            logp16, _, _ = model.evaluate(obs, actions)
    return float((logp16.float() - logp32).exp().sub(1).abs().max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile rows")
    parser.add_argument("--out", default="out/bench_update_precision.json")
    args = parser.parse_args()
    storage = synthetic_storage()
    variants: dict[str, tuple[PPO, bool]] = {
        "float32": (build(False), False),
        "bf16 autocast": (build(False), True),
    }
    if not args.no_compile:
        variants["float32, compiled"] = (build(True), False)
        variants["bf16 autocast, compiled"] = (build(True), True)
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.repeats + 1):  # the first round warms up (and compiles)
        for name, (ppo, bf16) in variants.items():
            amp = torch.autocast("cpu", torch.bfloat16) if bf16 else contextlib.nullcontext()
            start = time.perf_counter()
            with amp:
                ppo.update(storage)
            times[name].append(round(time.perf_counter() - start, 4))
    times = {name: ts[1:] for name, ts in times.items()}
    for name, ts in times.items():
        print(f"{name:24s} update: {', '.join(f'{t:.3f}' for t in ts)} s")
    errors = {f"std {s}": ratio_error(storage, s) for s in (1.0, 0.3, 0.1)}
    for name, e in errors.items():
        print(f"bf16 ratio error, {name}: max |r - 1| = {e:.3f}")
    write_result(
        {
            "update_s": times,
            "bf16_ratio_error": errors,
            "machine": machine(),
            "repeats": args.repeats,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
