"""The render worker process of mvp.envs.render_proc (`python -m mvp._render_worker FD...`):
imports only numpy, mujoco, PyOpenGL and mvp._frustum (frustum culling), and with the batched
renderer moderngl and mvp._batch_render, so that it starts in well under a second and holds no
torch. Its protocol is described in mvp.envs.render_proc."""

from __future__ import annotations

import faulthandler
import mmap
import pickle
import sys
import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mvp._frustum import FrustumCuller


def _child(argv: list[str]) -> None:

    faulthandler.enable()
    inbox_fd, outbox_fd, state_fd, frames_fd = map(int, argv)
    inbox = Connection(inbox_fd, writable=False)
    outbox = Connection(outbox_fd, readable=False)
    try:
        setup = pickle.loads(inbox.recv_bytes())
        import mujoco  # after the parent's setup arrives: MUJOCO_GL is set by then

        model, n = setup["model"], setup["num_envs"]
        h, w = setup["height"], setup["width"]
        row = model.nq + 7 * model.nmocap
        state = np.frombuffer(mmap.mmap(state_fd, n * row * 8), np.float64).reshape(n, row)
        frames = np.frombuffer(mmap.mmap(frames_fd, n * h * w * 3), np.uint8).reshape(n, h, w, 3)
        data = mujoco.MjData(model)
        batch = renderer = culler = None
        if setup.get("renderer", "mujoco") == "batch":
            from mvp._batch_render import BatchRenderer  # moderngl: only where it draws

            batch = BatchRenderer(model, setup["camera"], h, w, setup.get("batch_envs", n))
            info = batch.gl_info()
        else:
            renderer = mujoco.Renderer(model, h, w)
            if setup.get("cull", True):
                culler = FrustumCuller(model, setup["camera"], h, w)  # this process's own model
            info = gl_strings()
    except Exception as err:
        outbox.send_bytes(
            pickle.dumps(
                ("error", f"a render process could not start: {type(err).__name__}: {err}")
            )
        )
        return
    outbox.send_bytes(pickle.dumps(("ready", info)))
    nq, nm, camera = model.nq, model.nmocap, setup["camera"]

    def load(i: int) -> None:
        """Env i's positions from the shared state into `data`."""
        s = state[i]
        data.qpos[:] = s[:nq]
        if nm:
            data.mocap_pos[:] = s[nq : nq + 3 * nm].reshape(nm, 3)
            data.mocap_quat[:] = s[nq + 3 * nm :].reshape(nm, 4)

    def draw_batch(ids: np.ndarray) -> None:
        for slot, i in enumerate(ids):
            load(i)
            # what the frame needs of the kinematics: poses, then cameras and lights
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_camlight(model, data)
            batch.pose(data, slot)
        if len(ids):
            frames[ids] = batch.render(np.arange(len(ids)))

    def draw_each(ids: np.ndarray) -> None:
        for i in ids:
            load(i)
            mujoco.mj_fwdPosition(model, data)
            if culler is not None:
                culler.cull(data)
            renderer.update_scene(data, camera=camera)
            renderer.render(out=frames[i])

    try:
        _serve(inbox, outbox, draw_batch if batch is not None else draw_each)
    finally:
        (batch if batch is not None else renderer).close()


def _serve(inbox: Connection, outbox: Connection, draw: Any) -> None:
    """The request loop: each request an int32 array of env indices, answered "ok" once
    `draw(ids)` has put their frames in the shared buffer (or with the error's traceback)."""
    while True:
        try:
            ids = np.frombuffer(inbox.recv_bytes(), dtype=np.int32)
        except EOFError:
            return
        try:
            draw(ids)
        except Exception:
            outbox.send_bytes(pickle.dumps(("error", traceback.format_exc())))
            continue
        outbox.send_bytes(pickle.dumps(("ok", None)))


def gl_strings() -> dict[str, str]:
    """The current context's OpenGL vendor, renderer and version (also read by mvp.envs.render
    in the env's own process)."""
    try:
        from OpenGL import GL  # PyOpenGL binds to the context current when first asked

        return {
            key: (GL.glGetString(name) or b"").decode(errors="replace")
            for key, name in (
                ("vendor", GL.GL_VENDOR),
                ("renderer", GL.GL_RENDERER),
                ("version", GL.GL_VERSION),
            )
        }
    except Exception as err:  # PyOpenGL without a matching platform: not worth failing a run
        return {"renderer": f"unknown ({type(err).__name__})"}


if __name__ == "__main__":
    _child(sys.argv[1:])
