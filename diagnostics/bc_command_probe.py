"""Does the servo-command state lift the behaviour-cloning ceiling? (docs/notes/bc-ranking.md)

The scripted solvers act on the arm's servo targets, which the oracle state leaves out, so their
actions are not a function of the observation. This probe collects solver episodes with the
oracle state and the command state (each action joint's target minus its measured position, in
action units: what a controller that keeps its own commands knows), trains the BC head on the
state alone and on state + command, and evaluates both closed loop.

    python diagnostics/bc_command_probe.py FrankaPick --demos 100 --episodes 64
    python diagnostics/bc_command_probe.py FrankaPick --modes state --chunk 8
    python diagnostics/bc_command_probe.py FrankaPick --modes state --expert RUN_DIR

`--expert RUN_DIR` takes the demonstrations from a trained oracle-state PPO run's mean action
instead of the solver: a demonstrator whose actions are a function of the state by construction.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from mvp.envs import PixMCEnv
from mvp.envs.scripted import make_solver


def command_state(env: PixMCEnv) -> np.ndarray:
    return ((env.targets - env.target_q) / env.target_step).astype(np.float32)


def collect(
    task: str, episodes: int, seed: int, noise: float, expert: str | None = None
) -> list[dict[str, np.ndarray]]:
    """Successful solver episodes (or the `expert` run's); `noise` (action units) perturbs the
    executed actions (DART) while the label stays the demonstrator's."""
    from mvp.envs import VERSION
    from mvp.imitation.demos import Expert

    demonstrator = Expert(expert, task, VERSION, ()) if expert else None  # checks the run
    out, shard = [], 0
    rng = np.random.default_rng(seed)
    while len(out) < episodes:
        if shard * 16 >= 4 * episodes + 64:
            raise RuntimeError(
                f"{len(out)} successful episodes in {shard * 16}: the solver fails under noise "
                f"{noise}; lower --noise"
            )
        with PixMCEnv(task, 16, obs=("state",), seed=seed + shard) as env:
            policy = demonstrator.actor(env) if demonstrator else None
            solver = None if demonstrator else make_solver(env)
            obs = env.reset(seed=seed + shard)
            logs = [{"state": [], "command": [], "actions": []} for _ in range(16)]
            finished = [False] * 16
            while not all(finished):
                label = (policy(obs) if policy else solver.act()).astype(np.float32)
                state, cmd = obs["state"].numpy(), command_state(env)
                act = label
                if noise:
                    act = np.clip(label + rng.normal(0, noise, label.shape), -1, 1)
                obs, _, _, _, info = env.step(act.astype(np.float32))
                done = info["done"].numpy()
                for i in range(16):
                    if finished[i]:
                        continue
                    logs[i]["state"].append(state[i])
                    logs[i]["command"].append(cmd[i])
                    logs[i]["actions"].append(label[i])
                    if done[i]:
                        finished[i] = True
                        if bool(info["success"][i]):
                            out.append({k: np.stack(v) for k, v in logs[i].items()})
        shard += 1
        print(f"  {len(out)} successful of {shard * 16} episodes", flush=True)
    return out[:episodes]


class Head(nn.Module):
    def __init__(self, x: torch.Tensor, action_dim: int):
        super().__init__()
        self.register_buffer("mean", x.mean(0))
        self.register_buffer("std", x.std(0).clamp_min(1e-3))
        sizes = [x.shape[1], 256, 128, 64]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(a, b), nn.ELU()]
        self.net = nn.Sequential(*layers, nn.Linear(64, action_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.mean) / self.std)


MODES = {
    "state": (False, False),
    "state + command": (True, False),
    "state, target labels": (False, True),
    "state + command, target labels": (True, True),
}
"""name: (the command state among the inputs, labels as targets: the action plus the command,
i.e. each servo target's new lead over its joint, turned back into an action at run time)."""


def inputs(ep: dict[str, np.ndarray], with_command: bool) -> np.ndarray:
    return np.concatenate([ep["state"], ep["command"]], -1) if with_command else ep["state"]


def labels(ep: dict[str, np.ndarray], absolute: bool) -> np.ndarray:
    return ep["actions"] + ep["command"] if absolute else ep["actions"]


def chunked(y: np.ndarray, chunk: int) -> np.ndarray:
    """(T, chunk * A): each step's label and the next chunk - 1 (the last one repeated)."""
    idx = np.minimum(np.arange(len(y))[:, None] + np.arange(chunk), len(y) - 1)
    return y[idx].reshape(len(y), -1)


def fit(
    demos: list[dict[str, np.ndarray]], mode: str, steps: int, seed: int, chunk: int = 1
) -> Head:
    with_command, absolute = MODES[mode]
    if absolute and chunk > 1:
        raise ValueError("--chunk is for action labels")
    torch.manual_seed(seed)
    x = torch.from_numpy(np.concatenate([inputs(e, with_command) for e in demos]))
    y = torch.from_numpy(np.concatenate([chunked(labels(e, absolute), chunk) for e in demos]))
    head = Head(x, y.shape[1])
    opt = torch.optim.AdamW(head.parameters(), 1e-3, weight_decay=0.0)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        idx = torch.randint(0, len(x), (256,))
        loss = (head(x[idx]) - y[idx]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return head


def evaluate(task: str, head: Head, mode: str, episodes: int, chunk: int = 1) -> float:
    """Closed-loop success; with chunks each env acts out its chunk of `chunk` actions, then
    plans again (and at each episode's start)."""
    with_command, absolute = MODES[mode]
    n = min(episodes, 32)
    results: list[bool] = []
    with PixMCEnv(task, n, obs=("state",), seed=12345) as env:
        obs = env.reset(seed=12345)
        counted = np.zeros(n, dtype=np.int64)
        per_env = -(-episodes // n)
        plan = np.zeros((n, chunk, env.action_dim), dtype=np.float32)
        age = np.full(n, chunk)
        while len(results) < episodes:
            x, cmd = obs["state"].numpy(), command_state(env)
            if with_command:
                x = np.concatenate([x, cmd], -1)
            with torch.no_grad():
                y = head(torch.from_numpy(x)).numpy()
            if chunk == 1:
                a = np.clip(y - cmd if absolute else y, -1, 1).astype(np.float32)
            else:
                replan = (age >= chunk) | (env.episode_step == 0)
                plan[replan] = y[replan].reshape(-1, chunk, env.action_dim)
                age[replan] = 0
                a = np.clip(plan[np.arange(n), age], -1, 1).astype(np.float32)
                age += 1
            obs, _, _, _, info = env.step(a)
            for i in np.flatnonzero(info["done"].numpy()):
                if counted[i] < per_env and len(results) < episodes:
                    counted[i] += 1
                    results.append(bool(info["success"][i]))
    return float(np.mean(results))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("task")
    p.add_argument("--demos", type=int, default=100)
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--noise", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--modes", nargs="*", choices=list(MODES))
    p.add_argument("--chunk", type=int, default=1, help="actions per prediction (action chunks)")
    p.add_argument("--expert", help="a state PPO run folder to demonstrate instead of the solver")
    args = p.parse_args()
    torch.set_num_threads(1)
    t = time.perf_counter()
    demos = collect(args.task, args.demos, args.seed, args.noise, args.expert)
    who = f"expert {args.expert}" if args.expert else "solver"
    print(
        f"{args.task}: {len(demos)} demos from the {who} (noise {args.noise}), "
        f"{time.perf_counter() - t:.0f} s"
    )
    for mode in args.modes or MODES:
        head = fit(demos, mode, args.steps, args.seed, args.chunk)
        rate = evaluate(args.task, head, mode, args.episodes, args.chunk)
        row = f"{args.task} | {mode} | {args.demos} | {args.noise} | {args.chunk} | {rate:.3f}"
        print(f"| {row} |", flush=True)


if __name__ == "__main__":
    main()
