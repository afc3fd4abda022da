"""Stress the headless renderer the way training uses it, one scenario per child process, and
report how each child ended (a crash in the GL stack kills the process, so each runs alone).

Scenarios (each for `--seconds`, PixMCEnv FrankaReach, `--envs` envs at `--size` px, random
actions, the env's render workers: processes by default, `MVP_RENDER_WORKERS=threads` for the
in-process renderers, which race on llvmpipe without their GL lock, `MVP_GL_LOCK=0`):
  plain      stepping with pixels, nothing else
  churn      plus a thread that creates, renders with and closes its own renderers meanwhile
  fork       plus a fork() every 0.2 s whose child exits at once (data-loader workers, ffmpeg)
  new-envs   envs made and closed one after another: the workers' first contexts, concurrently
  finalizer  plus renderers dropped without close() from another thread (freed by the GC)
  torch      plus a frozen ViT's forward and an MLP update between steps, on torch's threads
             (what pixel PPO does), after a data loader with forked workers ran (as MAE
             pre-training runs before PPO in `mvp quickstart`)
  demos      `mvp demos collect` of FrankaCabinet's scripted solver, 32 episodes at a time into
             fresh folders (an env made and closed per 16-episode shard): the step that crashed
             on 2026-12-17 23:50 (docs/notes/render-crash.md)

    python benchmarks/render_stress.py [--scenarios plain churn ...] [--seconds 60]

Prints one line per scenario: its exit (0, or the signal that killed it) and the frames
rendered; a child that crashes prints each Python thread's stack (faulthandler), shown below
its line. It measures robustness, not speed: the frame counts depend on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

SCENARIOS = ("plain", "churn", "fork", "new-envs", "finalizer", "torch", "demos")


def child(scenario: str, seconds: float, envs: int, size: int) -> None:
    import faulthandler
    import gc

    import numpy as np

    from mvp.envs import PixMCEnv
    from mvp.envs.render import make_renderer

    faulthandler.enable(all_threads=True)
    stop = time.monotonic() + seconds
    frames = 0
    if scenario == "demos":
        import tempfile

        from mvp.envs import make_task
        from mvp.imitation.demos import collect

        steps = make_task("FrankaCabinet").episode_length
        with tempfile.TemporaryDirectory() as tmp:
            k = 0
            while time.monotonic() < stop:
                out = os.path.join(tmp, str(k))
                done = collect("FrankaCabinet", 32, out, image_size=size, seed=k, progress=False)
                frames += done["collected"] * steps
                k += 1
        print(json.dumps({"frames": frames}))
        return
    if scenario == "new-envs":
        while time.monotonic() < stop:
            with PixMCEnv("FrankaReach", envs, obs=("pixels",), image_size=size) as env:
                env.reset(seed=frames)
                for _ in range(3):
                    env.step(np.zeros((envs, env.action_dim)))
                frames += 4 * envs
        print(json.dumps({"frames": frames}))
        return
    work = None
    if scenario == "torch":
        work = _torch_work(size)
    env = PixMCEnv("FrankaReach", envs, obs=("pixels",), image_size=size)
    done = threading.Event()

    def churn() -> None:
        while not done.is_set():
            r = make_renderer(env.model, size, size)
            r.update_scene(env.datas[0], camera="wrist")
            r.render()
            if scenario == "churn":
                r.close()
            else:  # finalizer: dropped, the GC frees it from whichever thread collects
                del r
                gc.collect()

    extra = None
    if scenario in ("churn", "finalizer"):
        extra = threading.Thread(target=churn, daemon=True)
        extra.start()
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    last_fork = time.monotonic()
    action = np.zeros((envs, env.action_dim))
    while time.monotonic() < stop:
        action = np.clip(0.9 * action + 0.3 * rng.standard_normal(action.shape), -1, 1)
        obs = env.step(action)[0]
        frames += envs
        if work is not None:
            work(obs["pixels"])
        if scenario == "fork" and time.monotonic() - last_fork > 0.2:
            pid = os.fork()
            if pid == 0:
                os._exit(0)
            os.waitpid(pid, 0)
            last_fork = time.monotonic()
    done.set()
    if extra is not None:
        extra.join()
    env.close()
    print(json.dumps({"frames": frames}))


def _torch_work(size: int):
    """A data loader with 2 forked workers run to the end, then a step function: a small ViT's
    forward on the frames and an MLP's backward and Adam step, as a pixel-PPO iteration does."""
    import timm
    import torch
    from torch.utils.data import DataLoader, TensorDataset

    data = TensorDataset(torch.randn(256, 3, size, size))
    for _ in DataLoader(data, batch_size=32, num_workers=2):
        pass
    vit = timm.create_model(
        "vit_tiny_patch16_224", img_size=size, patch_size=8, num_classes=0, pretrained=False
    ).eval()
    mlp = torch.nn.Sequential(torch.nn.Linear(192, 256), torch.nn.SELU(), torch.nn.Linear(256, 8))
    opt = torch.optim.Adam(mlp.parameters())

    def step(pixels):
        with torch.no_grad():
            feats = vit(pixels.float() / 255.0)
        loss = mlp(feats).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--child", choices=SCENARIOS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.seconds, args.envs, args.size)
        return
    for scenario in args.scenarios:
        cmd = [sys.executable, __file__, "--child", scenario, "--seconds", str(args.seconds)]
        cmd += ["--envs", str(args.envs), "--size", str(args.size)]
        start = time.monotonic()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        took = time.monotonic() - start
        if proc.returncode < 0:
            end = f"killed by {signal.Signals(-proc.returncode).name}"
        else:
            end = f"exit {proc.returncode}"
        frames = "?"
        for line in proc.stdout.splitlines():
            if line.startswith("{"):
                frames = json.loads(line)["frames"]
        print(f"{scenario:<10} {end:<24} {frames} frames in {took:.0f} s", flush=True)
        if proc.returncode != 0:
            print(proc.stderr[-2000:], file=sys.stderr)


if __name__ == "__main__":
    main()
