"""Env steps per second with 64 px pixels under Mesa's LP_NUM_THREADS=0 (each frame rasterised
on its render worker's thread) and 1 (one llvmpipe rasterizer thread shared by every context),
alternating, each in a fresh process (Mesa reads the variable when the first context is made).
Also lists the process's threads, which shows the shared "llvmpipe-0" thread.

    python benchmarks/render_threads.py [--repeats 2] [--envs 64] [--steps 100]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = """
import json, os, time, numpy as np
from mvp.envs import PixMCEnv
envs, steps = {envs}, {steps}
with PixMCEnv("FrankaReach", envs, obs=("pixels",), image_size=64) as env:
    env.reset(seed=0)
    a = np.zeros((envs, env.action_dim))
    for _ in range(20):
        env.step(a)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    rate = envs * steps / (time.perf_counter() - t)
    tasks = os.listdir("/proc/self/task")
    names = [open(f"/proc/self/task/{{t}}/comm").read().strip() for t in tasks]
print(json.dumps({{"rate": rate, "threads": sorted(names)}}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=100)
    args = ap.parse_args()
    code = CHILD.format(envs=args.envs, steps=args.steps)
    for _ in range(args.repeats):
        for n in ("0", "1"):
            env = {**os.environ, "LP_NUM_THREADS": n}
            out = subprocess.run(
                [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
            ).stdout
            result = json.loads(out.strip().splitlines()[-1])
            print(
                f"LP_NUM_THREADS={n}: {result['rate']:.0f} env-steps/s, threads {result['threads']}"
            )


if __name__ == "__main__":
    main()
