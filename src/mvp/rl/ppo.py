"""The PPO update: clipped surrogate, value loss, minibatch epochs, cosine learning rate."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.distributed as dist

from mvp.rl.networks import ActorCritic
from mvp.rl.storage import RolloutStorage
from mvp.runs.checks import check_numbers
from mvp.runs.errors import NonFiniteLossError


@dataclass
class PPOConfig:
    """PPO settings; the defaults are the paper's (PixMC spec, section 4)."""

    num_steps: int = 32
    """Env steps per iteration and env (the rollout length)."""
    epochs: int = 10
    """Passes over each rollout."""
    num_minibatches: int = 4
    """Minibatches per epoch (256 envs x 32 steps / 4 = 2048 samples each)."""
    clip_coef: float = 0.1
    """PPO ratio clip."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    entropy_coef: float = 0.0
    """Entropy bonus weight."""
    value_coef: float = 2.0
    """Value-loss weight."""
    clip_value_loss: bool = True
    """Clip the value update around the rollout's values, as the original PixMC PPO did."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    cosine_lr: bool = True
    """Cosine decay of the learning rate to 0 over the run, updated every epoch."""
    init_std: float = 1.0
    """Initial action standard deviation (state independent)."""
    hidden: tuple[int, ...] = (256, 128, 64)
    """Hidden sizes of the actor and of the critic MLP."""
    normalize_obs: bool = False
    """Standardise the oracle state by running mean and variance over the rollouts (updated after
    each iteration's update; clipped to +-5). Not in the paper, whose PPO used the raw state;
    `--obs state` only (pixel features have their own trainable LayerNorm)."""
    normalize_value: bool | None = None
    """Fit the critic to returns standardised by their running mean and variance (updated with
    each rollout's returns before its update); the logged value loss is then in those units. Not
    in the paper, whose critic fit the raw returns. None: the task preset's (on for the v1 Move
    tasks, off elsewhere: mvp.rl.presets), fixed in the run's config when it is made."""
    critic_obs: Literal["shared", "state"] = "shared"
    """What the critic reads. shared: the actor's input (the paper: pixel features and proprio,
    or the oracle state). state: an asymmetric critic that reads the oracle state while the actor
    reads pixel features and proprio: the privileged critic of many simulation-trained vision
    policies, a departure from the paper (the policy still acts from pixels alone; only the
    value estimates behind its advantages see the state). `--obs pixels` only."""

    def __post_init__(self) -> None:
        check_numbers(
            self,
            positive=(
                "num_steps",
                "epochs",
                "num_minibatches",
                "clip_coef",
                "max_grad_norm",
                "init_std",
            ),
            non_negative=("entropy_coef", "value_coef"),
            fractions=("gamma", "gae_lambda"),
            prefix="ppo.",
        )
        if not self.hidden or any(not isinstance(h, int) or h <= 0 for h in self.hidden):
            raise ValueError(f"--ppo.hidden must be positive layer sizes, got {self.hidden!r}")


def cosine_lr(base_lr: float, epoch: int, total_epochs: int) -> float:
    """Learning rate after `epoch` of `total_epochs`: base * (1 + cos(pi * epoch / total)) / 2."""
    return base_lr * 0.5 * (1.0 + math.cos(math.pi * min(epoch, total_epochs) / total_epochs))


def policy_loss(
    log_probs: torch.Tensor, old_log_probs: torch.Tensor, advantages: torch.Tensor, clip_coef: float
) -> torch.Tensor:
    """Clipped surrogate: -mean(min(r A, clip(r, 1 - c, 1 + c) A)), r = exp(logp - logp_old)."""
    ratio = torch.exp(log_probs - old_log_probs)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef) * advantages
    return -torch.min(unclipped, clipped).mean()


def value_loss(
    values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor, clip_coef: float | None
) -> torch.Tensor:
    """Mean squared error to the returns; with `clip_coef`, the larger of the plain and the
    clipped-update errors (the value may move at most clip_coef from its rollout value)."""
    loss = (values - returns).pow(2)
    if clip_coef is not None:
        clipped = old_values + torch.clamp(values - old_values, -clip_coef, clip_coef)
        loss = torch.max(loss, (clipped - returns).pow(2))
    return loss.mean()


class MinibatchLoss(NamedTuple):
    """The PPO loss of one minibatch and its pieces."""

    total: torch.Tensor
    policy: torch.Tensor
    value: torch.Tensor
    entropy: torch.Tensor
    log_probs: torch.Tensor
    """(B,) log-probabilities of the minibatch's actions under the current policy."""


class PPO:
    """Runs the update epochs on a filled RolloutStorage."""

    def __init__(
        self,
        model: ActorCritic,
        cfg: PPOConfig,
        total_iterations: int,
        learning_rate: float = 1e-3,
        seed: int = 0,
    ):
        """`learning_rate`: Adam's initial rate (a run takes it from `--learning-rate` or the
        task preset: mvp.rl.presets); the cosine schedule decays it over `total_iterations`."""
        self.model = model
        self.cfg = cfg
        self.base_lr = float(learning_rate)
        self.optimizer = torch.optim.Adam(model.parameters(), lr=self.base_lr)
        self.total_epochs = max(1, total_iterations * cfg.epochs)
        self.epoch = 0
        self.generator = torch.Generator().manual_seed(seed)

    @property
    def learning_rate(self) -> float:
        return self.optimizer.param_groups[0]["lr"]

    def _set_lr(self) -> None:
        lr = (
            cosine_lr(self.base_lr, self.epoch, self.total_epochs)
            if self.cfg.cosine_lr
            else self.base_lr
        )
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def _all_reduce_gradients(self) -> None:
        # Every rank holds the same parameters; averaging the gradients keeps them identical.
        if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
            return
        grads = [p.grad for p in self.model.parameters() if p.grad is not None]
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= dist.get_world_size()
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()

    def minibatch_loss(self, batch: dict[str, torch.Tensor]) -> MinibatchLoss:
        """Clipped surrogate + value_coef * value loss - entropy_coef * entropy, with the
        advantages normalised over the minibatch."""
        cfg = self.cfg
        adv = batch["advantages"]
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        log_probs, entropy, values = self.model.evaluate(batch["obs"], batch["actions"])
        pl = policy_loss(log_probs, batch["log_probs"], adv, cfg.clip_coef)
        standardize = self.model.standardize_value
        vl = value_loss(
            standardize(values),
            standardize(batch["values"]),
            standardize(batch["returns"]),
            cfg.clip_coef if cfg.clip_value_loss else None,
        )
        ent = entropy.mean()
        total = pl + cfg.value_coef * vl - cfg.entropy_coef * ent
        return MinibatchLoss(total, pl, vl, ent, log_probs)

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        cfg = self.cfg
        sums = {
            "policy_loss": 0.0,
            "value_loss": 0.0,
            "entropy": 0.0,
            "approx_kl": 0.0,
            "clip_fraction": 0.0,
        }
        count = 0
        self.model.update_value_normalizer(storage.returns)
        for _ in range(cfg.epochs):
            self._set_lr()
            for batch in storage.minibatches(cfg.num_minibatches, self.generator):
                loss, pl, vl, ent, log_probs = self.minibatch_loss(batch)
                if not torch.isfinite(loss):
                    raise NonFiniteLossError(
                        f"non-finite PPO loss (policy {pl.item()}, value {vl.item()}) at epoch "
                        f"{self.epoch}; stopping. The last checkpoint is intact; lower the "
                        "learning rate or check the rewards and observations for NaNs."
                    )
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self._all_reduce_gradients()
                norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.max_grad_norm)
                if not torch.isfinite(norm):
                    # A finite loss can still overflow its gradient; clipping an infinite norm
                    # would scale the gradient by 0 (inf * 0 = NaN) and the step would write
                    # NaNs into the networks, which a later checkpoint would then keep.
                    raise NonFiniteLossError(
                        f"non-finite gradient norm (the loss, {loss.item()}, was finite) at "
                        f"epoch {self.epoch}; stopping before this step writes NaNs into the "
                        "networks, so the last checkpoint is intact. Lower the learning rate or "
                        "check the rewards and observations for extreme values."
                    )
                self.optimizer.step()
                with torch.no_grad():
                    log_ratio = log_probs - batch["log_probs"]
                    sums["approx_kl"] += ((log_ratio.exp() - 1) - log_ratio).mean().item()
                    sums["clip_fraction"] += (
                        ((log_ratio.exp() - 1).abs() > cfg.clip_coef).float().mean().item()
                    )
                sums["policy_loss"] += pl.item()
                sums["value_loss"] += vl.item()
                sums["entropy"] += ent.item()
                count += 1
            self.epoch += 1
        return {k: v / count for k, v in sums.items()} | {"learning_rate": self.learning_rate}
