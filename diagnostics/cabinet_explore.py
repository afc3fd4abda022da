"""Does the arm-target bound change what an untrained policy explores on Cabinet? Random actions
(each dimension N(0, 1), clipped to [-1, 1]: the start of PPO, whose initial action std is 1)
for one 500-step episode in 128 envs, under v0 (no bound) and v1: how near the hand's points
come to the handle, in how many envs the drawer moves, how far the hand travels
(docs/notes/oracle-v1.md).

    python diagnostics/cabinet_explore.py [--envs 128] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np

from mvp.envs import PixMCEnv, make_task

POINTS = {"Franka": ("lf", "rf"), "Kuka": ("index", "thumb")}


def explore(task: str, version: int, envs: int, seed: int) -> dict[str, float]:
    points = POINTS["Franka" if task.startswith("Franka") else "Kuka"]
    rng = np.random.default_rng(seed)
    with PixMCEnv(make_task(task, version), envs, obs=("state",), seed=seed) as env:
        env.reset(seed=seed)
        nearest = np.full(envs, np.inf)
        opened = np.zeros(envs)
        start = travel = None
        for _ in range(env.episode_length):
            a = np.clip(rng.normal(0, 1, (envs, env.action_dim)), -1, 1).astype(np.float32)
            env.step(a)
            r = env.readings
            h = r.extra["handle"]
            pts = np.stack([r.points[p] for p in points])  # (2, N, 3)
            nearest = np.minimum(nearest, np.linalg.norm(pts - h, axis=-1).mean(0))
            opened = np.maximum(opened, r.extra["open"][:, 0])
            centre = pts.mean(0)
            start = centre.copy() if start is None else start
            moved = np.linalg.norm(centre - start, axis=-1)
            travel = moved if travel is None else np.maximum(travel, moved)
    return {
        "nearest_cm_median": float(np.median(nearest) * 100),
        "within_5cm": float(np.mean(nearest < 0.05)),
        "drawer_moved": float(np.mean(opened > 0.01)),
        "travel_cm_median": float(np.median(travel) * 100),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(
        "| task | hand points' nearest to the handle, median (cm) | envs within 5 cm | "
        "envs whose drawer moved > 1 cm | hand's farthest travel, median (cm) |"
    )
    print("|---|---|---|---|---|")
    for task in ("FrankaCabinet", "KukaCabinet"):
        for version in (0, 1):
            m = explore(task, version, args.envs, args.seed)
            print(
                f"| {task}-v{version} | {m['nearest_cm_median']:.1f} | {m['within_5cm']:.2f} | "
                f"{m['drawer_moved']:.2f} | {m['travel_cm_median']:.1f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
