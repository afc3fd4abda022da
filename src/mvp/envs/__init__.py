"""PixMC on MuJoCo: batched pixel environments for motor control."""

from __future__ import annotations

from mvp.envs.render import configure_backend

configure_backend()  # must precede the first `import mujoco`

from mvp.envs import gym as _gym  # noqa: E402, F401  (registers mvp/<Task>-v0, -v1)
from mvp.envs.core import OBS_KEYS, PixMCEnv, make  # noqa: E402
from mvp.envs.quota import EpisodeQuota  # noqa: E402
from mvp.envs.tasks import TASKS, VERSION, UnknownTaskError, make_task  # noqa: E402

__all__ = [
    "OBS_KEYS",
    "TASKS",
    "VERSION",
    "EpisodeQuota",
    "PixMCEnv",
    "UnknownTaskError",
    "make",
    "make_task",
]
