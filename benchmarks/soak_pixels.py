"""Soak: train PPO from 64 px pixels for a fixed time and report whether the process survived
(the renderer's crash of docs/notes/render-crash.md killed runs after minutes to hours).

    python benchmarks/soak_pixels.py --hours 2 --out runs/soak
    python benchmarks/soak_pixels.py --iterations 500 --out runs/soak   # a real schedule

Runs `mvp train --obs pixels` (FrankaReach, 256 envs, the in-domain `cpu_tiny` MAE by default)
in a child process. Without `--iterations` the child gets an iteration count it will not reach
and is stopped with SIGTERM once `--hours` have passed (2 by default); with `--iterations N`
it trains a real N-iteration schedule (so the soak is also a training run whose checkpoint
`mvp eval` can score) and the soak waits for it to finish, or stops it at `--hours` if given.
Prints one JSON line: how the child ended (a crash signal, "stopped at the time limit" or
"finished"), the seconds it ran, the iterations it logged, the run folder and the render
workers it used (`MVP_RENDER_WORKERS`, processes by default). Exit status 1 if the child
crashed or failed. It measures robustness, not speed.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, default=None, help="2 without --iterations")
    p.add_argument("--task", default="FrankaReach")
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--encoder", default="vit_patch8.mae_pixmc_cpu_tiny")
    p.add_argument("--iterations", type=int, default=0, help="0: train until --hours")
    p.add_argument("--learning-rate", type=float, default=0.0, help="0: the task preset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/soak", help="folder for the run (made fresh)")
    args = p.parse_args()
    if args.hours is None and not args.iterations:
        args.hours = 2.0

    run_dir = os.path.join(args.out, f"{args.task}-pixels-{int(time.time())}")
    cmd = [
        sys.executable, "-m", "mvp.cli", "train", "--task", args.task, "--obs", "pixels",
        "--image-size", str(args.image_size), "--encoder", args.encoder,
        "--num-envs", str(args.num_envs), "--iterations", str(args.iterations or 1000000),
        "--learning-rate", str(args.learning_rate), "--seed", str(args.seed), "--no-progress",
        "--run-dir", run_dir,
    ]  # fmt: skip
    os.makedirs(args.out, exist_ok=True)
    log = os.path.join(args.out, os.path.basename(run_dir) + ".log")
    start = time.monotonic()
    with open(log, "w") as out:
        child = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        try:
            code = child.wait(timeout=None if args.hours is None else args.hours * 3600)
            stopped = False
        except subprocess.TimeoutExpired:
            child.send_signal(signal.SIGTERM)
            code = child.wait()
            stopped = True
    seconds = time.monotonic() - start
    metrics = os.path.join(run_dir, "metrics.jsonl")
    iterations = 0
    if os.path.isfile(metrics):
        with open(metrics) as f:
            iterations = sum(1 for _ in f)
    if stopped:
        ended = "stopped at the time limit"
    elif code == 0 and args.iterations:
        ended = "finished"
    elif code < 0:
        ended = f"killed by {signal.Signals(-code).name}"
    else:
        ended = f"exited with status {code} before the time limit"
    result = {
        "ended": ended,
        "seconds": round(seconds, 1),
        "iterations": iterations,
        "run_dir": run_dir,
        "task": args.task,
        "num_envs": args.num_envs,
        "image_size": args.image_size,
        "encoder": args.encoder,
        "render_workers": os.environ.get("MVP_RENDER_WORKERS", "processes"),
        "log": log,
    }
    print(json.dumps(result), flush=True)
    return 0 if stopped or ended == "finished" else 1


if __name__ == "__main__":
    sys.exit(main())
