"""Render worker processes: each renders its slice of a batched env's camera frames with its own
OpenGL stack, from the physics state the env's process writes into shared memory.

Why processes and not the env's worker threads: Mesa's llvmpipe (the CPU OpenGL of a machine
without a GPU) keeps one screen for every context of a process's display, and each time a
context maps a resource (every `mjr_readPixels`, every texture that was drawn into and is then
sampled) `llvmpipe_flush_resource` walks the screen's list of all contexts and reads each one's
binned scenes while their own threads build and free them: a data race in Mesa (22.3.6 here,
read from its machine code; later Mesa sources walk the list the same way). Two worker threads
rendering at once therefore crash the process now and then, with a segmentation fault inside
swrast_dri.so (docs/notes/render-crash.md). A process has a display, a screen and a context of
its own, so no other thread's context is ever in its list; holding one lock around all GL calls
instead halves the env's pixel throughput on 2 cores (docs/notes/render-crash.md, measured).

The protocol, over two pipes per process: the parent sends the pickled setup (the MjModel, the
frame size, the camera, the shared buffers' file descriptors), the child answers with its
OpenGL strings or an error; then each request is an int32 array of env indices, answered once
those envs' frames are in the shared frame buffer. The child sets each env's `qpos`,
`mocap_pos` and `mocap_quat` from the shared state and runs `mj_fwdPosition`, which gives the
same poses the env's own data holds (the env runs `mj_step1` or `mj_forward` before it
observes); with `cull`, the geoms outside the camera's view are then hidden (mvp._frustum: the
same pixels, fewer draws). With renderer "batch" the child instead poses every requested env
(`mj_kinematics`, `mj_comPos`, `mj_camlight`: what the frame needs) and draws them all in one pass
of mvp._batch_render. Closing the request pipe ends the child, and so does the parent's
death, which closes it (no parent-death signal: Linux sends that when the *thread* that started
the child ends, and an env may be made on a thread that ends before the env).

The child is `python -m mvp._render_worker`, which imports only numpy, mujoco and PyOpenGL (not
mvp.envs, torch or timm): a render process starts in well under a second.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mvp.envs.render import GL_PACKAGES, RenderBackendError, check_backend


def _shared(nbytes: int) -> tuple[int, mmap.mmap]:
    """A file descriptor of `nbytes` of anonymous shared memory (memfd; else an unlinked temp
    file) and its mapping."""
    nbytes = max(nbytes, 1)
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("mvp-render", 0)
    else:  # pragma: no cover - not Linux
        fd, path = tempfile.mkstemp(prefix="mvp-render-")
        os.unlink(path)
    os.ftruncate(fd, nbytes)
    return fd, mmap.mmap(fd, nbytes)


class RenderProcesses:
    """`workers` render processes for `num_envs` envs of `model`, frames (num_envs, H, W, 3)
    uint8 in `frames` (shared with the processes)."""

    def __init__(
        self,
        model: Any,
        num_envs: int,
        height: int,
        width: int,
        camera: str,
        workers: int,
        cull: bool = True,
        renderer: str = "mujoco",
    ):

        check_backend(os.environ.get("MUJOCO_GL"))  # (a process that cannot render: said now)
        if renderer == "batch" and os.environ.get("MUJOCO_GL", "").lower() != "egl":
            raise RenderBackendError(
                f"renderer='batch' draws through EGL, and MUJOCO_GL={os.environ.get('MUJOCO_GL')}"
                ": set MUJOCO_GL=egl (before mujoco is imported), or use renderer='mujoco'"
            )
        self.nq, self.nmocap = model.nq, model.nmocap
        self._row = model.nq + 7 * model.nmocap
        fds, maps = [], []
        try:
            for nbytes in (num_envs * self._row * 8, num_envs * height * width * 3):
                fd, mem = _shared(nbytes)
                fds.append(fd)
                maps.append(mem)
            self._maps = maps
            self.state = np.frombuffer(maps[0], np.float64, num_envs * self._row).reshape(
                num_envs, self._row
            )
            self.frames = np.frombuffer(maps[1], np.uint8, num_envs * height * width * 3).reshape(
                num_envs, height, width, 3
            )
            setup = pickle.dumps(
                {
                    "model": model,
                    "num_envs": num_envs,
                    "height": height,
                    "width": width,
                    "camera": camera,
                    "cull": cull,
                    "renderer": renderer,
                    # the most envs one request names: the env splits its envs (and any subset
                    # of them) evenly over the processes
                    "batch_envs": -(-num_envs // workers),
                }
            )
            self._procs: list[tuple[subprocess.Popen, Connection, Connection]] = []
            for _ in range(workers):
                self._procs.append(self._start(fds, setup))
            self.gl_info: dict[str, str] = {}
            for proc, _, inbox in self._procs:
                self.gl_info = self._reply(proc, inbox, "start")
        except BaseException:
            self.close()
            raise
        finally:
            for fd in fds:
                os.close(fd)

    @staticmethod
    def _start(fds: list[int], setup: bytes) -> tuple[subprocess.Popen, Connection, Connection]:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        keep = (to_child_r, from_child_w, *fds)
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "mvp._render_worker", *map(str, keep)],
                pass_fds=keep,
            )
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        outbox = Connection(to_child_w, readable=False)
        inbox = Connection(from_child_r, writable=False)
        outbox.send_bytes(setup)
        return proc, outbox, inbox

    def _reply(self, proc: subprocess.Popen, inbox: Connection, what: str) -> Any:

        try:
            kind, payload = pickle.loads(inbox.recv_bytes())
        except (EOFError, OSError):
            code = proc.wait()
            how = f"signal {-code}" if code < 0 else f"exit status {code}"
            raise RenderBackendError(
                f"a render process died ({how}) at {what}; its error, if any, is printed above"
            ) from None
        if kind == "error":
            if what == "start" and "renderer='mujoco'" not in payload:  # (not a scene refused)
                payload += (
                    f". Install {GL_PACKAGES}, or choose the other backend with MUJOCO_GL=egl / "
                    "MUJOCO_GL=osmesa."
                )
            raise RenderBackendError(payload)
        return payload

    def render(self, datas: Sequence[Any], chunks: Sequence[np.ndarray]) -> None:
        """Render the envs of chunk k on process k (into `frames`), from `datas`' state."""
        if len(chunks) > len(self._procs):
            raise ValueError("more chunks than render processes")
        nq, nm = self.nq, self.nmocap
        for ids in chunks:
            for i in ids:
                d, row = datas[i], self.state[i]
                row[:nq] = d.qpos
                if nm:
                    row[nq : nq + 3 * nm] = d.mocap_pos.ravel()
                    row[nq + 3 * nm :] = d.mocap_quat.ravel()
        for (_, outbox, _), ids in zip(self._procs, chunks, strict=False):
            with contextlib.suppress(OSError):  # a dead process: its reply says so
                outbox.send_bytes(np.asarray(ids, dtype=np.int32).tobytes())
        # Every process's reply is read before the first error is raised: one left unread
        # would be taken for the reply to the next render, and the frames read out of step.
        first: RenderBackendError | None = None
        for (proc, _, inbox), _ in zip(self._procs, chunks, strict=False):
            try:
                self._reply(proc, inbox, "render")
            except RenderBackendError as err:
                first = first or err
        if first is not None:
            raise first

    def close(self) -> None:
        for proc, outbox, inbox in getattr(self, "_procs", []):
            outbox.close()  # the child's end of input: it frees its renderer and exits
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            inbox.close()
        self._procs = []
        # The arrays view the mappings: drop them first, or mmap refuses to close.
        self.state = self.frames = None  # type: ignore[assignment]
        for mem in getattr(self, "_maps", []):
            # A frame array handed out still views it: the GC unmaps it then.
            with contextlib.suppress(BufferError):
                mem.close()
        self._maps = []
