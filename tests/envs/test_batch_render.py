"""The batched renderer (mvp._batch_render, `PixMCEnv(renderer="batch")`): the frames check
against MuJoCo's own renderer on every task, its env path, and the scenes it refuses."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from mvp.envs import TASKS, PixMCEnv
from mvp.envs.render import RenderBackendError, make_renderer

moderngl = pytest.importorskip("moderngl")


def _egl_or_skip() -> None:
    import os

    if os.environ.get("MUJOCO_GL", "").lower() != "egl":
        pytest.skip(
            f"the batched renderer draws through EGL; MUJOCO_GL={os.environ.get('MUJOCO_GL')}"
        )


MAX_MEAN_DIFF = 3.0
"""The frames check: the largest mean absolute difference (in 0-255 units) a batched frame may
have from MuJoCo's, per frame (the throughput issue's bound; measured: well under 0.1)."""


@pytest.mark.parametrize("task", list(TASKS))
def test_batched_frames_are_mujocos_on_every_task(task: str) -> None:
    """At reset and mid-episode, at 64 and 224 px, each env's frame from one batched pass is
    MuJoCo's frame of that env: a mean absolute difference far below 3/255, and at 64 px
    almost every pixel the same."""
    _egl_or_skip()
    from mvp._batch_render import BatchRenderer

    n = 3
    with PixMCEnv(task, n, obs=("state",), seed=4) as env:
        env.reset(seed=4)
        datas = [mujoco.MjData(env.model) for _ in range(n)]
        for d, own in zip(datas, env.datas, strict=True):  # the reset pose
            mujoco.mj_copyData(d, env.model, own)
        for a in np.random.default_rng(1).uniform(-1, 1, (25, n, env.action_dim)):
            env.step(a)
        datas += env.datas  # and 25 steps later
        for size in (64, 224):
            ref = make_renderer(env.model, size, size)
            batch = BatchRenderer(env.model, "wrist", size, size, len(datas))
            try:
                want = []
                for slot, d in enumerate(datas):
                    ref.update_scene(d, camera="wrist")
                    want.append(ref.render().copy())
                    batch.pose(d, slot)
                got = batch.render(np.arange(len(datas)))
            finally:
                ref.close()
                batch.close()
            want = np.array(want)
            assert got.shape == want.shape and want.std() > 5
            diff = np.abs(got.astype(int) - want.astype(int))
            per_frame = diff.mean(axis=(1, 2, 3))
            assert per_frame.max() < MAX_MEAN_DIFF / 10, (size, per_frame)
            if size == 64:
                assert (diff.max(-1) > 1).mean() < 0.005, (size, (diff.max(-1) > 1).mean())


def test_batched_env_frames_follow_each_env_and_match_mujocos(pixel_frames) -> None:
    """`PixMCEnv(renderer="batch")`: the render processes draw every env of their slice in one
    pass; the observations are the mujoco renderer's, frame for frame, through resets."""
    _egl_or_skip()
    frames = {}
    for renderer in ("mujoco", "batch"):
        with PixMCEnv(
            "KukaReach", 5, obs=("pixels",), image_size=32, num_workers=2, renderer=renderer
        ) as env:
            frames[renderer] = pixel_frames(env, 4).astype(int)
            assert env.renderer == renderer
    want, got = frames["mujoco"], frames["batch"]
    assert want.std() > 1
    assert np.abs(got - want).mean(axis=(2, 3, 4)).max() < 0.3
    # each env's own camera: frames of different envs differ as the mujoco renderer's do
    assert np.abs(got[:, 0] - got[:, 1]).mean() > 1


def test_renderer_choices_are_checked(monkeypatch) -> None:
    with pytest.raises(ValueError, match="unknown renderer 'fast'; choose one of mujoco, batch"):
        PixMCEnv("FrankaReach", 1, obs=("pixels",), renderer="fast")
    monkeypatch.setenv("MVP_RENDER_WORKERS", "threads")
    with (
        PixMCEnv("FrankaReach", 1, obs=("pixels",), image_size=16, renderer="batch") as env,
        pytest.raises(RenderBackendError, match="renderer='batch' draws in render processes"),
    ):
        env.render_wrist()
    monkeypatch.setenv("MVP_RENDER_WORKERS", "processes")
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    with (
        PixMCEnv("FrankaReach", 1, obs=("pixels",), image_size=16, renderer="batch") as env,
        pytest.raises(
            RenderBackendError, match="renderer='batch' draws through EGL.*MUJOCO_GL=egl"
        ),
    ):
        env.render_wrist()


def test_scenes_it_cannot_draw_the_same_are_refused() -> None:
    """Shadows, reflections, multisampling, transparency and geom types it does not tessellate
    are refused by name (renderer='mujoco' draws them), never drawn differently."""
    _egl_or_skip()
    from mvp._batch_render import BatchRenderer, UnsupportedScene

    def model(body: str, visual: str = '<quality offsamples="0"/>', asset: str = "") -> object:
        return mujoco.MjModel.from_xml_string(
            f"<mujoco><visual>{visual}</visual><asset>{asset}</asset><worldbody>"
            f'<camera name="c" pos="0 0 2"/>{body}</worldbody></mujoco>'
        )

    ok = model('<light pos="0 0 3" castshadow="false"/><geom size="0.1"/>')
    BatchRenderer(ok, "c", 16, 16, 2).close()
    cases = {
        "shadows": model(
            '<light pos="0 0 3"/><geom size="0.1"/>',
            '<quality offsamples="0" shadowsize="1024"/>',
        ),
        "multisampling": model('<geom size="0.1"/>', '<quality offsamples="4"/>'),
        "reflections": model(
            '<geom type="plane" size="1 1 0.1" material="m"/>',
            asset='<material name="m" reflectance="0.5"/>',
        ),
        "transparent": model('<geom size="0.1" rgba="1 0 0 0.5"/>'),
        "mjGEOM_CAPSULE": model('<geom type="capsule" size="0.1 0.2"/>'),
        "orthographic": mujoco.MjModel.from_xml_string(
            '<mujoco><visual><quality offsamples="0"/></visual><worldbody>'
            '<camera name="c" pos="0 0 2" projection="orthographic" fovy="1"/>'
            '<geom size="0.1"/></worldbody></mujoco>'
        ),
    }
    for what, m in cases.items():
        with pytest.raises(UnsupportedScene, match=f"{what}.*renderer='mujoco'"):
            BatchRenderer(m, "c", 16, 16, 2)


def test_auto_takes_the_batched_renderer_where_it_can_and_says_why_not(monkeypatch) -> None:
    _egl_or_skip()
    with PixMCEnv("FrankaReach", 2, obs=("pixels",), image_size=16, renderer="auto") as env:
        assert env.renderer_used is None  # nothing drawn yet
        env.reset(seed=0)
        assert env.renderer_used == "batch" and env.renderer_note == ""
    # the full visual mode draws shadows: MuJoCo's renderer, and why
    with PixMCEnv(
        "FrankaReach", 1, obs=("pixels",), image_size=16, renderer="auto", visual="full"
    ) as env:
        env.reset(seed=0)
        assert env.renderer_used == "mujoco" and "shadows" in env.renderer_note
    monkeypatch.setenv("MVP_RENDER_WORKERS", "threads")
    with PixMCEnv("FrankaReach", 1, obs=("pixels",), image_size=16, renderer="auto") as env:
        env.reset(seed=0)
        assert env.renderer_used == "mujoco" and "threads" in env.renderer_note


def test_a_training_run_with_the_batched_renderer_says_so_and_resumes_under_the_other(
    tmp_path,
) -> None:
    """A resume may change the renderer (`--renderer batch`): it reaches the run's env and its
    summary."""
    _egl_or_skip()
    import dataclasses

    from mvp.rl.config import TrainConfig
    from mvp.rl.runner import train

    cfg = TrainConfig(
        task="FrankaReach",
        obs="pixels",
        encoder="vit_tiny_patch16.random",
        image_size=32,
        num_envs=4,
        iterations=1,
        run_dir=str(tmp_path),
        progress=False,
        tensorboard=False,
        ppo=dataclasses.replace(TrainConfig().ppo, num_steps=4),
    )
    assert train(cfg)["renderer"] == "mujoco"
    resumed = TrainConfig(resume=str(tmp_path), iterations=2, renderer="batch", progress=False)
    assert train(resumed)["renderer"] == "batch"
    back = TrainConfig(resume=str(tmp_path), iterations=3, renderer="mujoco", progress=False)
    summary = train(back)  # and back to MuJoCo's: the way out where the batched one fails
    assert summary["iterations"] == 3 and summary["renderer"] == "mujoco"
    # an evaluation draws as the run does, or as it is told; its file says which drew
    from mvp.rl.evaluate import evaluate

    assert evaluate(str(tmp_path), 4, 4, video_episodes=0)["renderer"] == "mujoco"
    told = evaluate(str(tmp_path), 4, 4, video_episodes=0, renderer="batch")
    assert told["renderer"] == "batch"
    assert json.loads((tmp_path / "eval.json").read_text())["renderer"] == "batch"


def test_the_env_bench_takes_renderers_by_name() -> None:
    from mvp.bench.env import EnvBenchConfig

    assert EnvBenchConfig(renderers=("mujoco", "batch")).renderers == ("mujoco", "batch")
    with pytest.raises(ValueError, match="--renderers must name one or more of mujoco, batch"):
        EnvBenchConfig(renderers=("opengl",))


def _frames_both(xml: str, size: int = 32, n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's frames and the batched renderer's of camera `c` of `xml`, for `n` poses of its
    free body."""
    from mvp._batch_render import BatchRenderer

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    ref = make_renderer(model, size, size)
    batch = BatchRenderer(model, "c", size, size, n)
    want = []
    try:
        for slot, angle in enumerate(np.linspace(0.0, 1.2, n)):
            data.qpos[:3] = (0.2 * np.cos(3 * angle), 0.2 * np.sin(3 * angle), 0.3)
            data.qpos[3:7] = (np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0)
            mujoco.mj_forward(model, data)
            ref.update_scene(data, camera="c")
            want.append(ref.render().copy())
            batch.pose(data, slot)
        got = batch.render(np.arange(n))
    finally:
        ref.close()
        batch.close()
    return np.array(want).astype(int), got.astype(int)


_SCENE = """<mujoco><visual><quality offsamples="0"/>{headlight}</visual><asset>
  <texture name="t" type="2d" builtin="checker" width="64" height="64" rgb1="0.9 0.2 0.1"
    rgb2="0.1 0.3 0.8"/>
  <material name="floor" texture="t" texrepeat="{repeat}"/></asset><worldbody>{lights}
  <camera name="c" pos="0.9 -0.9 1.2" xyaxes="0.7 0.7 0 -0.4 0.4 0.8"/>
  <geom type="plane" size="1 1.5 0.1" material="floor"/>
  <body><freejoint/><geom type="box" size="0.15 0.1 0.08" rgba="0.8 0.7 0.2 1"/>
    <geom type="sphere" size="0.07" pos="0 0 0.15" rgba="0.3 0.8 0.4 1"/></body>
</worldbody></mujoco>"""


@pytest.mark.parametrize(
    "case",
    [
        {"lights": ""},  # the headlight only
        {"lights": "", "headlight": '<headlight active="0"/>'},  # no light at all
        {
            "lights": '<light pos="0 0 2" dir="0 0 -1" castshadow="false"/>'
            '<light directional="true" dir="0.3 0.2 -1" castshadow="false"/>'
        },
        {"lights": '<light pos="0 0 2" dir="0 0 -1" cutoff="100" castshadow="false"/>'},
        {"lights": '<light pos="0 0 2" dir="0 0 -1" exponent="200" castshadow="false"/>'},
        {
            "lights": '<light pos="0 0 2" dir="0 0 -1" cutoff="30" castshadow="false"/>',
            "repeat": "2 3",
        },
    ],
)
def test_batched_frames_are_mujocos_under_other_lights_and_textures(case: dict) -> None:
    """Lights MuJoCo's PixMC scenes do not have (none, the headlight alone, a directional one
    after a spot, a cone or exponent OpenGL refuses) and a floor texture whose repeat shows a
    half-period shift: the same frames."""
    _egl_or_skip()
    xml = _SCENE.format(
        headlight=case.get("headlight", ""),
        repeat=case.get("repeat", "1 1"),
        lights=case["lights"],
    )
    want, got = _frames_both(xml)
    assert want.std() > 5
    assert np.abs(got - want).mean(axis=(1, 2, 3)).max() < 0.3


def test_auto_falls_back_to_mujocos_renderer_where_the_batched_one_cannot_start(
    monkeypatch,
) -> None:
    """`auto` takes MuJoCo's renderer when the batched render processes fail to start (no EGL
    context for it, a framebuffer too large...), and says why; `batch` itself does not."""
    _egl_or_skip()
    from mvp.envs import render_proc

    real = render_proc.RenderProcesses

    def failing(*args, renderer: str = "mujoco", **kwargs):
        if renderer == "batch":
            raise RenderBackendError("a render process could not start: no EGL context")
        return real(*args, renderer=renderer, **kwargs)

    monkeypatch.setattr(render_proc, "RenderProcesses", failing)
    with PixMCEnv("FrankaReach", 2, obs=("pixels",), image_size=16, renderer="auto") as env:
        env.reset(seed=0)
        assert env.renderer_used == "mujoco"
        assert "the batched renderer could not start: a render process" in env.renderer_note
    with (
        PixMCEnv("FrankaReach", 2, obs=("pixels",), image_size=16, renderer="batch") as env,
        pytest.raises(RenderBackendError, match="no EGL context"),
    ):
        env.reset(seed=0)
