"""How a trained Cabinet policy holds the handle (docs/notes/oracle-v0.md): with deterministic
actions for 300 steps of the first episode, every 50 steps the drawer's opening and the distance
from the handle centre of the points the success condition reads (Franka: both finger points;
Kuka: index and thumb tips), and where those points sit relative to the handle over the last 50
steps (Franka: the pinch the `around` term asks for puts them on opposite sides in height); and
in how many envs the drawer reaches the success opening at all, and with the hand on the handle.
`--close-from T` (Franka) overrides the gripper action with "close" (-1) from step T on: whether
the policy's hold is one gripper action away from the success's grasp.

    python diagnostics/cabinet_hold.py RUN_DIR [--envs 16] [--seed 7] [--close-from T]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mvp.envs.tasks.cabinet import SUCCESS_OPEN
from mvp.rl.build import model_obs
from mvp.rl.evaluate import load_policy

STEPS = 300  # within every env's first episode (500 steps) unless it ends early


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--close-from", type=int, default=0, help="Franka: close from step T")
    args = parser.parse_args()
    ckpt, cfg, env, model, encoder = load_policy(args.run_dir, args.envs, args.seed)
    if not cfg.task.endswith("Cabinet"):
        env.close()
        raise SystemExit(f"{args.run_dir} is a {cfg.task} run, not a Cabinet task")
    points = ("lf", "rf") if cfg.task.startswith("Franka") else ("index", "thumb")
    if args.close_from and points != ("lf", "rf"):
        env.close()
        raise SystemExit("--close-from is for the Franka gripper; the Kuka hand has 16 actions")
    obs = env.reset(seed=args.seed)
    print(f"{cfg.task}, checkpoint at iteration {ckpt['iteration']}, {args.envs} envs")
    offsets = []
    opened = np.zeros(args.envs, bool)  # open >= SUCCESS_OPEN at some step (hand anywhere)
    succeeded = np.zeros(args.envs, bool)  # the task's success condition at some step
    for t in range(1, STEPS + 1):
        with torch.no_grad():
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=True)
        if args.close_from and t >= args.close_from and points == ("lf", "rf"):
            actions[:, -1] = -1.0  # the Franka gripper's action: +1 open, -1 close
        obs, _, terminated, _, _ = env.step(actions)
        if terminated.any():
            print(f"step {t}: envs {np.flatnonzero(terminated).tolist()} terminated (reset)")
        r = env.readings
        succeeded |= env.task.success(r)
        opened |= env.task.criteria(r)["opened"]
        h = r.extra["handle"]
        offsets.append(np.stack([r.points[p] - h for p in points], 1))  # (N, 2, 3)
        if t % 50 == 0:
            dist = np.linalg.norm(offsets[-1], axis=-1) * 100
            print(f"step {t}: open (cm) {np.round(r.extra['open'][:, 0] * 100).astype(int)}")
            for k, p in enumerate(points):
                print(f"  {p} - handle (cm) {np.round(dist[:, k]).astype(int)}")
    env.close()
    print(
        f"drawer open >= {SUCCESS_OPEN} m at some step: {opened.sum()} of {args.envs} envs; "
        f"with the hand on the handle as success requires: {succeeded.sum()} of {args.envs}"
    )
    last = np.stack(offsets[-50:]).mean(0) * 100  # (N, 2, 3) in cm
    print(f"mean over the last 50 steps: env | {points[0]} - handle | {points[1]} - handle")
    for i in range(args.envs):
        a, b = (", ".join(f"{v:+.1f}" for v in last[i, k]) for k in (0, 1))
        print(f"{i:3d} | {a} | {b}  (x, y, z cm)")
    if points == ("lf", "rf"):
        straddle = (np.sign(last[:, 0, 2]) != np.sign(last[:, 1, 2])).sum()
        print(f"finger points on opposite sides of the handle in height: {straddle} of {args.envs}")


if __name__ == "__main__":
    main()
