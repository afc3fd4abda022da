"""`mvp bench env`: env-steps/s of the batched env, state-only and with pixels, next to the
frames/s of a bare `mujoco.Renderer` loop on the same scene with the same worker threads."""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass

import numpy as np

from mvp.bench.common import machine, write_result
from mvp.envs import TASKS, PixMCEnv
from mvp.envs.core import RENDERERS
from mvp.envs.render import gl_info, make_renderer
from mvp.runs.checks import check_numbers


@dataclass
class EnvBenchConfig:
    """Benchmark the batched PixMC env (random actions)."""

    tasks: tuple[str, ...] = ("FrankaReach",)
    """Tasks to measure (`all` for every registered task)."""
    num_envs: tuple[int, ...] = (1, 16, 64, 256)
    """Batch sizes."""
    image_sizes: tuple[int, ...] = (64, 128, 224)
    """Pixel sizes measured besides state-only."""
    seconds: float = 3.0
    """Approximate measuring time per configuration (after warm-up)."""
    reference_envs: int = 64
    """Batch size of the bare-renderer reference loop."""
    workers: tuple[int, ...] = (0,)
    """Render/physics worker threads, one measurement each (0: the usable cores): e.g.
    `--workers 1 2 4 8 14` for the scaling curve of a many-core machine."""
    cull: tuple[bool, ...] = (True,)
    """Pixel envs with frustum culling of the wrist frames (`PixMCEnv(cull=...)`: the same
    pixels, fewer draws) and/or without, one row each: `--cull True False` measures what it
    saves, in one run."""
    renderers: tuple[str, ...] = ("mujoco",)
    """How the pixel envs draw their wrist frames (`PixMCEnv(renderer=...)`): `--renderers
    mujoco batch` measures both, one after the other for each row, and prints their ratio."""
    out: str = "out/bench_env.json"
    """Where the JSON results are written."""

    def __post_init__(self) -> None:
        bad = [r for r in self.renderers if r not in RENDERERS]
        if bad or not self.renderers:
            raise ValueError(
                f"--renderers must name one or more of {', '.join(RENDERERS)}, got {self.renderers}"
            )
        check_numbers(
            self,
            positive=("seconds", "reference_envs"),
            positive_each=("num_envs", "image_sizes"),
        )
        if not self.workers or any(w < 0 for w in self.workers):
            raise ValueError(
                f"--workers must be counts >= 0 (0: the usable cores), got {self.workers}"
            )


def _steps_per_second(env: PixMCEnv, seconds: float, rng: np.random.Generator) -> float:
    actions = rng.uniform(-1, 1, (16, env.num_envs, env.action_dim))
    for i in range(2):
        env.step(actions[i])
    steps, start = 0, time.perf_counter()
    while steps < 3 or time.perf_counter() - start < seconds:
        env.step(actions[steps % 16])
        steps += 1
    return steps * env.num_envs / (time.perf_counter() - start)


def _reference_fps(env: PixMCEnv, seconds: float) -> float:
    """Frames/s of `update_scene` + `render` alone, over the env's own MjData and worker threads."""
    frames = np.zeros((env.num_envs, env.image_size, env.image_size, 3), np.uint8)

    def loop(local: dict, ids: np.ndarray) -> None:

        r = local.get("ref") or local.setdefault(
            "ref", make_renderer(env.model, env.image_size, env.image_size)
        )
        for i in ids:
            r.update_scene(env.datas[i], camera="wrist")
            r.render(out=frames[i])

    env._pool.run(loop, env._chunks)
    rounds, start = 0, time.perf_counter()
    while rounds < 3 or time.perf_counter() - start < seconds:
        env._pool.run(loop, env._chunks)
        rounds += 1
    return rounds * env.num_envs / (time.perf_counter() - start)


def run(cfg: EnvBenchConfig) -> dict:
    tasks = list(TASKS) if cfg.tasks == ("all",) else list(cfg.tasks)
    rng = np.random.default_rng(0)
    rows = []
    print(
        f"{'task':<14}{'workers':>8}{'envs':>6}{'obs':>16}{'env-steps/s':>14}{'ref frames/s':>14}"
        f"{'env/ref':>9}"
    )
    for task, count in ((t, w) for t in tasks for w in cfg.workers):
        workers = count or None
        refs = {}
        for size in cfg.image_sizes:
            with PixMCEnv(
                task, cfg.reference_envs, obs=("pixels",), image_size=size, num_workers=workers
            ) as env:
                refs[size] = _reference_fps(env, cfg.seconds)
        # (envs, image size, cull, renderer); state rows draw nothing
        cases = [(n, None, True, "mujoco") for n in cfg.num_envs]
        cases += [
            (n, s, c, r)
            for n in cfg.num_envs
            for s in cfg.image_sizes
            for c in cfg.cull
            for r in cfg.renderers
            if c or r == "mujoco"  # the batched renderer always culls
        ]
        order = {r: i for i, r in enumerate(RENDERERS)}
        mujoco_sps: dict[tuple, float] = {}
        for n, size, cull, renderer in sorted(
            cases, key=lambda c: (c[0], c[1] or 0, not c[2], order[c[3]])
        ):
            obs = ("state",) if size is None else ("pixels", "proprio")
            with PixMCEnv(
                task,
                n,
                obs=obs,
                image_size=size or 64,
                num_workers=workers,
                cull=cull,
                renderer=renderer,
            ) as env:
                sps = _steps_per_second(env, cfg.seconds, rng)
                used = env.num_workers
                drew = env.renderer_used
            ref = refs.get(size)
            name = "state" if size is None else f"pixels{size}" + ("" if cull else "-nocull")
            if size is not None and renderer != "mujoco":
                name += f"-{renderer}"
            if size is not None and renderer == "mujoco" and cull:
                mujoco_sps[(n, size)] = sps
            base = mujoco_sps.get((n, size)) if renderer != "mujoco" else None
            row = {
                "task": task,
                "workers": used,
                "num_envs": n,
                "obs": name,
                "cull": None if size is None else cull,
                "renderer": None if size is None else drew,
                "ratio_to_mujoco_renderer": round(sps / base, 3) if base else None,
                "env_steps_per_s": round(sps, 1),
                "reference_frames_per_s": round(ref, 1) if ref else None,
                "ratio_to_reference": round(sps / ref, 3) if ref else None,
            }
            rows.append(row)
            print(
                f"{task:<14}{row['workers']:>8}{n:>6}{row['obs']:>16}{sps:>14.0f}"
                f"{(f'{ref:.0f}' if ref else '-'):>14}"
                f"{(f'{sps / ref:.2f}' if ref else '-'):>9}"
                + (f"  {sps / base:.2f}x the mujoco renderer" if base else ""),
                flush=True,
            )
    result = {
        "config": asdict(cfg),
        "machine": machine(
            mujoco_gl=os.environ.get("MUJOCO_GL"),
            gl=gl_info(),  # which OpenGL drew the frames (llvmpipe, or the GPU's driver)
            lp_num_threads=os.environ.get("LP_NUM_THREADS"),
        ),
        "reference": f"bare mujoco.Renderer update_scene+render loop over {cfg.reference_envs} "
        "envs on the same worker threads",
        "rows": rows,
    }
    write_result(result, cfg.out)
    return result


__all__ = ["EnvBenchConfig", "run"]
