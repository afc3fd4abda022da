"""The frames check as a figure: for every task, one env's wrist frame mid-episode from MuJoCo's
renderer and from the batched renderer side by side, and their difference (x 20), at 64 and 224
px; prints each frame's mean absolute difference (0-255 units).

    python benchmarks/batch_render_frames.py --out docs/figures/batch_render_frames.png
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", type=int, default=[64, 224])
    parser.add_argument("--steps", type=int, default=25, help="random actions before the frame")
    parser.add_argument("--out", default="docs/figures/batch_render_frames.png")
    args = parser.parse_args()

    import imageio.v3 as iio

    from mvp._batch_render import BatchRenderer
    from mvp.envs import TASKS, PixMCEnv  # first: sets MUJOCO_GL as the envs do
    from mvp.envs.render import make_renderer

    shown = max(args.sizes)
    rows = []
    for task in TASKS:
        with PixMCEnv(task, 1, obs=("state",), seed=4) as env:
            env.reset(seed=4)
            for a in np.random.default_rng(1).uniform(-1, 1, (args.steps, 1, env.action_dim)):
                env.step(a)
            data = env.datas[0]
            row = []
            for size in args.sizes:
                ref = make_renderer(env.model, size, size)
                ref.update_scene(data, camera="wrist")
                want = ref.render().copy()
                ref.close()
                batch = BatchRenderer(env.model, "wrist", size, size, 1)
                batch.pose(data, 0)
                got = batch.render(np.arange(1))[0]
                batch.close()
                diff = np.abs(got.astype(int) - want.astype(int))
                print(
                    f"{task:<14}{size:>4} px  mean |diff| {diff.mean():.4f}  "
                    f"pixels differing {(diff.max(-1) > 0).mean():.4%}  largest {diff.max()}"
                )
                amplified = np.clip(diff * 20, 0, 255).astype(np.uint8)
                at = np.arange(shown) * size // shown  # nearest-neighbour, to a common size
                row += [img[at][:, at] for img in (want, got, amplified)]
            rows.append(np.concatenate(row, axis=1))
    iio.imwrite(args.out, np.concatenate(rows, axis=0))
    print(f"wrote {args.out}: per row a task; per size: MuJoCo, batched, |difference| x 20")


if __name__ == "__main__":
    main()
