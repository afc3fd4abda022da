"""Rollout storage: T steps x N envs of observations, actions and what PPO needs of them."""

from __future__ import annotations

from collections.abc import Iterator

import torch


class RolloutStorage:
    """Fixed-size buffers filled step by step, then flattened into minibatches."""

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        obs_shapes: dict[str, tuple[int, ...]],
        action_dim: int,
        device: torch.device,
        obs_dtypes: dict[str, torch.dtype] | None = None,
    ):
        """`obs_dtypes`: per observation key (default float32); uint8 keeps images compact."""
        t, n = num_steps, num_envs
        self.num_steps, self.num_envs = t, n
        dtypes = obs_dtypes or {}
        self.obs = {
            k: torch.zeros((t, n, *s), dtype=dtypes.get(k, torch.float32), device=device)
            for k, s in obs_shapes.items()
        }
        self.actions = torch.zeros((t, n, action_dim), device=device)
        self.log_probs = torch.zeros((t, n), device=device)
        self.values = torch.zeros((t, n), device=device)
        self.rewards = torch.zeros((t, n), device=device)
        self.terminated = torch.zeros((t, n), dtype=torch.bool, device=device)
        self.truncated = torch.zeros((t, n), dtype=torch.bool, device=device)
        self.final_values = torch.zeros((t, n), device=device)
        self.advantages = torch.zeros((t, n), device=device)
        self.returns = torch.zeros((t, n), device=device)
        self.step = 0

    def add(
        self,
        obs: dict[str, torch.Tensor],
        actions: torch.Tensor,
        log_probs: torch.Tensor,
        values: torch.Tensor,
        rewards: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        final_values: torch.Tensor,
    ) -> None:
        t = self.step
        for k, buf in self.obs.items():
            buf[t] = obs[k]
        self.actions[t] = actions
        self.log_probs[t] = log_probs
        self.values[t] = values
        self.rewards[t] = rewards
        self.terminated[t] = terminated
        self.truncated[t] = truncated
        self.final_values[t] = final_values
        self.step += 1

    def minibatches(self, num_minibatches: int, generator: torch.Generator) -> Iterator[dict]:
        """Shuffled minibatches over all T x N samples (one epoch)."""
        total = self.num_steps * self.num_envs
        size = total // num_minibatches
        perm = torch.randperm(total, generator=generator).to(self.actions.device)
        flat = {
            "obs": {k: v.reshape(total, *v.shape[2:]) for k, v in self.obs.items()},
            "actions": self.actions.reshape(total, -1),
            "log_probs": self.log_probs.reshape(total),
            "values": self.values.reshape(total),
            "advantages": self.advantages.reshape(total),
            "returns": self.returns.reshape(total),
        }
        for i in range(num_minibatches):
            idx = perm[i * size : (i + 1) * size]
            yield {
                "obs": {k: v[idx] for k, v in flat["obs"].items()},
                **{k: v[idx] for k, v in flat.items() if k != "obs"},
            }
