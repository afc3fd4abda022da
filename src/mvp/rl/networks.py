"""The actor-critic of PixMC: separate actor and critic MLPs behind a shared input module.

The input module turns an observation dict into one feature vector. With oracle state it is the
state itself; with pixels it is the frozen encoder's features through a trainable LayerNorm and
Linear, concatenated with projected proprio. PPO never sees the difference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.distributions import Normal


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, out_gain: float) -> nn.Sequential:
    """SELU MLP with orthogonal init: gain sqrt(2) on hidden layers, `out_gain` on the output."""
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(a, b), nn.SELU()]
    layers.append(nn.Linear(dims[-1], out_dim))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            gain = out_gain if layer is layers[-1] else math.sqrt(2)
            nn.init.orthogonal_(layer.weight, gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class StateInput(nn.Module):
    """Oracle state as the feature vector (no trainable parameters)."""

    keys = ("state",)

    def __init__(self, state_dim: int):
        super().__init__()
        self.out_dim = state_dim

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return obs["state"]


class ActorCritic(nn.Module):
    """Gaussian policy with a state-independent log-std, and a value function.

    Actor and critic are separate MLPs; they share only the input module.
    """

    def __init__(
        self,
        input_module: nn.Module,
        action_dim: int,
        hidden: Sequence[int] = (256, 128, 64),
        init_std: float = 1.0,
    ):
        super().__init__()
        self.input = input_module
        self.actor = mlp(input_module.out_dim, hidden, action_dim, out_gain=0.01)
        self.critic = mlp(input_module.out_dim, hidden, 1, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_std)))

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return tuple(self.input.keys)

    def distribution(self, features: torch.Tensor) -> Normal:
        mean = self.actor(features)  # (B, A)
        # No argument validation: non-finite parameters are reported by the runner, with advice.
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def value(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.critic(self.input(obs)).squeeze(-1)  # (B,)

    def act(
        self, obs: dict[str, torch.Tensor], deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(actions, log-probs, values) for a batch of observations."""
        features = self.input(obs)
        dist = self.distribution(features)
        actions = dist.mean if deterministic else dist.rsample()  # rsample: no NaN check on std
        return actions, dist.log_prob(actions).sum(-1), self.critic(features).squeeze(-1)

    def evaluate(
        self, obs: dict[str, torch.Tensor], actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log-probs, entropies, values) of given actions."""
        features = self.input(obs)
        dist = self.distribution(features)
        return (
            dist.log_prob(actions).sum(-1),
            dist.entropy().sum(-1),
            self.critic(features).squeeze(-1),
        )
