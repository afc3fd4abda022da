"""Where a wrist frame's render time goes on one OpenGL context (what each render process does
per env), per task and frame size, with and without frustum culling (mvp._frustum):
`mj_fwdPosition`, the culling test, `update_scene`, `mjr_render` with a `glFinish` (MuJoCo's draw
calls and llvmpipe's vertex and fragment work, which it defers to the next flush),
`mjr_readPixels` (the transfer); the geoms and mesh faces drawn; and, once, the same
frame drawn into 16 viewports of one larger framebuffer with a single read (would tiling envs
into one buffer amortise the read?), checked to give the same pixels.

Frames come from `--poses` poses per task (its reset and then random actions, as an episode
goes), each drawn `--frames` times in all, culled and not in alternation so that both see the
same machine load.

    python benchmarks/render_parts.py [--tasks FrankaReach ...|all] [--sizes 64 224]
        [--frames 400] [--poses 8] [--out out/render_parts.json]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time

import numpy as np


def _faces(model, geoms: np.ndarray) -> int:
    """Mesh faces of the geoms `geoms` (bool mask) draws (primitives: none counted)."""
    import mujoco

    mesh = (model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) & geoms
    return int(model.mesh_facenum[model.geom_dataid[mesh]].sum())


def measure(task: str, size: int, frames: int, poses: int) -> list[dict]:
    # isort: off
    from mvp.envs import PixMCEnv  # picks the headless OpenGL backend before mujoco loads
    import mujoco

    # isort: on
    from OpenGL import GL

    from mvp._frustum import FrustumCuller

    with PixMCEnv(task, 1, obs=("state",), seed=0) as env:
        model = env.model
        states = []
        rng = np.random.default_rng(0)
        for k in range(poses):
            states.append(env.datas[0].qpos.copy())
            for _ in range(25):
                env.step(rng.uniform(-1, 1, (1, env.action_dim)))
            if k == poses // 2:
                env.reset(seed=k)
        mocap = (env.datas[0].mocap_pos.copy(), env.datas[0].mocap_quat.copy())
    own = copy.copy(model)  # culling changes its geom groups
    culler = FrustumCuller(own, "wrist", size, size)
    data = mujoco.MjData(model)
    data.mocap_pos[:], data.mocap_quat[:] = mocap
    drawn = model.geom_group < 3  # MuJoCo's default option draws groups 0-2
    rows = []
    renderers = {False: mujoco.Renderer(model, size, size), True: mujoco.Renderer(own, size, size)}
    frame = np.empty((size, size, 3), np.uint8)
    keys = ("mj_fwdPosition", "cull", "update_scene", "mjr_render", "mjr_readPixels")
    parts = {c: dict.fromkeys(keys, 0.0) for c in (False, True)}
    counts = {c: {"geoms": 0, "faces": 0} for c in (False, True)}
    same, plain = True, frame.copy()
    warm = 20
    for i in range(frames + warm):
        data.qpos[:] = states[i % poses]
        for cull in (False, True):
            r = renderers[cull]
            t0 = time.perf_counter()
            mujoco.mj_fwdPosition(model, data)
            t1 = time.perf_counter()
            shown = culler.cull(data) if cull else np.ones(model.ngeom, bool)
            t2 = time.perf_counter()
            r.update_scene(data, camera="wrist")
            t3 = time.perf_counter()
            mujoco.mjr_render(r._rect, r._scene, r._mjr_context)
            GL.glFinish()  # llvmpipe defers the rasterising to the next flush (the read)
            t4 = time.perf_counter()
            mujoco.mjr_readPixels(frame, None, r._rect, r._mjr_context)
            t5 = time.perf_counter()
            if cull:
                same &= bool(np.array_equal(frame, plain))
            else:
                plain = frame.copy()
            if i >= warm:
                times = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
                for key, dt in zip(keys, times, strict=True):
                    parts[cull][key] += dt
                counts[cull]["geoms"] += r._scene.ngeom
                counts[cull]["faces"] += _faces(model, drawn & shown)
    for cull in (False, True):
        ms = {k: round(v / frames * 1e3, 4) for k, v in parts[cull].items()}
        rows.append(
            {
                "task": task,
                "size": size,
                "cull": cull,
                "ms_per_frame": ms,
                "total_ms": round(sum(ms.values()), 4),
                "geoms_drawn": counts[cull]["geoms"] / frames,
                "faces_drawn": counts[cull]["faces"] / frames,
                "same_pixels": same,
            }
        )
    for r in renderers.values():
        r.close()
    return rows


def empty_scene(task: str, size: int, frames: int) -> float:
    """ms per `mjr_render` + `glFinish` of the wrist frame with every geom hidden: what a frame
    costs before anything is drawn (clear, lights, skybox)."""
    # isort: off
    from mvp.envs import PixMCEnv
    import mujoco

    # isort: on
    from OpenGL import GL

    with PixMCEnv(task, 1, obs=("state",)) as env:
        model = copy.copy(env.model)
        data = mujoco.MjData(model)
        data.qpos[:] = env.datas[0].qpos
        mujoco.mj_fwdPosition(model, data)
    model.geom_group[:] = 5
    r = mujoco.Renderer(model, size, size)
    r.update_scene(data, camera="wrist")
    for _ in range(10):
        mujoco.mjr_render(r._rect, r._scene, r._mjr_context)
    GL.glFinish()
    start = time.perf_counter()
    for _ in range(frames):
        mujoco.mjr_render(r._rect, r._scene, r._mjr_context)
        GL.glFinish()
    per = (time.perf_counter() - start) / frames * 1e3
    r.close()
    return per


def tiled(task: str, size: int, frames: int) -> dict:
    """16 envs' frames in the viewports of one 4 x 4 buffer, one read."""
    # isort: off
    from mvp.envs import PixMCEnv
    import mujoco

    # isort: on
    with PixMCEnv(task, 1, obs=("state",)) as env:
        model, data = env.model, mujoco.MjData(env.model)
        data.qpos[:] = env.datas[0].qpos
        mujoco.mj_fwdPosition(model, data)
    one = mujoco.Renderer(model, size, size)
    one.update_scene(data, camera="wrist")
    frame = one.render().copy()
    big = mujoco.Renderer(model, 4 * size, 4 * size)
    big.update_scene(data, camera="wrist")
    buffer = np.empty((4 * size, 4 * size, 3), np.uint8)
    rects = [mujoco.MjrRect(size * (k % 4), size * (k // 4), size, size) for k in range(16)]
    reps = max(1, frames // 16)
    start = time.perf_counter()
    for _ in range(reps):
        for rect in rects:
            mujoco.mjr_render(rect, big._scene, big._mjr_context)
        mujoco.mjr_readPixels(buffer, None, big._rect, big._mjr_context)
    per = (time.perf_counter() - start) / (reps * 16)
    tiles = [
        buffer[size * (k // 4) : size * (k // 4 + 1), size * (k % 4) : size * (k % 4 + 1)]
        for k in range(16)
    ]
    from mvp._render_worker import gl_strings

    gl = gl_strings()  # (a context is current here)
    one.close()
    big.close()
    return {
        "gl": gl,
        "task": task,
        "size": size,
        "ms_per_frame": round(per * 1e3, 4),
        "tiles_same_as_one_frame": int(sum(np.array_equal(t, frame) for t in tiles)),
        "largest_difference": int(max(np.abs(t.astype(int) - frame).max() for t in tiles)),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=["FrankaReach"])
    p.add_argument("--sizes", nargs="+", type=int, default=[64, 224])
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--poses", type=int, default=8)
    p.add_argument("--out", default="out/render_parts.json")
    args = p.parse_args()
    from mvp.bench.common import machine
    from mvp.envs import TASKS

    tasks = list(TASKS) if args.tasks == ["all"] else args.tasks
    rows = []
    head = ["task", "px", "cull", "fwd", "cull", "update", "render", "read", "total ms"]
    print(" | ".join(head) + " | geoms | faces | same")
    for task in tasks:
        for size in args.sizes:
            for row in measure(task, size, args.frames, args.poses):
                rows.append(row)
                ms = row["ms_per_frame"]
                print(
                    f"{task} | {size} | {'yes' if row['cull'] else 'no'} | "
                    + " | ".join(f"{v:.3f}" for v in ms.values())
                    + f" | {row['total_ms']:.3f} | {row['geoms_drawn']:.1f} | "
                    f"{row['faces_drawn']:.0f} | {row['same_pixels']}",
                    flush=True,
                )
    for size in args.sizes:
        empty = empty_scene(tasks[0], size, args.frames)
        print(f"empty ({tasks[0]}, {size} px, every geom hidden): draw {empty:.3f} ms per frame")
        rows.append({"task": tasks[0], "size": size, "empty_scene_draw_ms": round(empty, 4)})
    tile = tiled(tasks[0], min(args.sizes), args.frames)
    print(
        f"16 viewports, one read ({tile['task']}, {tile['size']} px): {tile['ms_per_frame']:.3f} "
        f"ms per frame; {tile['tiles_same_as_one_frame']} of 16 tiles the same pixels as one "
        f"frame (largest difference {tile['largest_difference']} of 255)"
    )
    result = {
        "command": "python benchmarks/render_parts.py "
        + " ".join(
            f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}"
            for k, v in vars(args).items()
        ),
        "machine": machine(mujoco_gl=os.environ.get("MUJOCO_GL"), gl=tile.pop("gl")),
        "rows": rows,
        "tiled": tile,
    }
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
