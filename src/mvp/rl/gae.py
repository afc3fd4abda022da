"""Generalised advantage estimation, as a pure function."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    final_values: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns of a rollout of T steps of N envs.

    rewards, values, terminated, truncated, final_values: (T, N); last_values: (N,) = V(s_T).
    final_values[t] is V of the observation that ended a truncated episode at step t (ignored
    elsewhere). The envs reset inside a step, so values[t + 1] belongs to a new episode whenever
    step t ended one:

        next_t  = 0                 if terminated[t]      (cut: nothing follows a termination)
                = final_values[t]   if truncated[t]       (bootstrap: the episode was cut short)
                = values[t + 1]     otherwise (last_values for t = T - 1)
        delta_t = r_t + gamma * next_t - V(s_t)
        A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}
        R_t     = A_t + V(s_t)
    """
    steps = rewards.shape[0]
    done = (terminated | truncated).float()
    next_values = torch.cat([values[1:], last_values[None]], dim=0)
    next_values = torch.where(truncated, final_values, next_values)
    next_values = torch.where(terminated, torch.zeros_like(next_values), next_values)
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    for t in reversed(range(steps)):
        delta = rewards[t] + gamma * next_values[t] - values[t]
        running = delta + gamma * gae_lambda * (1.0 - done[t]) * running
        advantages[t] = running
    return advantages, advantages + values
