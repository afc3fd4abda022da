"""The GPU-readiness check (docs/benchmarks.md, "On a GPU machine"): one run that measures what
PixMC's GPU paths do on a lent machine and writes one JSON.

    python benchmarks/device/check.py --out $OUT/device_check.json        # on the GPU machine
    python benchmarks/device/check.py --cpu --out out/device_check.json   # dry run here

Measured (each stage's figures, its seconds and, on a GPU, its peak GPU memory):
- gl: the OpenGL vendor / renderer / version the env's frames are drawn with;
- env: env-steps/s of FrankaReach at 64 and 224 px for 1 / 8 / 14 render worker threads;
- batch_render: env-steps/s of FrankaReach at 64 and 224 px with 1,024 and 4,096 envs, MuJoCo's
  renderer and the batched one (`renderer="batch"`, on NVIDIA's EGL there), 14 workers;
- encoder: frozen ViT-S/16 at 224 px and ViT-Ti/16 at 64 px, images/s in fp32 and bf16;
- train: `mvp bench train --obs pixels` at 224 px with ViT-S, 256 and 1024 envs (the training
  loop's env-steps/s, env-only and encoder-only rates);
- mae: MAE pre-training steps of ViT-S/16 in bf16 (images/s);
- torchrun: a one-rank `torchrun ... mvp train` of 2 iterations (NCCL on a GPU, gloo with --cpu).
`--cpu` runs every stage at toy sizes on the CPU, so that the script is known to work before a
device is spent on it. A stage that fails is recorded with its error and the others still run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback
from typing import Any

import torch

FULL = {
    "env_sizes": (64, 224),
    "env_workers": (1, 8, 14),
    "env_envs": 256,
    "env_seconds": 3.0,
    "batch_envs": (1024, 4096),
    "batch_workers": (14,),
    "encoders": ("vit_small_patch16.random@224", "vit_tiny_patch16.random@64"),
    "encoder_batches": (256,),
    "train_envs": (256, 1024),
    "train_iterations": 2,
    "train_steps": 8,
    "mae_models": ("vit_small",),
    "mae_steps": 5,
}
DRY = {
    "env_sizes": (32,),
    "env_workers": (1, 2),
    "env_envs": 4,
    "env_seconds": 0.3,
    "batch_envs": (4,),
    "batch_workers": (2,),
    "encoders": ("vit_tiny_patch16.random@32",),
    "encoder_batches": (4,),
    "train_envs": (4,),
    "train_iterations": 1,
    "train_steps": 4,
    "mae_models": ("cpu_tiny",),
    "mae_steps": 1,
}


def _stage(result: dict[str, Any], name: str, device: str, fn) -> None:
    """Run one stage, recording its figures (or its error), its seconds and peak GPU memory."""
    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    start = time.perf_counter()
    try:
        figures = fn()
        entry: dict[str, Any] = {"ok": True, "figures": figures}
    except Exception as err:  # a failed stage must not cost the others
        entry = {
            "ok": False,
            "error": f"{type(err).__name__}: {err}",
            "traceback": traceback.format_exc(limit=8),
        }
    entry["seconds"] = round(time.perf_counter() - start, 1)
    if cuda:
        entry["peak_gpu_mib"] = round(torch.cuda.max_memory_allocated() / 2**20, 1)
    result["stages"][name] = entry
    print(
        f"[{name}] {'ok' if entry['ok'] else 'FAILED: ' + entry['error']} ({entry['seconds']} s)",
        flush=True,
    )


def _gl() -> dict[str, Any]:
    from mvp.envs import PixMCEnv
    from mvp.envs.render import gl_info

    with PixMCEnv("FrankaReach", 1, obs=("pixels",), image_size=32) as env:
        env.step(torch.zeros(1, env.action_dim))
    return {"mujoco_gl": os.environ.get("MUJOCO_GL"), **gl_info()}


def _env(p: dict, out: str) -> list[dict]:
    from mvp.bench.env import EnvBenchConfig, run

    cfg = EnvBenchConfig(
        tasks=("FrankaReach",),
        num_envs=(p["env_envs"],),
        image_sizes=p["env_sizes"],
        seconds=p["env_seconds"],
        reference_envs=p["env_envs"],
        workers=p["env_workers"],
        out=out,
    )
    return run(cfg)["rows"]


def _batch_render(p: dict, out: str) -> list[dict]:
    from mvp.bench.env import EnvBenchConfig, run

    cfg = EnvBenchConfig(
        tasks=("FrankaReach",),
        num_envs=p["batch_envs"],
        image_sizes=p["env_sizes"],
        seconds=p["env_seconds"],
        reference_envs=min(64, max(p["batch_envs"])),
        workers=p["batch_workers"],
        renderers=("mujoco", "batch"),
        out=out,
    )
    return run(cfg)["rows"]


def _encoder(p: dict, device: str, out: str) -> list[dict]:
    from mvp.bench.encoder import EncoderBenchConfig, run

    cfg = EncoderBenchConfig(
        cases=p["encoders"], batch_sizes=p["encoder_batches"], seconds=1.0, device=device, out=out
    )
    return run(cfg)["rows"]


def _train(p: dict, device: str, out: str) -> list[dict]:
    from mvp.bench.train import TrainBenchConfig, run

    size = 224 if p is FULL else 32
    encoder = "vit_small_patch16.random" if p is FULL else "vit_tiny_patch16.random"
    results = []
    for n in p["train_envs"]:
        cfg = TrainBenchConfig(
            obs="pixels",
            encoder=encoder,
            image_size=size,
            num_envs=n,
            iterations=p["train_iterations"],
            steps_per_iteration=p["train_steps"],
            device=device,
            out=out,
        )
        r = run(cfg)
        results.append({"num_envs": n, **{k: v for k, v in r.items() if k != "config"}})
    return results


def _mae(p: dict, device: str, out: str) -> list[dict]:
    from mvp.bench.pretrain import PretrainBenchConfig, run

    precisions = ("bf16",) if device.startswith("cuda") else ("fp32",)
    cfg = PretrainBenchConfig(
        models=p["mae_models"],
        precisions=precisions,
        steps=p["mae_steps"],
        warmup=1,
        device=device,
        out=out,
    )
    return run(cfg)["results"]


def _torchrun(device: str, tmp: str) -> dict[str, Any]:
    run_dir = os.path.join(tmp, "torchrun")
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        "1",
        "-m",
        "mvp.cli",
        "train",
        "--task",
        "FrankaReach",
        "--num-envs",
        "8",
        "--iterations",
        "2",
        "--ppo.num-steps",
        "8",
        "--ppo.num-minibatches",
        "2",
        "--device",
        device,
        "--run-dir",
        run_dir,
        "--no-progress",
        "--no-tensorboard",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        raise RuntimeError(f"torchrun exited {done.returncode}: {done.stderr[-1500:]}")
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    backend = "nccl" if device.startswith("cuda") else "gloo"
    return {
        "backend": backend,
        "iterations": summary["iterations"],
        "world_size": summary["world_size"],
        "wall_clock_s": summary["wall_clock_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="the JSON file to write")
    parser.add_argument("--cpu", action="store_true", help="dry run: toy sizes on the CPU")
    parser.add_argument(
        "--stages",
        nargs="*",
        default=None,
        help="only these stages (gl env batch_render encoder train mae torchrun)",
    )
    args = parser.parse_args()
    device = "cpu" if args.cpu else "cuda"
    if device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("no CUDA device here: run with --cpu for the dry run")
    p = DRY if args.cpu else FULL
    from mvp.bench.common import machine

    result: dict[str, Any] = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        "mode": "dry run (--cpu)" if args.cpu else "gpu",
        "machine": machine(gpu=torch.cuda.get_device_name() if device == "cuda" else None),
        "sizes": {k: list(v) if isinstance(v, tuple) else v for k, v in p.items()},
        "stages": {},
    }
    wanted = set(
        args.stages or ("gl", "env", "batch_render", "encoder", "train", "mae", "torchrun")
    )
    with tempfile.TemporaryDirectory() as tmp:
        scratch = os.path.join(tmp, "bench.json")
        stages = {
            "gl": lambda: _gl(),
            "env": lambda: _env(p, scratch),
            "batch_render": lambda: _batch_render(p, scratch),
            "encoder": lambda: _encoder(p, device, scratch),
            "train": lambda: _train(p, device, scratch),
            "mae": lambda: _mae(p, device, scratch),
            "torchrun": lambda: _torchrun(device, tmp),
        }
        for name, fn in stages.items():
            if name in wanted:
                _stage(result, name, device, fn)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    failed = [k for k, v in result["stages"].items() if not v["ok"]]
    print(f"wrote {args.out}" + (f"; failed stages: {', '.join(failed)}" if failed else ""))
    raise SystemExit(1 if failed else 0)


if __name__ == "__main__":
    main()
