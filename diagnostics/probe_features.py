"""How much of the task a frozen encoder's features hold: a linear probe on wrist-camera frames.

    python diagnostics/probe_features.py ENCODER.safetensors [--out docs/bench/probe_features.json]

For FrankaReach and KukaReach, collects 64 px wrist frames from seeded episodes driven by random
actions (so the arm pose and the goal both vary), with the goal's offset from the robot's reach
point (goal - p, 3-D: what a Reach policy must read from pixels). Each encoder's features (the
CLS token the policy sees) are fitted to that offset by ridge regression on the frames of 80 %
of the episodes; the R^2 on the held-out 20 % is printed per encoder: our MAE file, and the same
architecture with random weights (3 seeds). No training of the encoder, seconds of CPU.

`--readouts` instead compares what of the last block's tokens the probe reads (FrankaReach, the
file's weights and one random draw): the CLS token (what the policy sees), the mean patch token,
both, and the patch tokens averaged over a 4 x 4 grid (spatial layout kept):

    python diagnostics/probe_features.py vit_patch8.mae_pixmc_cpu_tiny --readouts
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from mvp.encoders import load_encoder
from mvp.envs import PixMCEnv


def collect(task: str, episodes: int, steps: int, num_envs: int = 64, seed: int = 0):
    """(uint8 frames (N, 3, 64, 64), goal - reach point (N, 3), episode id (N,))."""
    frames, targets, groups = [], [], []
    rng = np.random.default_rng(seed)
    with PixMCEnv(task, num_envs, obs=("pixels",), image_size=64, seed=seed) as env:
        point = env.robot.reach_point
        for k in range(episodes):
            obs = env.reset(seed=seed + k)
            for t in range(steps):
                if t % 4 == 0:  # a few frames per episode, along a random-action walk
                    frames.append(obs["pixels"].clone())
                    targets.append(env.task.goal - env.readings.points[point])
                    groups.append(k * num_envs + np.arange(num_envs))
                obs, *_ = env.step(rng.uniform(-1, 1, (num_envs, env.action_dim)))
    return torch.cat(frames), np.concatenate(targets), np.concatenate(groups)


def ridge_r2(x: np.ndarray, y: np.ndarray, groups: np.ndarray, seed: int = 0) -> float:
    """Test R^2 (mean over the 3 outputs) of ridge regression; lambda picked on a split.

    Split by episode (frames of one episode are alike), 20 % of the episodes held out."""
    rng = np.random.default_rng(seed)
    episodes = rng.permutation(np.unique(groups))
    held = np.isin(groups, episodes[: len(episodes) // 5])
    test, train = np.flatnonzero(held), rng.permutation(np.flatnonzero(~held))
    mu, sd = x[train].mean(0), x[train].std(0) + 1e-6
    x = (x - mu) / sd
    x = np.concatenate([x, np.ones((len(x), 1))], 1)
    fit, val = train[len(train) // 5 :], train[: len(train) // 5]

    def solve(rows: np.ndarray, lam: float) -> np.ndarray:
        a = x[rows]
        return np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ y[rows])

    def r2(w: np.ndarray, rows: np.ndarray) -> float:
        err = ((x[rows] @ w - y[rows]) ** 2).sum(0)
        tot = ((y[rows] - y[rows].mean(0)) ** 2).sum(0)
        return float(np.mean(1 - err / tot))

    lam = max((10.0**k for k in range(-2, 5)), key=lambda lam: r2(solve(fit, lam), val))
    return r2(solve(train, lam), test)


def readouts(encoder, frames: torch.Tensor) -> dict[str, np.ndarray]:
    """Features from the last block's tokens (before the final norm) under four readouts."""
    x = (frames.float() / 255.0 - encoder.mean) / encoder.std
    with torch.no_grad():
        tok = torch.cat([encoder.vit.forward_features(c) for c in x.split(512)])
    n, length, dim = tok.shape
    side = int(round((length - 1) ** 0.5))
    grid = tok[:, 1:].reshape(n, side, side, dim).permute(0, 3, 1, 2)
    out = {
        "cls": tok[:, 0],
        "mean": tok[:, 1:].mean(1),
        "cls+mean": torch.cat([tok[:, 0], tok[:, 1:].mean(1)], 1),
        "4x4 grid": torch.nn.functional.adaptive_avg_pool2d(grid, 4).flatten(1),
    }
    return {k: v.numpy().astype(np.float64) for k, v in out.items()}


def main_readouts(args: argparse.Namespace) -> None:
    frames, targets, groups = collect("FrankaReach", args.episodes, args.steps)
    results = {"frames": len(frames)}
    for name, kw in (("weights", {}), ("random_s0", {"random_weights": True, "seed": 0})):
        encoder = load_encoder(args.encoder, 64, dtype="fp32", **kw)
        feats = readouts(encoder, frames)
        results[name] = {k: round(ridge_r2(v, targets, groups), 3) for k, v in feats.items()}
        print(name, results[name], flush=True)
    with open(args.out, "w") as f:
        json.dump({"encoder": args.encoder, "task": "FrankaReach", "results": results}, f)
    print(f"wrote {args.out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("encoder")
    parser.add_argument("--out", default="out/probe_features.json")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--readouts", action="store_true", help="CLS, mean, both, a 4x4 grid")
    args = parser.parse_args()
    if args.readouts:
        main_readouts(args)
        return
    results = {}
    for task in ("FrankaReach", "KukaReach"):
        frames, targets, groups = collect(task, args.episodes, args.steps)
        row = {"frames": len(frames)}
        encoders = {"mae": load_encoder(args.encoder, 64, dtype="fp32")}
        for s in range(3):
            encoders[f"random_s{s}"] = load_encoder(
                args.encoder, 64, dtype="fp32", random_weights=True, seed=s
            )
        for name, encoder in encoders.items():
            row[name] = round(ridge_r2(encoder(frames).numpy(), targets, groups), 3)
        results[task] = row
        print(task, row, flush=True)
    with open(args.out, "w") as f:
        json.dump({"encoder": args.encoder, "episodes": args.episodes, "results": results}, f)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
