"""The actor-critic of PixMC: separate actor and critic MLPs behind a shared input module.

The input module turns an observation dict into one feature vector. With oracle state it is the
state itself; with pixels it is the frozen encoder's features through a trainable LayerNorm and
Linear, concatenated with projected proprio. PPO never sees the difference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.distributed as dist
from torch import nn
from torch.distributions import Normal

_SELU_ALPHA = 1.6732632423543772
_SELU_SCALE = 1.0507009873554805


class _SELUFunction(torch.autograd.Function):
    """SELU from exp, relu and in-place arithmetic.

    torch's own SELU (and ELU) evaluate expm1, which is not vectorised on the CPU: on 2048 x 256
    activations it took 2.3 ms against 0.3 ms for exp on this project's 2-core reference machine,
    a third of a PPO update. exp(x) - 1 for x <= 0 differs from expm1 by < 2e-6 (float32).
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        scale, alpha_scale = _SELU_SCALE, _SELU_SCALE * _SELU_ALPHA
        positive = torch.relu(x)
        exp_negative = torch.clamp(x, max=0.0).exp_()  # 1 where x > 0
        y = exp_negative.mul(alpha_scale).sub_(alpha_scale).add_(positive, alpha=scale)
        if ctx.needs_input_grad[0]:
            # dy/dx = scale where x > 0, alpha_scale * exp(x) elsewhere (exp_negative = 1 there).
            slope = exp_negative.mul_(alpha_scale).add_(positive.sign_(), alpha=scale - alpha_scale)
            ctx.save_for_backward(slope)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (slope,) = ctx.saved_tensors
        return grad * slope


class SELU(nn.Module):
    """Drop-in for `nn.SELU` (same values and gradients), faster on the CPU."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _SELUFunction.apply(x)


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, out_gain: float) -> nn.Sequential:
    """SELU MLP with orthogonal init: gain sqrt(2) on hidden layers, `out_gain` on the output."""
    layers: list[nn.Module] = []
    dims = [in_dim, *hidden]
    for a, b in zip(dims[:-1], dims[1:], strict=True):
        layers += [nn.Linear(a, b), SELU()]
    layers.append(nn.Linear(dims[-1], out_dim))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            gain = out_gain if layer is layers[-1] else math.sqrt(2)
            nn.init.orthogonal_(layer.weight, gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class RunningNorm(nn.Module):
    """Standardises vectors by a running mean and variance (buffers: saved with the model).

    The statistics change only through `update`, never in `forward`, so that the rollout and the
    PPO epochs on it see one normalisation. Under torch.distributed every rank merges the
    statistics of all ranks' batches, so the ranks stay identical. Before the first update it is
    the identity (mean 0, variance 1).
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-8):
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the batch `x` (..., dim) into the statistics (Chan et al.'s parallel update)."""
        x = x.reshape(-1, self.mean.numel()).to(torch.float64)
        sums = torch.cat([x.new_tensor([x.shape[0]]), x.sum(0), x.pow(2).sum(0)])
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(sums)
        n, (total, total_sq) = sums[0], sums[1:].chunk(2)
        if n == 0:
            return
        batch_mean = total / n
        batch_var = (total_sq / n - batch_mean.pow(2)).clamp_(min=0.0)
        # With count 0 this is the batch's own mean and variance (the prior weighs nothing).
        count = self.count + n
        delta = batch_mean - self.mean
        m2 = self.var * self.count + batch_var * n + delta.pow(2) * self.count * n / count
        self.mean.add_(delta * n / count)
        self.var.copy_(m2 / count)
        self.count.copy_(count)

    @property
    def std(self) -> torch.Tensor:
        """The standard deviation `forward` divides by (float64; eps on the variance)."""
        return (self.var + self.eps).sqrt()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mean = self.mean.to(x.dtype)
        return ((x - mean) / self.std.to(x.dtype)).clamp(-self.clip, self.clip)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """The inverse of `forward` (without the clip)."""
        return x * self.std.to(x.dtype) + self.mean.to(x.dtype)


class InputModule(nn.Module):
    """What the actor-critic needs of its input module: `keys` (the observations it reads),
    `out_dim` (the width of the feature vector `forward(obs)` returns, (B, out_dim)) and
    `update_normalizer`, which the runner calls with each rollout's observations after its update
    (a no-op unless the module keeps running statistics)."""

    keys: tuple[str, ...]  # no default: a module that forgets it fails, not reads nothing
    out_dim: int

    @torch.no_grad()
    def update_normalizer(self, obs: dict[str, torch.Tensor]) -> None:
        """Merge a batch of observations into the running statistics (no-op without them)."""


class StateInput(InputModule):
    """Oracle state as the feature vector (no trainable parameters), optionally standardised by
    running statistics (`normalize`; not in the paper, whose PPO used the raw state)."""

    keys = ("state",)

    def __init__(self, state_dim: int, normalize: bool = False):
        super().__init__()
        self.out_dim = state_dim
        self.norm = RunningNorm(state_dim) if normalize else None

    @torch.no_grad()
    def update_normalizer(self, obs: dict[str, torch.Tensor]) -> None:
        if self.norm is not None:
            self.norm.update(obs["state"])

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        state = obs["state"]
        return state if self.norm is None else self.norm(state)


class ActorCritic(nn.Module):
    """Gaussian policy with a state-independent log-std, and a value function.

    Actor and critic are separate MLPs; they share only the input module. With
    `normalize_value` (not in the paper) the critic's output is in units of the returns' running
    standard deviation about their running mean: `value`, `act` and `evaluate` return values in
    return units, and PPO fits the critic in the standardised units (`standardize_value`); each
    update of the statistics rescales the critic's output layer so that its values in return
    units do not jump (PopArt).
    """

    def __init__(
        self,
        input_module: InputModule,
        action_dim: int,
        hidden: Sequence[int] = (256, 128, 64),
        init_std: float = 1.0,
        normalize_value: bool = False,
        critic_input: InputModule | None = None,
    ):
        super().__init__()
        self.input = input_module
        # An asymmetric critic reads its own input (e.g. the oracle state behind a pixel actor).
        self.critic_input = critic_input
        critic_dim = (critic_input or input_module).out_dim
        self.actor = mlp(input_module.out_dim, hidden, action_dim, out_gain=0.01)
        self.critic = mlp(critic_dim, hidden, 1, out_gain=1.0)
        self.log_std = nn.Parameter(torch.full((action_dim,), math.log(init_std)))
        self.value_norm = RunningNorm(1, clip=math.inf) if normalize_value else None

    def _critic(self, features: torch.Tensor) -> torch.Tensor:
        value = self.critic(features)  # (B, 1)
        if self.value_norm is not None:
            value = self.value_norm.denormalize(value)
        return value.squeeze(-1)

    def standardize_value(self, values: torch.Tensor) -> torch.Tensor:
        """Values or returns (B,) in the critic's own units (the identity without
        `normalize_value`)."""
        if self.value_norm is None:
            return values
        return self.value_norm(values.unsqueeze(-1)).squeeze(-1)

    @torch.no_grad()
    def update_value_normalizer(self, returns: torch.Tensor) -> None:
        """Merge a rollout's returns into the running statistics (no-op without them), and
        rescale the critic's output layer so that its values in return units stay what they
        were (PopArt's "preserving outputs"): the rollout's values, and the value clip around
        them, stay consistent with the critic's output under the new statistics."""
        norm = self.value_norm
        if norm is None:
            return
        old_mean, old_std = norm.mean.clone(), norm.std
        norm.update(returns.reshape(-1, 1))
        new_mean, new_std = norm.mean, norm.std
        head = self.critic[-1]  # nn.Linear(64, 1)
        head.weight.mul_((old_std / new_std).to(head.weight.dtype))
        head.bias.copy_(((head.bias * old_std + old_mean - new_mean) / new_std).to(head.bias.dtype))

    @property
    def obs_keys(self) -> tuple[str, ...]:
        extra = () if self.critic_input is None else self.critic_input.keys
        return (*self.input.keys, *(k for k in extra if k not in self.input.keys))

    def _critic_features(
        self, obs: dict[str, torch.Tensor], features: torch.Tensor
    ) -> torch.Tensor:
        return features if self.critic_input is None else self.critic_input(obs)

    def distribution(self, features: torch.Tensor) -> Normal:
        mean = self.actor(features)  # (B, A)
        # No argument validation: non-finite parameters are reported by the runner, with advice.
        return Normal(mean, self.log_std.exp().expand_as(mean), validate_args=False)

    def value(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.critic_input is not None:
            return self._critic(self.critic_input(obs))  # (B,)
        return self._critic(self.input(obs))  # (B,)

    def act(
        self, obs: dict[str, torch.Tensor], deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(actions, log-probs, values) for a batch of observations."""
        features = self.input(obs)
        dist = self.distribution(features)
        actions = dist.mean if deterministic else dist.rsample()  # rsample: no NaN check on std
        value = self._critic(self._critic_features(obs, features))
        return actions, dist.log_prob(actions).sum(-1), value

    def evaluate(
        self, obs: dict[str, torch.Tensor], actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log-probs, entropies, values) of given actions."""
        features = self.input(obs)
        dist = self.distribution(features)
        return (
            dist.log_prob(actions).sum(-1),
            dist.entropy().sum(-1),
            self._critic(self._critic_features(obs, features)),
        )
