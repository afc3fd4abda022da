"""Can the wrist camera see the task? Per task, the share of frames in which the task's point of
interest (Reach: the goal; Cabinet: the handle; Pick: the object; Move: the object and the goal)
projects inside the wrist image, in front of the camera: at reset, and along episodes driven by
random actions (a smoothed random walk, as a policy early in training acts) and by the scripted
solver (as a policy that solves the task acts). A projection test, not a render: a point hidden
behind the hand or the arm still counts as in view.

    python diagnostics/camera_view.py [--tasks FrankaReach ...] [--envs 64] [--steps 200]
"""

from __future__ import annotations

import argparse

import numpy as np

from mvp.envs import TASKS, PixMCEnv
from mvp.envs.scripted import make_solver


def measure(task: str, envs: int, steps: int, seed: int) -> dict[str, dict[str, float]]:
    """Shares of frames in view: {"reset": {point: share}, "random": ..., "scripted": ...}."""
    out: dict[str, dict[str, float]] = {}
    with PixMCEnv(task, envs, obs=("state",), seed=seed) as env:
        env.reset(seed=seed)
        out["reset"] = {k: float(v.mean()) for k, v in env.points_in_view().items()}
        rng = np.random.default_rng(seed)
        for mode in ("random", "scripted"):
            env.reset(seed=seed + 1)
            solver = make_solver(env) if mode == "scripted" else None
            action = np.zeros((envs, env.action_dim))
            counts: dict[str, list[float]] = {}
            for _ in range(steps):
                if solver is None:
                    action = np.clip(0.9 * action + 0.3 * rng.standard_normal(action.shape), -1, 1)
                    env.step(action)
                else:
                    env.step(solver.act())
                for k, v in env.points_in_view().items():
                    counts.setdefault(k, []).append(float(v.mean()))
            out[mode] = {k: float(np.mean(v)) for k, v in counts.items()}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print("| task | point | at reset | random actions | scripted solver |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        shares = measure(task, args.envs, args.steps, args.seed)
        for k in shares["reset"]:
            print(
                f"| {task} | {k} | {shares['reset'][k]:.2f} | {shares['random'][k]:.2f} "
                f"| {shares['scripted'][k]:.2f} |"
            )


if __name__ == "__main__":
    main()
