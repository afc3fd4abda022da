"""rsl_rl (`rsl-rl-lib`) interop: a PixMC env as an rsl_rl `VecEnv`, and a matching config.

    from rsl_rl.runners import OnPolicyRunner
    from mvp.rl.rsl_rl import RslRlEnv, rsl_rl_config

    env = RslRlEnv("FrankaReach", num_envs=256)
    runner = OnPolicyRunner(env, rsl_rl_config(), log_dir="runs/rsl", device="cpu")
    runner.learn(500)

rsl_rl bootstraps time-outs from `extras["time_outs"]` with the critic's value of the current
observation. Observation groups: the PixMC keys (`state`, `proprio`; `pixels` is left out, rsl_rl's
MLPs take flat vectors).
"""

from __future__ import annotations

from typing import Any

import torch

try:
    from rsl_rl.env import VecEnv
    from tensordict import TensorDict
except ImportError as err:  # optional dependency
    raise ImportError(
        "the rsl_rl adapter needs rsl-rl-lib: pip install 'mvp[rsl_rl]' (or pip install rsl-rl-lib)"
    ) from err

from mvp.envs.core import PixMCEnv
from mvp.rl.ppo import PPOConfig


class RslRlEnv(VecEnv):
    """A PixMC task behind rsl_rl's VecEnv contract; keyword arguments go to PixMCEnv."""

    def __init__(
        self, task: str, num_envs: int = 256, obs: tuple[str, ...] = ("state",), **kwargs: Any
    ):
        if "pixels" in obs:
            raise ValueError(
                "rsl_rl's MLP models take flat vectors: use obs=('state',) or ('proprio',)"
            )
        self.env = PixMCEnv(task, num_envs, obs=obs, **kwargs)
        self.num_envs = num_envs
        self.num_actions = self.env.action_dim
        self.max_episode_length = self.env.episode_length
        self.device = self.env.device
        self.cfg = {"task": task, "num_envs": num_envs, "obs": list(obs)}
        self._obs = self.env.reset()

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.from_numpy(self.env.episode_step).to(self.device)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        # rsl_rl may randomise episode lengths at start; the env keeps its own counters.
        self.env.episode_step[:] = value.cpu().numpy().clip(0, self.max_episode_length - 1)

    def _tensordict(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict(dict(obs), batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._tensordict(self._obs)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        self._obs, reward, terminated, truncated, info = self.env.step(actions)
        done = info["done"]
        extras: dict[str, Any] = {
            "time_outs": truncated,
            "log": {f"/reward/{k}": v.mean() for k, v in info["reward_terms"].items()},
        }
        if done.any():
            extras["log"]["/success"] = info["success"][done].mean()
            for k, v in info["criteria"].items():
                extras["log"][f"/criterion/{k}"] = v[done].mean()
        return self._tensordict(self._obs), reward, done.long(), extras

    def close(self) -> None:
        self.env.close()


def rsl_rl_config(
    ppo: PPOConfig | None = None, obs_group: str = "state", learning_rate: float = 1e-3
) -> dict[str, Any]:
    """An OnPolicyRunner config with the PixMC PPO settings (rsl_rl's own PPO implementation);
    `learning_rate` as `mvp train --learning-rate` (the task presets: mvp.rl.presets)."""
    ppo = ppo or PPOConfig()
    if ppo.normalize_value:
        raise ValueError(
            "normalize_value has no counterpart in rsl_rl's PPO; train with `mvp train` for it"
        )
    model = {
        "class_name": "MLPModel",
        "hidden_dims": list(ppo.hidden),
        "activation": "selu",
        "obs_normalization": ppo.normalize_obs,  # rsl_rl's own running normaliser
    }
    return {
        "num_steps_per_env": ppo.num_steps,
        "save_interval": 50,
        "obs_groups": {"actor": [obs_group], "critic": [obs_group]},
        "logger": "tensorboard",
        "multi_gpu": None,
        "actor": {
            **model,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": ppo.init_std},
        },
        "critic": dict(model),
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": ppo.epochs,
            "num_mini_batches": ppo.num_minibatches,
            "clip_param": ppo.clip_coef,
            "gamma": ppo.gamma,
            "lam": ppo.gae_lambda,
            "value_loss_coef": ppo.value_coef,
            "entropy_coef": ppo.entropy_coef,
            "learning_rate": learning_rate,
            "max_grad_norm": ppo.max_grad_norm,
            "use_clipped_value_loss": ppo.clip_value_loss,
            "schedule": "fixed",
            "normalize_advantage_per_mini_batch": True,
        },
    }
