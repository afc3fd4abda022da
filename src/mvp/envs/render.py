"""Headless rendering backends and the worker threads that step and render env slices in parallel.

MuJoCo picks its OpenGL backend from `MUJOCO_GL` when it is first imported, so the choice is made
here, before that import: EGL when Mesa's or NVIDIA's libEGL loads, else OSMesa. `import mvp.envs`
sets `MUJOCO_GL` only when the user has not.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import queue
import threading
from collections.abc import Callable, Sequence
from typing import Any

GL_PACKAGES = (
    "Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
    "(apt-get install libosmesa6)"
)


class RenderBackendError(RuntimeError):
    """No headless OpenGL backend could be loaded."""


def _loads(*names: str) -> bool:
    for name in names:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def select_backend() -> str | None:
    """The headless backend to use: `MUJOCO_GL` if set, else egl, else osmesa, else None."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return chosen.lower()
    if _loads("libEGL.so.1", ctypes.util.find_library("EGL") or "libEGL.so"):
        return "egl"
    if _loads(
        "libOSMesa.so.8", "libOSMesa.so.6", ctypes.util.find_library("OSMesa") or "libOSMesa.so"
    ):
        return "osmesa"
    return None


def configure_backend() -> str | None:
    backend = select_backend()
    if backend and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = backend
    # Mesa's llvmpipe (the CPU OpenGL of a machine without a GPU) rasterises on threads of its
    # own, shared by every context of the display (Mesa 22.3: with LP_NUM_THREADS=1, one
    # "llvmpipe-0" thread whether 2 or 4 workers render). Our workers' contexts would then queue
    # their frames to that one thread and wait on its fences: it serialises them, and it is the
    # one place where frames of two contexts meet across threads, the likeliest home of the race
    # that once killed a 64 px pixel run with SIGSEGV inside swrast_dri.so
    # (docs/notes/render-crash.md). LP_NUM_THREADS=0 rasterises each frame on the thread that
    # renders it: no shared thread, and 35-45 % more env steps per second with two workers. The
    # same fault has since recurred under LP_NUM_THREADS=0, so that thread is not the whole
    # cause (the note keeps the hunt). A user setting wins; other drivers ignore it.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    return backend


_GL_INFO: dict[str, str] = {}
NVIDIA_EGL_VENDOR = "/usr/share/glvnd/egl_vendor.d/10_nvidia.json"


def gl_info() -> dict[str, str]:
    """The OpenGL vendor, renderer and version of this process's contexts ({} before the first
    renderer is made), e.g. {"renderer": "llvmpipe (LLVM 15.0.6, 256 bits)", ...}."""
    return dict(_GL_INFO)


def _read_gl_info() -> None:
    """Read the GL strings once, with a fresh context current on this thread; warn when a
    machine with an NVIDIA driver renders on Mesa's CPU rasteriser."""
    if _GL_INFO:
        return
    try:
        from OpenGL import GL

        for key, name in (("vendor", GL.GL_VENDOR), ("renderer", GL.GL_RENDERER)):
            _GL_INFO[key] = (GL.glGetString(name) or b"").decode(errors="replace")
        _GL_INFO["version"] = (GL.glGetString(GL.GL_VERSION) or b"").decode(errors="replace")
    except Exception as err:  # PyOpenGL without a matching platform: not worth failing a run
        _GL_INFO["renderer"] = f"unknown ({type(err).__name__})"
        return
    software = "llvmpipe" in _GL_INFO["renderer"] or "softpipe" in _GL_INFO["renderer"]
    if software and os.path.exists("/proc/driver/nvidia/version"):
        import warnings

        warnings.warn(
            f"this machine has an NVIDIA driver but OpenGL renders on the CPU "
            f"({_GL_INFO['renderer']}): glvnd found no NVIDIA EGL vendor file. Point "
            f"__EGL_VENDOR_LIBRARY_FILENAMES at it (e.g. {NVIDIA_EGL_VENDOR}, shipped with the "
            "driver's libEGL_nvidia) and choose the GPU with MUJOCO_EGL_DEVICE_ID=N.",
            stacklevel=3,
        )


def make_renderer(model: Any, height: int, width: int) -> Any:
    """A `mujoco.Renderer`, or a RenderBackendError that names the system packages to install."""
    import mujoco

    backend = os.environ.get("MUJOCO_GL")
    if backend is None:
        raise RenderBackendError(
            f"no headless OpenGL backend found: install {GL_PACKAGES}, then set MUJOCO_GL=egl or "
            "MUJOCO_GL=osmesa (before mujoco is imported)"
        )
    if backend == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # GLFW needs a window system; without one, worker threads creating contexts together
        # have deadlocked in MuJoCo's context creation instead of failing.
        raise RenderBackendError(
            "MUJOCO_GL=glfw needs a display (DISPLAY or WAYLAND_DISPLAY is not set): on a "
            "headless machine set MUJOCO_GL=egl (or osmesa), or unset it to let mvp choose"
        )
    _bind_backend(backend)
    # Load torch's compiler stack (torch._dynamo, which loads triton and the CUDA bindings) before
    # the first GL context: imported later, beside a live EGL context, it crashes the process
    # (segmentation fault), and torch imports it lazily, e.g. when an optimiser is made.
    import torch._dynamo  # noqa: F401

    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as err:  # the GL stack reports failures with assorted exception types
        raise RenderBackendError(
            f"could not create a {backend} OpenGL context ({type(err).__name__}: {err}). Install "
            f"{GL_PACKAGES}, or choose the other backend with MUJOCO_GL=egl / MUJOCO_GL=osmesa."
        ) from err
    _read_gl_info()  # the new context is current on this thread
    return renderer


def _bind_backend(backend: str) -> None:
    # MuJoCo binds its GL context class when first imported; if that happened before MUJOCO_GL was
    # set (mujoco imported before mvp), it bound GLFW, which needs a display. Rebind it here.
    from mujoco.rendering.classic import gl_context

    module = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}.get(backend)
    current = getattr(gl_context, "GLContext", None)
    if module and (current is None or not current.__module__.startswith(module)):
        import importlib

        gl_context.GLContext = importlib.import_module(module).GLContext


class WorkerPool:
    """K persistent threads; `run(fn, chunks)` calls `fn(worker, chunk)` with chunk k on worker k.

    A fixed chunk-to-thread assignment gives every worker its own OpenGL contexts (they are bound to
    the thread that made them). MuJoCo releases the GIL in mj_step and in rendering, so the threads
    run in parallel.
    """

    def __init__(self, num_workers: int):
        self.num_workers = num_workers
        self.local: list[dict[str, Any]] = [{} for _ in range(num_workers)]
        self._inbox: list[queue.Queue] = [queue.Queue() for _ in range(num_workers)]
        self._done: queue.Queue = queue.Queue()
        self._threads = [
            threading.Thread(target=self._loop, args=(k,), daemon=True, name=f"mvp-worker-{k}")
            for k in range(num_workers)
        ]
        for t in self._threads:
            t.start()

    def _loop(self, k: int) -> None:
        while True:
            job = self._inbox[k].get()
            if job is None:
                # GL contexts must be released by the thread that made them.
                for value in self.local[k].values():
                    if hasattr(value, "close"):
                        value.close()
                self.local[k].clear()
                return
            fn, chunk = job
            try:
                fn(self.local[k], chunk)
                self._done.put(None)
            except BaseException as err:  # re-raised in the caller's thread
                self._done.put(err)

    def run(self, fn: Callable[[dict[str, Any], Any], None], chunks: Sequence[Any]) -> None:
        if len(chunks) > self.num_workers:
            raise ValueError("more chunks than workers")
        for k, chunk in enumerate(chunks):
            self._inbox[k].put((fn, chunk))
        errors = [self._done.get() for _ in chunks]
        for err in errors:
            if err is not None:
                raise err

    def close(self, wait: bool = True) -> None:
        """Stop the workers; `wait=False` (from a finaliser) does not join them."""
        if not self._threads:
            return
        for q in self._inbox:
            q.put(None)
        if wait:
            for t in self._threads:
                t.join()
        self._threads = []
