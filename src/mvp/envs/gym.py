"""Gymnasium adapter: every PixMC task as a `gymnasium.vector.VectorEnv`.

    import gymnasium as gym
    import mvp.envs.gym  # registers mvp/<Task>-v<version> (importing `mvp.envs` is enough)
    envs = gym.make_vec("mvp/FrankaReach-v1", num_envs=64, obs=("pixels", "proprio"), image_size=64)

The id's version is the task's rule version (docs/tasks.md, "Versions"): `-v1` is the benchmark,
`-v0` the first draft's rules, so code written against the `-v0` ids keeps its meaning. Task
options (variants) go in `task_options`: `gym.make_vec("mvp/FrankaPick-v1", num_envs=8,
task_options={"distractor": "colour"})`.

Observations and infos are numpy arrays. Autoreset mode: SAME_STEP, as in the batched env: an env
whose episode ends is reset inside `step`; the observation that ended it is in
`infos["final_obs"]` (a dict like the observation), with the mask `infos["_final_obs"]`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mvp.envs.core import OBS_CLIP, PixMCEnv
from mvp.envs.tasks import TASKS, VERSION, VERSIONS, make_task


class PixMCVectorEnv(VectorEnv):
    """A PixMC task as a Gymnasium VectorEnv under the rules of `version`, with `task_options`
    (`make_task`); other keyword arguments go to `PixMCEnv`."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        task: str,
        num_envs: int = 16,
        render_mode: str | None = None,
        version: int = VERSION,
        task_options: dict[str, Any] | None = None,
        **kwargs: Any,
    ):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r} is not one of PixMC's: it renders headless, so "
                "render_mode='rgb_array' (render() returns env 0's third-person frame) or None"
            )
        self.env = PixMCEnv(make_task(task, version, **(task_options or {})), num_envs, **kwargs)
        self.num_envs = num_envs
        self.render_mode = render_mode
        spaces = {}
        for key, shape in self.env.obs_shapes.items():
            if key == "pixels":
                spaces[key] = gym.spaces.Box(0, 255, shape, dtype=np.uint8)
            else:
                spaces[key] = gym.spaces.Box(-OBS_CLIP, OBS_CLIP, shape, dtype=np.float32)
        self.single_observation_space = gym.spaces.Dict(spaces)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.single_action_space = gym.spaces.Box(
            -1.0, 1.0, (self.env.action_dim,), dtype=np.float32
        )
        self.action_space = batch_space(self.single_action_space, num_envs)

    @staticmethod
    def _numpy(obs: dict) -> dict[str, np.ndarray]:
        return {k: v.cpu().numpy() for k, v in obs.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self.action_space.seed(seed)
        return self._numpy(self.env.reset(seed=seed)), {}

    def step(self, actions: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        obs, reward, terminated, truncated, info = self.env.step(actions)
        done = info["done"].cpu().numpy()
        infos: dict[str, Any] = {
            "success": info["success"].cpu().numpy(),
            "criteria": {k: v.cpu().numpy() for k, v in info["criteria"].items()},
            "reward_terms": {k: v.cpu().numpy() for k, v in info["reward_terms"].items()},
            "raw_terms": {k: v.cpu().numpy() for k, v in info["raw_terms"].items()},
            "episode_return": info["episode_return"].cpu().numpy(),
            "episode_length": info["episode_length"].cpu().numpy(),
        }
        if done.any():
            infos["final_obs"] = self._numpy(info["final_obs"])
            infos["_final_obs"] = done
        return (
            self._numpy(obs),
            reward.cpu().numpy(),
            terminated.cpu().numpy(),
            truncated.cpu().numpy(),
            infos,
        )

    def render(self) -> np.ndarray | None:
        """The third-person view of env 0 (render_mode "rgb_array")."""
        return self.env.render_camera(0, "third") if self.render_mode == "rgb_array" else None

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()


def _one_env(task: str, version: int, **kwargs: Any) -> gym.Env:
    """What `gym.make` (and `make_vec`'s sync and async modes, which build envs one by one)
    reach: refused, saying what to call instead."""
    raise gym.error.Error(
        f"mvp/{task}-v{version} is batched: one PixMC env steps many envs at once. Use "
        f"gym.make_vec('mvp/{task}-v{version}', num_envs=N) (its default vectorization mode), "
        "not gym.make or vectorization_mode='sync'/'async'"
    )


def register_envs() -> None:
    """Register `mvp/<Task>-v<version>` for every task and rule version (idempotent)."""
    for name in TASKS:
        for version in VERSIONS:
            env_id = f"mvp/{name}-v{version}"
            if env_id not in gym.registry:
                kwargs = {"task": name, "version": version}
                gym.register(
                    id=env_id,
                    entry_point=_one_env,
                    vector_entry_point=PixMCVectorEnv,
                    kwargs=kwargs,
                )


register_envs()
