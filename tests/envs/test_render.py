"""Headless rendering: backend choice, the error that names the packages to install, the wrist
camera behind the pixel observations, and the worker pool."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time

import mujoco
import numpy as np
import pytest

from mvp.envs import TASKS, PixMCEnv, render
from mvp.envs.render import (
    RenderBackendError,
    WorkerPool,
    configure_backend,
    make_renderer,
    select_backend,
)

TINY = "<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>"


def test_no_backend_names_the_packages(monkeypatch) -> None:
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    model = mujoco.MjModel.from_xml_string(TINY)
    with pytest.raises(RenderBackendError) as err:
        make_renderer(model, 32, 32)
    message = str(err.value)
    assert "libegl1" in message or "osmesa" in message
    assert "MUJOCO_GL" in message


def test_glfw_without_a_display_is_refused_not_left_to_hang(monkeypatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    model = mujoco.MjModel.from_xml_string(TINY)
    with pytest.raises(RenderBackendError, match="glfw needs a display.*MUJOCO_GL=egl"):
        make_renderer(model, 32, 32)


def test_backend_setup_errors_are_one_line_from_the_command(capsys) -> None:
    """A MUJOCO_GL value MuJoCo refuses at its import, and glfw without a display in the render
    processes (the default workers), each one line with the fix."""
    env = {**os.environ, "MUJOCO_GL": "foo"}
    out = subprocess.run(
        [sys.executable, "-m", "mvp.cli", "tasks"], env=env, capture_output=True, text=True
    )
    assert out.returncode == 1 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "MUJOCO_GL='foo' is not a MuJoCo rendering backend: use egl or osmesa" in out.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = (
        "from mvp.envs import PixMCEnv; PixMCEnv('FrankaReach', 1, obs=('pixels',)).render_wrist()"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env | {"MUJOCO_GL": "glfw"},
        capture_output=True,
        text=True,
    )
    assert "MUJOCO_GL=glfw needs a display" in out.stderr


def test_user_backend_choice_wins(monkeypatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "OSMesa")
    assert select_backend() == "osmesa"
    assert configure_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "OSMesa"  # left as the user wrote it


@pytest.mark.parametrize("task", list(TASKS))
def test_pixels_are_each_envs_wrist_camera(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=2, obs=("pixels", "proprio", "state"), image_size=32)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    obs, *_ = env.step(rng.uniform(-1, 1, (2, env.action_dim)))
    frames = [env.render_camera(i, "wrist", (32, 32)) for i in range(2)]
    assert not np.array_equal(frames[0], frames[1])
    for i, frame in enumerate(frames):
        assert frame.shape == (32, 32, 3) and frame.dtype == np.uint8
        np.testing.assert_array_equal(obs["pixels"][i].permute(1, 2, 0).numpy(), frame)
    third = env.render_camera(0, "third", (48, 64))
    assert third.shape == (48, 64, 3) and third.dtype == np.uint8 and third.std() > 1


def test_worker_pool() -> None:
    pool = WorkerPool(2)
    try:
        seen: dict[int, str] = {}

        def record(local: dict, chunk: list[int]) -> None:
            local["calls"] = local.get("calls", 0) + 1
            for i in chunk:
                seen[i] = threading.current_thread().name

        pool.run(record, [[0, 1], [2]])
        pool.run(record, [[3]])
        assert seen[0] == seen[1] == seen[3] != seen[2]  # chunk k always runs on worker k
        assert [local["calls"] for local in pool.local] == [2, 1]

        def fail(local: dict, chunk: list[int]) -> None:
            raise ZeroDivisionError(chunk)

        with pytest.raises(ZeroDivisionError):
            pool.run(fail, [[0], [1]])
        pool.run(record, [[4], [5]])  # still usable after an error
        assert 4 in seen and 5 in seen
        with pytest.raises(ValueError, match="chunks"):
            pool.run(record, [[0], [1], [2]])
    finally:
        pool.close()
    pool.close()  # idempotent


def test_an_optimiser_after_rendering_does_not_crash() -> None:
    """torch imports its compiler stack lazily (here: when Adam is made); imported beside a live
    EGL context it crashed the process, so the renderer loads it first. A fresh interpreter,
    since the crash needs the first import to come after the first context."""
    script = textwrap.dedent(
        f"""
        import torch
        from mvp.envs import PixMCEnv
        with PixMCEnv({next(iter(TASKS))!r}, 1, obs=("pixels",), image_size=16) as env:
            env.step(torch.zeros(1, env.action_dim))
        torch.optim.Adam(torch.nn.Linear(2, 2).parameters())
        print("made", flush=True)
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "made", proc.stderr[-2000:]


def test_render_workers_rasterise_on_their_own_threads_under_stress() -> None:
    """Four render workers, each with its own context, render concurrently through many resets
    and a context made and closed beside them, in a fresh process (the backend is chosen at
    import): no llvmpipe rasterizer thread is shared by the contexts (LP_NUM_THREADS=0), and the
    process ends cleanly. A crash in the GL stack would kill the child, not the test run."""
    code = textwrap.dedent(
        """
        import os, numpy as np
        os.environ.pop("LP_NUM_THREADS", None)
        from mvp.envs import PixMCEnv
        from mvp.envs.render import make_renderer
        assert os.environ["LP_NUM_THREADS"] == "0"
        rng = np.random.default_rng(0)
        with PixMCEnv("FrankaReach", 16, obs=("pixels",), image_size=32, num_workers=4) as env:
            env.reset(seed=0)
            action = np.zeros((16, env.action_dim))
            for step in range(150):
                action = np.clip(0.9 * action + 0.5 * rng.standard_normal(action.shape), -1, 1)
                env.step(action)
                if step % 30 == 0:  # a context made and freed while the workers' live on
                    r = make_renderer(env.model, 32, 32)
                    r.update_scene(env.datas[0], camera="wrist")
                    r.render()
                    r.close()
                if step % 10 == 0:
                    env.reset(seed=step)
            tasks = os.listdir("/proc/self/task")
            names = [open(f"/proc/self/task/{t}/comm").read() for t in tasks]
        assert not [n for n in names if n.startswith("llvmpipe")], names
        print("ok")
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
    env["MVP_RENDER_WORKERS"] = "threads"  # the in-process renderers (processes have their own)
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]


def test_the_gl_renderer_is_known_once_a_frame_is_rendered(shared_env, monkeypatch) -> None:
    env = shared_env("FrankaReach", num_envs=2, obs=("pixels",), image_size=16)
    env.reset(seed=0)
    info = render.gl_info()
    assert env.gl_renderer == info["renderer"] and info["renderer"]
    assert info["vendor"] and info["version"]
    # An NVIDIA machine whose EGL falls back to Mesa's CPU rasteriser is told how to fix it.
    monkeypatch.setattr(render, "_GL_INFO", {})
    monkeypatch.setattr(render.os.path, "exists", lambda p: p == "/proc/driver/nvidia/version")
    monkeypatch.setattr("OpenGL.GL.glGetString", lambda name: b"llvmpipe (LLVM 15.0.6)")
    with pytest.warns(UserWarning, match="__EGL_VENDOR_LIBRARY_FILENAMES"):
        render._read_gl_info()
    # So is one whose render processes report Mesa's rasteriser (the strings come from them).
    monkeypatch.setattr(render, "_GL_INFO", {})
    with pytest.warns(UserWarning, match="__EGL_VENDOR_LIBRARY_FILENAMES"):
        render.note_gl_info({"vendor": "Mesa", "renderer": "llvmpipe (LLVM 15.0.6, 256 bits)"})


def test_frames_are_the_same_whatever_the_worker_count() -> None:
    """Each env renders on whichever worker thread holds its chunk: the frames and the states
    must not depend on how many there are."""
    frames, states = [], []
    for workers in (1, 3):
        with PixMCEnv(
            "KukaPick", 5, obs=("pixels", "state"), image_size=32, num_workers=workers
        ) as env:
            assert env.num_workers == workers
            env.reset(seed=2)
            actions = np.random.default_rng(0).uniform(-1, 1, (4, 5, env.action_dim))
            for a in actions:
                obs, *_ = env.step(a)
            frames.append(obs["pixels"].numpy())
            states.append(obs["state"].numpy())
    np.testing.assert_array_equal(frames[0], frames[1])
    np.testing.assert_array_equal(states[0], states[1])


def test_render_processes_give_the_threads_frames(monkeypatch, pixel_frames) -> None:
    """The default render workers are processes, each with its own GL stack (Mesa's llvmpipe
    races between the contexts of one process: render.serialises_gl). Their frames are the
    in-process renderers' through steps and resets, and no thread here holds an env's context."""
    frames = {}
    for mode in ("threads", "processes"):
        monkeypatch.setenv("MVP_RENDER_WORKERS", mode)
        with PixMCEnv("FrankaCabinet", 3, obs=("pixels",), image_size=16, num_workers=2) as env:
            frames[mode] = pixel_frames(env, 4, reset_at={1: 5})
            if mode == "processes":
                assert all(not local for local in env._pool.local)  # no renderer on a thread
                pids = [p.pid for p, _, _ in env._render_procs._procs]
                assert len(pids) == 2 and os.getpid() not in pids
    assert frames["processes"].std() > 1
    np.testing.assert_array_equal(frames["threads"], frames["processes"])


def test_a_render_process_that_dies_is_a_clear_error(monkeypatch) -> None:
    monkeypatch.delenv("MVP_RENDER_WORKERS", raising=False)
    with PixMCEnv("FrankaReach", 2, obs=("pixels",), image_size=16, num_workers=2) as env:
        env.reset(seed=0)
        proc = env._render_procs._procs[1][0]
        proc.kill()
        proc.wait()
        with pytest.raises(RenderBackendError, match=r"a render process died \(signal 9\)"):
            env.step(np.zeros((2, env.action_dim)))


def test_a_render_error_leaves_no_reply_unread(monkeypatch) -> None:
    # The first process dies, the second draws: the error is raised once the second has
    # answered too, so no reply waits to be taken for the answer to a later request.
    monkeypatch.delenv("MVP_RENDER_WORKERS", raising=False)
    with PixMCEnv("FrankaReach", 2, obs=("pixels",), image_size=16, num_workers=2) as env:
        env.reset(seed=0)
        procs = env._render_procs
        dead = procs._procs[0][0]
        dead.kill()
        dead.wait()
        with pytest.raises(RenderBackendError, match=r"a render process died \(signal 9\)"):
            procs.render(env.datas, [np.array([0]), np.array([1])])
        assert not procs._procs[1][2].poll(1.0)


def test_render_settings_are_checked(monkeypatch) -> None:
    monkeypatch.setenv("MVP_RENDER_WORKERS", "gpu")
    with pytest.raises(RenderBackendError, match="use one of processes, threads"):
        render.render_workers()
    monkeypatch.setenv("MVP_GL_LOCK", "maybe")
    with pytest.raises(RenderBackendError, match="MVP_GL_LOCK='maybe': use 1"):
        render.serialises_gl()
    monkeypatch.delenv("MVP_GL_LOCK")
    monkeypatch.setattr(render, "_GL_INFO", {"renderer": "llvmpipe (LLVM 15.0.6, 256 bits)"})
    assert render.serialises_gl()
    monkeypatch.setattr(render, "_GL_INFO", {"renderer": "NVIDIA H100/PCIe/SSE2"})
    assert not render.serialises_gl()


def test_the_gl_lock_keeps_other_threads_out_of_a_renderers_gl_work() -> None:
    def free() -> bool:  # can another thread take the lock now?
        got: list[bool] = []

        def take() -> None:
            got.append(render.GL_LOCK.acquire(blocking=False))
            if got[0]:
                render.GL_LOCK.release()

        t = threading.Thread(target=take)
        t.start()
        t.join()
        return got[0]

    class Inner:  # stands in for mujoco.Renderer: notes, in each call, whether the lock is free
        def __init__(self) -> None:
            self.free: list[bool] = []

        def update_scene(self, data: object, camera: object) -> None:
            self.free.append(free())

        def render(self, out: object = None) -> None:
            self.free.append(free())

        def close(self) -> None:
            self.free.append(free())

    inner = Inner()
    renderer = render.Renderer(inner, render.GL_LOCK)
    renderer.update_scene(None, camera="wrist")
    renderer.render()
    renderer.close()
    assert inner.free == [True, False, False]  # update_scene is CPU work: left unlocked


def test_render_processes_end_with_the_process_that_made_them() -> None:
    """A process killed without closing its env leaves no render process behind: their request
    pipe closes with it."""
    code = textwrap.dedent(
        """
        import os, numpy as np
        from mvp.envs import PixMCEnv
        env = PixMCEnv("FrankaReach", 2, obs=("pixels",), image_size=16, num_workers=2)
        env.step(np.zeros((2, env.action_dim)))
        print(*[p.pid for p, _, _ in env._render_procs._procs], flush=True)
        os._exit(0)  # no close, no finalisers
        """
    )
    env = {**os.environ, "MVP_RENDER_WORKERS": "processes"}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env
    )
    pids = [int(p) for p in proc.stdout.split()]
    assert len(pids) == 2, proc.stderr[-2000:]

    def running(pid: int) -> bool:  # a zombie (exited, not yet reaped by init) has ended
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(running(p) for p in pids):
        time.sleep(0.1)
    alive = [p for p in pids if running(p)]
    assert not alive, f"render processes {alive} outlived their env's process"


@pytest.mark.parametrize("task", list(TASKS))
def test_culling_hides_what_the_wrist_camera_cannot_see_and_no_pixel_changes(task: str) -> None:
    """Frustum culling (mvp._frustum) hides the geoms whose bounding sphere is outside the wrist
    camera's view: at reset and mid-episode, at 64 and 224 px, the frame is bit-identical to
    the one drawn with every geom, and fewer geoms are drawn."""
    import copy

    from mvp._frustum import HIDDEN_GROUP, FrustumCuller

    with PixMCEnv(task, 2, obs=("state",), seed=4) as env:
        env.reset(seed=4)
        datas = [mujoco.MjData(env.model) for _ in range(2)]
        for d, own in zip(datas, env.datas, strict=True):  # the reset pose
            mujoco.mj_copyData(d, env.model, own)
        for a in np.random.default_rng(1).uniform(-1, 1, (25, 2, env.action_dim)):
            env.step(a)
        datas += env.datas  # and 25 steps later
        for size in (64, 224):
            model = copy.copy(env.model)
            culler = FrustumCuller(model, "wrist", size, size)
            assert culler.enabled
            plain = make_renderer(env.model, size, size)
            culled = make_renderer(model, size, size)
            try:
                for d in datas:
                    plain.update_scene(d, camera="wrist")
                    want = plain.render().copy()
                    hidden = culler.cull(d)
                    culled.update_scene(d, camera="wrist")
                    assert culled.scene.ngeom < plain.scene.ngeom  # fewer draws
                    assert (model.geom_group == HIDDEN_GROUP).sum() == (~hidden).sum()
                    np.testing.assert_array_equal(culled.render(), want)
            finally:
                plain.close()
                culled.close()


def test_culled_env_frames_are_the_unculled_ones_on_processes_and_threads(
    monkeypatch, pixel_frames
) -> None:
    frames = {}
    for mode, cull in (("processes", False), ("processes", True), ("threads", True)):
        monkeypatch.setenv("MVP_RENDER_WORKERS", mode)
        with PixMCEnv(
            "KukaReach", 3, obs=("pixels",), image_size=32, num_workers=2, cull=cull
        ) as env:
            frames[(mode, cull)] = pixel_frames(env, 3)
            assert np.all(env.model.geom_group < 5)  # the env's own model is left as it was
    reference = frames[("processes", False)]
    assert reference.std() > 1
    for key, got in frames.items():
        np.testing.assert_array_equal(got, reference, err_msg=str(key))


def test_culling_stands_aside_where_unseen_geoms_can_change_pixels() -> None:
    from mvp._frustum import FrustumCuller

    xml = """<mujoco><visual><quality shadowsize="1024"/></visual><worldbody>
      <light pos="0 0 3" castshadow="true"/><camera name="c" pos="0 0 2"/>
      <geom size="0.1"/><geom pos="5 0 0" size="0.1"/></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    assert not FrustumCuller(model, "c", 32, 32).enabled  # a shadow from out of view
    model = mujoco.MjModel.from_xml_string(xml.replace('castshadow="true"', 'castshadow="false"'))
    culler = FrustumCuller(model, "c", 32, 32)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert culler.enabled and culler.cull(data).tolist() == [True, False]
    with pytest.raises(ValueError, match="no camera named 'wrist'"):
        FrustumCuller(model, "wrist", 32, 32)
