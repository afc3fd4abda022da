"""Shared test setup: offline robot models, and env fixtures that always close what they open.

An env that is never closed keeps its worker threads, so every env made here is closed at the end
of its test (or of the session, for the shared ones); a session hook closes any env a failing test
left behind.
"""

from __future__ import annotations

import gc
import os
import pathlib
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import torch

_MENAGERIE = pathlib.Path(__file__).resolve().parents[2] / "shared" / "menagerie"
if _MENAGERIE.is_dir():
    os.environ.setdefault("MENAGERIE_ROOT", str(_MENAGERIE))

from mvp.envs import PixMCEnv  # noqa: E402  (after MENAGERIE_ROOT is set)

MakeEnv = Callable[..., PixMCEnv]


def _new_env(task: str, **kwargs: Any) -> PixMCEnv:
    kwargs.setdefault("num_envs", 2)
    kwargs.setdefault("obs", ("state",))
    kwargs.setdefault("image_size", 32)
    return PixMCEnv(task, **kwargs)


@pytest.fixture
def make_env() -> Iterator[MakeEnv]:
    """`make_env(task, **kwargs)`: a new env (default: 2 envs, state obs), closed after the test."""
    envs: list[PixMCEnv] = []

    def make(task: str, **kwargs: Any) -> PixMCEnv:
        env = _new_env(task, **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()


def _pixel_frames(env: PixMCEnv, steps: int, reset_at: dict[int, int] | None = None) -> Any:
    import numpy as np

    out = [env.reset(seed=1)["pixels"].numpy()]
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.num_envs, env.action_dim))
    for k, a in enumerate(actions):
        out.append(env.step(a)[0]["pixels"].numpy())
        if reset_at and k in reset_at:
            out.append(env.reset(seed=reset_at[k])["pixels"].numpy())
    return np.stack(out)


@pytest.fixture
def pixel_frames() -> Callable[..., Any]:
    """`pixel_frames(env, steps, reset_at=None)`: the env's pixel observations from
    reset(seed=1) through `steps` random actions (seed 0), stacked (steps + 1 + resets, N, 3,
    H, W); `reset_at` {step k: seed} resets after step k. The frames tests compare renderers
    and render workers on these."""
    return _pixel_frames


@pytest.fixture(scope="session")
def shared_env() -> Iterator[MakeEnv]:
    """`shared_env(task, **kwargs)`: one env per configuration for the whole session.

    Tests that use it must call `env.reset(seed=...)` first and must not change its settings.
    """
    envs: dict[tuple, PixMCEnv] = {}

    def get(task: str, **kwargs: Any) -> PixMCEnv:
        key = (task, tuple(sorted((k, repr(v)) for k, v in kwargs.items())))
        if key not in envs:
            envs[key] = _new_env(task, **kwargs)
        return envs[key]

    yield get
    for env in envs.values():
        env.close()


@pytest.fixture
def another_random_draw(monkeypatch: pytest.MonkeyPatch) -> Callable[[], None]:
    """Call it, and from then on random encoder weights of any seed come out other than before
    (as they once did in one training process: docs/notes/bc-ranking.md)."""
    from mvp.encoders import loading

    build = loading.build_for_spec

    def other_draw(spec: Any, image_size: int | None = None) -> Any:
        vit = build(spec, image_size)
        with torch.no_grad():
            vit.pos_embed.add_(1.0)
        return vit

    return lambda: monkeypatch.setattr(loading, "build_for_spec", other_draw)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def torchrun() -> Callable[..., None]:
    """`torchrun(worker, *args, timeout=...)`: run a worker script in 2 CPU processes (gloo),
    one thread each, and fail with its stderr if it does not exit cleanly."""

    def run(worker: str, *args: str, timeout: float = 180) -> None:
        cmd = [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node=2",
            f"--master_port={_free_port()}",
            worker,
            *args,
        ]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        assert proc.returncode == 0, proc.stderr[-3000:]

    return run


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    # Envs kept alive by a failing test's traceback would otherwise block interpreter exit
    # (see test_unclosed_env_does_not_block_exit).
    core = sys.modules.get("mvp.envs.core")
    if core is None:
        return
    for obj in gc.get_objects():
        if issubclass(type(obj), core.PixMCEnv):  # type(), not isinstance: no __class__ lookups
            obj.close()
