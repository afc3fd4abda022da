"""Where a trained FrankaCabinet policy keeps its fingers: the finger points' mean offset from the
handle centre over the last 50 of 300 deterministic steps, per env (docs/results.md).

    python benchmarks/cabinet_finger_offsets.py RUN_DIR [--envs 16] [--seed 7]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mvp.envs import PixMCEnv
from mvp.rl.checkpoint import load_checkpoint
from mvp.rl.runner import CHECKPOINT, _config_from_dict, build_model, model_obs, obs_keys


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    ckpt = load_checkpoint(f"{args.run_dir}/{CHECKPOINT}", "ppo")
    cfg = _config_from_dict(ckpt["config"])
    if cfg.task != "FrankaCabinet":
        raise SystemExit(f"{args.run_dir} is a {cfg.task} run, not FrankaCabinet")
    env = PixMCEnv(cfg.task, args.envs, obs=obs_keys(cfg), seed=args.seed)
    model, encoder = build_model(cfg, env)
    model.load_state_dict(ckpt["model"])
    model.eval()
    obs = env.reset(seed=args.seed)
    offsets = []
    for _ in range(300):  # within the first episode (500 steps) of every env
        with torch.no_grad():
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=True)
        obs, _, _, _, _ = env.step(actions)
        r = env.readings
        h = r.extra["handle"]
        offsets.append(np.stack([r.points["lf"] - h, r.points["rf"] - h], 1))  # (N, 2, 3)
    opening = env.readings.extra["open"][:, 0]
    env.close()
    last = np.stack(offsets[-50:]).mean(0) * 100  # (N, 2, 3) in cm
    print("env | open (m) | left finger - handle (x, y, z cm) | right finger - handle (x, y, z cm)")
    for i in range(args.envs):
        lf, rf = (", ".join(f"{v:+.1f}" for v in last[i, k]) for k in (0, 1))
        print(f"{i:3d} | {opening[i]:.2f} | {lf} | {rf}")
    straddle = (np.sign(last[:, 0, 2]) != np.sign(last[:, 1, 2])).sum()
    print(f"fingers on opposite sides of the handle in height: {straddle} of {args.envs} envs")


if __name__ == "__main__":
    main()
