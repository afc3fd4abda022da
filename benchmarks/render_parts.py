"""Where a wrist frame's render time goes on one OpenGL context (what each render process does
per env): `mj_fwdPosition`, `update_scene`, `mjr_render`, `mjr_readPixels`, per frame; and the
same frame drawn into 16 viewports of one larger framebuffer with a single read (would tiling
envs into one buffer amortise the read?), checked to give the same pixels.

    python benchmarks/render_parts.py [--task FrankaReach] [--size 64] [--frames 400]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="FrankaReach")
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--frames", type=int, default=400)
    args = p.parse_args()

    # isort: off
    from mvp.envs import PixMCEnv  # picks the headless OpenGL backend before mujoco loads
    import mujoco

    # isort: on

    size, n = args.size, args.frames
    with PixMCEnv(args.task, 1, obs=("state",)) as env:
        model, data = env.model, mujoco.MjData(env.model)
        data.qpos[:] = env.datas[0].qpos
        mujoco.mj_fwdPosition(model, data)
    one = mujoco.Renderer(model, size, size)
    frame = np.empty((size, size, 3), np.uint8)
    parts = {"mj_fwdPosition": 0.0, "update_scene": 0.0, "mjr_render": 0.0, "mjr_readPixels": 0.0}
    for i in range(n + 20):  # the first 20: warm-up
        t0 = time.perf_counter()
        mujoco.mj_fwdPosition(model, data)
        t1 = time.perf_counter()
        one.update_scene(data, camera="wrist")
        t2 = time.perf_counter()
        mujoco.mjr_render(one._rect, one._scene, one._mjr_context)
        t3 = time.perf_counter()
        mujoco.mjr_readPixels(frame, None, one._rect, one._mjr_context)
        t4 = time.perf_counter()
        if i >= 20:
            for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                parts[key] += dt
    print(" | ".join(f"{k} {v / n * 1e3:.3f} ms" for k, v in parts.items()), "per frame")

    tiled = mujoco.Renderer(model, 4 * size, 4 * size)
    tiled.update_scene(data, camera="wrist")
    buffer = np.empty((4 * size, 4 * size, 3), np.uint8)
    rects = [mujoco.MjrRect(size * (k % 4), size * (k // 4), size, size) for k in range(16)]
    reps = max(1, n // 16)
    start = time.perf_counter()
    for _ in range(reps):
        for rect in rects:
            mujoco.mjr_render(rect, tiled._scene, tiled._mjr_context)
        mujoco.mjr_readPixels(buffer, None, tiled._rect, tiled._mjr_context)
    per = (time.perf_counter() - start) / (reps * 16)
    tiles = [
        buffer[size * (k // 4) : size * (k // 4 + 1), size * (k % 4) : size * (k % 4 + 1)]
        for k in range(16)
    ]
    same = sum(np.array_equal(t, frame) for t in tiles)
    worst = max(int(np.abs(t.astype(int) - frame).max()) for t in tiles)
    print(
        f"16 viewports, one read: {per * 1e3:.3f} ms per frame; {same} of 16 tiles the same "
        f"pixels as one frame (largest difference {worst} of 255)"
    )
    one.close()
    tiled.close()


if __name__ == "__main__":
    main()
