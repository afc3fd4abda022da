"""The batched renderer against MuJoCo's, in one process, on the same env poses: what one render
process does for its slice of envs per step, measured in alternating rounds (this machine's
speed drifts from minute to minute; alternating puts the drift on both sides).

    python benchmarks/render_batch.py --tasks FrankaReach KukaReach --sizes 64 128 --envs 128 \
        --rounds 7 --out docs/bench/render_batch.json

Per round and case: MuJoCo's renderer as a render process draws (culled: mvp._frustum, then
`update_scene` and `render` per env) and the batched renderer (`pose` per env with the same
kinematics calls as its render process, then one `render`), each over the same `--envs` poses.
Prints medians of milliseconds per frame, their ratio, and the frames' largest mean absolute
difference."""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["FrankaReach"], help="or: all")
    parser.add_argument("--sizes", nargs="+", type=int, default=[64, 128])
    parser.add_argument("--envs", type=int, default=128, help="envs of one render process")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--out", default="")
    args = parser.parse_args()

    from mvp.envs import TASKS, PixMCEnv  # first: sets MUJOCO_GL and LP_NUM_THREADS as envs do

    tasks = list(TASKS) if args.tasks == ["all"] else args.tasks
    rows = [_case(task, size, args, PixMCEnv) for task in tasks for size in args.sizes]
    if args.out:
        from mvp.bench.common import machine, write_result

        write_result({"config": vars(args), "machine": machine(), "rows": rows}, args.out)


def _case(task: str, size: int, args: argparse.Namespace, env_class: type) -> dict:
    import mujoco

    from mvp._batch_render import BatchRenderer
    from mvp._frustum import FrustumCuller

    with env_class(task, args.envs, obs=("state",), seed=0) as env:
        env.reset(seed=0)
        for a in np.random.default_rng(0).uniform(-1, 1, (20, args.envs, env.action_dim)):
            env.step(a)
        model, datas = env.model, env.datas
        scratch = mujoco.MjData(model)
        own = copy.copy(model)  # culling changes its geom groups
        ref = mujoco.Renderer(own, size, size)
        culler = FrustumCuller(own, "wrist", size, size)
        batch = BatchRenderer(model, "wrist", size, size, args.envs)
        want = np.zeros((args.envs, size, size, 3), np.uint8)

        def draw_mujoco() -> None:
            for i, d in enumerate(datas):
                culler.cull(d)
                ref.update_scene(d, camera="wrist")
                ref.render(out=want[i])

        def draw_batch() -> np.ndarray:
            for slot, d in enumerate(datas):
                scratch.qpos[:] = d.qpos
                scratch.mocap_pos[:] = d.mocap_pos
                scratch.mocap_quat[:] = d.mocap_quat
                mujoco.mj_kinematics(model, scratch)
                mujoco.mj_comPos(model, scratch)
                mujoco.mj_camlight(model, scratch)
                batch.pose(scratch, slot)
            return batch.render(np.arange(args.envs))

        draw_mujoco()
        draw_batch()  # warm-up
        times: dict[str, list[float]] = {"mujoco": [], "batch": []}
        diff = 0.0
        for _ in range(args.rounds):
            t = time.perf_counter()
            draw_mujoco()
            times["mujoco"].append(time.perf_counter() - t)
            t = time.perf_counter()
            got = draw_batch()
            times["batch"].append(time.perf_counter() - t)
            d = np.abs(got.astype(int) - want.astype(int)).mean(axis=(1, 2, 3))
            diff = max(diff, float(d.max()))
        ref.close()
        batch.close()
    ms = {k: 1000 * statistics.median(v) / args.envs for k, v in times.items()}
    print(
        f"{task:<14}{size:>4} px  mujoco {ms['mujoco']:.3f} ms/frame  batch {ms['batch']:.3f}"
        f" ({ms['mujoco'] / ms['batch']:.2f}x)  largest mean |diff| {diff:.4f}",
        flush=True,
    )
    return {
        "task": task,
        "size": size,
        "envs": args.envs,
        "ms_per_frame": {k: round(v, 3) for k, v in ms.items()},
        "speedup": round(ms["mujoco"] / ms["batch"], 2),
        "max_mean_abs_diff": round(diff, 4),
    }


if __name__ == "__main__":
    main()
