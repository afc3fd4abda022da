"""Headless rendering backends and the worker threads that step and render env slices in parallel.

MuJoCo picks its OpenGL backend from `MUJOCO_GL` when it is first imported, so the choice is made
here, before that import: EGL when Mesa's or NVIDIA's libEGL loads, else OSMesa. `import mvp.envs`
sets `MUJOCO_GL` only when the user has not.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import importlib
import os
import queue
import threading
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from mvp._render_worker import gl_strings
from mvp.errors import UserError

GL_PACKAGES = (
    "Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
    "(apt-get install libosmesa6)"
)


class RenderBackendError(UserError, RuntimeError):
    """No headless OpenGL backend could be loaded."""


BACKENDS = ("egl", "osmesa", "glfw", "glx")
"""The MUJOCO_GL values MuJoCo takes on Linux (headless: egl, osmesa; with a display: glfw,
glx); MuJoCo's aliases for its default (enable, on, true, 1) and for none (disable, off, false,
0) are taken too."""
_ALIASES = ("", "enable", "enabled", "on", "true", "1", "disable", "disabled", "off", "false", "0")


def check_backend(backend: str | None) -> None:
    """Refuse, before any GL work, a backend that cannot render here: none found, a value
    MuJoCo does not know, or glfw without a display."""
    if backend is None:
        raise RenderBackendError(
            f"no headless OpenGL backend found: install {GL_PACKAGES}, then set MUJOCO_GL=egl or "
            "MUJOCO_GL=osmesa (before mujoco is imported)"
        )
    if backend.lower().strip() not in (*BACKENDS, *_ALIASES):
        raise RenderBackendError(
            f"MUJOCO_GL={backend!r} is not a MuJoCo rendering backend: use egl or osmesa "
            "(headless), glfw or glx (with a display), or unset it to let mvp choose"
        )
    if backend == "glfw" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # GLFW needs a window system; without one, worker threads creating contexts together
        # have deadlocked in MuJoCo's context creation instead of failing.
        raise RenderBackendError(
            "MUJOCO_GL=glfw needs a display (DISPLAY or WAYLAND_DISPLAY is not set): on a "
            "headless machine set MUJOCO_GL=egl (or osmesa), or unset it to let mvp choose"
        )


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
    """Choose the backend before mujoco is first imported (`import mvp.envs` calls it). A
    MUJOCO_GL that MuJoCo would refuse at its import is refused here, in one line."""
    user = os.environ.get("MUJOCO_GL")
    if user is not None and user.lower().strip() not in (*BACKENDS, *_ALIASES):
        check_backend(user)
    backend = select_backend()
    if backend and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = backend
    # Mesa's llvmpipe (the CPU OpenGL of a machine without a GPU) rasterises on threads of its
    # own, shared by every context of the process's display. LP_NUM_THREADS=0 rasterises each
    # frame on the thread (or render process) that renders it: 35-45 % more env steps per second
    # with two workers than one shared "llvmpipe-0" thread. (The crash once blamed on that
    # thread is a race between contexts of one process: `serialises_gl`.) A user setting wins;
    # other drivers ignore it.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    return backend


_GL_INFO: dict[str, str] = {}
NVIDIA_EGL_VENDOR = "/usr/share/glvnd/egl_vendor.d/10_nvidia.json"


def gl_info() -> dict[str, str]:
    """The OpenGL vendor, renderer and version of this process's contexts ({} before the first
    renderer is made), e.g. {"renderer": "llvmpipe (LLVM 15.0.6, 256 bits)", ...}."""
    return dict(_GL_INFO)


RENDER_WORKERS = ("processes", "threads")


def render_workers() -> str:
    """Where a batched env renders its wrist frames: `MVP_RENDER_WORKERS`, "processes" (the
    default: mvp.envs.render_proc says why) or "threads" (the env's worker threads, one GL
    context each; on Mesa's llvmpipe they race, see `serialises_gl`)."""
    chosen = os.environ.get("MVP_RENDER_WORKERS", "processes").strip() or "processes"
    if chosen not in RENDER_WORKERS:
        raise RenderBackendError(
            f"MVP_RENDER_WORKERS={chosen!r}: use one of {', '.join(RENDER_WORKERS)}"
        )
    return chosen


def _read_gl_info() -> None:
    """Read the GL strings once, with a fresh context current on this thread."""
    if not _GL_INFO:
        note_gl_info(gl_strings())


def note_gl_info(info: dict[str, str]) -> None:
    """Record this process's GL strings (read here or by a render process, mvp.envs.render_proc)
    if none are yet; warn when a machine with an NVIDIA driver renders on Mesa's CPU rasteriser."""
    if _GL_INFO:
        return
    _GL_INFO.update(info)
    renderer = _GL_INFO.get("renderer", "")
    software = "llvmpipe" in renderer or "softpipe" in renderer
    if software and os.path.exists("/proc/driver/nvidia/version"):
        warnings.warn(
            f"this machine has an NVIDIA driver but OpenGL renders on the CPU "
            f"({renderer}): glvnd found no NVIDIA EGL vendor file. Point "
            f"__EGL_VENDOR_LIBRARY_FILENAMES at it (e.g. {NVIDIA_EGL_VENDOR}, shipped with the "
            "driver's libEGL_nvidia) and choose the GPU with MUJOCO_EGL_DEVICE_ID=N.",
            stacklevel=3,
        )


GL_LOCK = threading.RLock()
"""Held around every OpenGL call of a renderer where contexts of different threads must not work
at once (see `Renderer`)."""


def serialises_gl() -> bool:
    """Whether the renderers' GL calls take GL_LOCK: `MVP_GL_LOCK=1` / `0` decides; by default
    on Mesa's CPU rasterisers (llvmpipe, softpipe) and while the driver is not known yet.

    Mesa's llvmpipe keeps one screen for all the contexts of a process, and whenever a context
    maps a resource (mjr_readPixels does, every frame) `llvmpipe_flush_resource` reads the
    binned scenes of *every* context of the screen while their own threads build and free them:
    a data race in Mesa, the segmentation fault in swrast_dri.so of docs/notes/render-crash.md.
    Batched envs therefore render in processes of their own (mvp.envs.render_proc); renderers
    of one process that threads use at once (MVP_RENDER_WORKERS=threads) take this lock, which
    removes the race at the cost of rendering one frame at a time. GPU drivers go without it."""
    setting = os.environ.get("MVP_GL_LOCK", "").strip()
    if setting in ("0", "1"):
        return setting == "1"
    if setting:
        raise RenderBackendError(f"MVP_GL_LOCK={setting!r}: use 1 (serialise GL calls) or 0")
    renderer = _GL_INFO.get("renderer", "")
    return not renderer or "llvmpipe" in renderer or "softpipe" in renderer


class Renderer:
    """A `mujoco.Renderer` whose OpenGL work (render, close) holds GL_LOCK where `serialises_gl`;
    `update_scene` (mjv_updateScene, CPU only) does not. Other attributes are the inner
    renderer's."""

    def __init__(self, inner: Any, lock: Any):
        self._inner, self._lock = inner, lock

    def update_scene(self, data: Any, camera: Any = -1) -> None:
        self._inner.update_scene(data, camera=camera)

    def render(self, out: Any = None) -> Any:
        with self._lock:
            return self._inner.render(out=out)

    def close(self) -> None:
        with self._lock:
            self._inner.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def make_renderer(model: Any, height: int, width: int) -> Renderer:
    """A `Renderer`, or a RenderBackendError that names the system packages to install."""
    import mujoco  # after MUJOCO_GL is checked: MuJoCo binds its GL backend at import

    backend = os.environ.get("MUJOCO_GL")
    check_backend(backend)
    assert backend is not None
    _bind_backend(backend)
    # Load torch's compiler stack (torch._dynamo, which loads triton and the CUDA bindings) before
    # the first GL context: imported later, beside a live EGL context, it crashes the process
    # (segmentation fault), and torch imports it lazily, e.g. when an optimiser is made.
    import torch._dynamo  # noqa: F401

    # A new context uploads the model's textures and meshes (resource maps): under the lock
    # whenever the driver may need it, which before the first context is not known yet.
    with GL_LOCK if serialises_gl() else contextlib.nullcontext():
        try:
            inner = mujoco.Renderer(model, height, width)
        except Exception as err:  # the GL stack reports failures with assorted exception types
            raise RenderBackendError(
                f"could not create a {backend} OpenGL context ({type(err).__name__}: {err}). "
                f"Install {GL_PACKAGES}, or choose the other backend with MUJOCO_GL=egl / "
                "MUJOCO_GL=osmesa."
            ) from err
        _read_gl_info()  # the new context is current on this thread
    return Renderer(inner, GL_LOCK if serialises_gl() else contextlib.nullcontext())


def _bind_backend(backend: str) -> None:
    # MuJoCo binds its GL context class when first imported; if that happened before MUJOCO_GL was
    # set (mujoco imported before mvp), it bound GLFW, which needs a display. Rebind it here.
    from mujoco.rendering.classic import gl_context

    module = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}.get(backend)
    current = getattr(gl_context, "GLContext", None)
    if module and (current is None or not current.__module__.startswith(module)):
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
