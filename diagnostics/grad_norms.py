"""How the joint gradient-norm clip splits between actor and critic, at a run's checkpoint.

    python diagnostics/grad_norms.py RUN_DIR [--iterations 2]

Loads RUN_DIR's checkpoint (a copy: the run is not touched), collects `--iterations` rollouts
with the run's own settings, and for every minibatch of one update epoch computes the PPO loss,
its gradient and the gradient norms before clipping: the actor's (its MLP and the log-std), the
critic's (value weight included) and their joint norm, which `clip_grad_norm_(max_grad_norm)`
scales down to max_grad_norm. No optimiser step is taken. Prints medians over the minibatches,
and how far the critic is from its targets: the RMS of (GAE return - rollout value) beside the
mean target, against the value clip (with `clip_value_loss`, an update may move a value at most
clip_coef from its rollout value before that sample's value gradient stops). Also prints, from
the checkpoint's Adam state, how much of the actor's step Adam's eps takes away: the step of a
parameter is m / (sqrt(v) + eps), so a clip that shrinks the actor's gradients until sqrt(v) is
near eps would slow the actor where a constant factor alone would not.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile

import torch

from mvp.rl.config import TrainConfig
from mvp.rl.runner import Runner
from mvp.runs import CHECKPOINT


def _norm(params) -> float:
    grads = [p.grad.reshape(-1) for p in params if p.grad is not None]
    return float(torch.linalg.vector_norm(torch.cat(grads))) if grads else 0.0


def _eps_share(optimizer: torch.optim.Adam, params) -> tuple[float, float]:
    """Median and 99th percentile over `params`' elements of eps / (sqrt(v_hat) + eps): the
    fraction of each Adam step that eps removes (0: none)."""
    group = optimizer.param_groups[0]
    beta2, eps = group["betas"][1], group["eps"]
    shares = []
    for p in params:
        state = optimizer.state.get(p)
        if not state:
            continue
        v_hat = state["exp_avg_sq"] / (1 - beta2 ** float(state["step"]))
        shares.append((eps / (v_hat.sqrt() + eps)).reshape(-1))
    if not shares:
        return 0.0, 0.0
    flat = torch.cat(shares)
    return float(flat.median()), float(torch.quantile(flat, 0.99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--iterations", type=int, default=2, help="rollouts to measure (default 2)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copy(os.path.join(args.run_dir, CHECKPOINT), tmp)
        runner = Runner(TrainConfig(resume=tmp, tensorboard=False, progress=False))
        cfg, model = runner.cfg.ppo, runner.model
        actor = [*model.actor.parameters(), model.log_std]
        critic = list(model.critic.parameters())
        keys = ("actor", "critic", "joint", "scale", "value_rmse", "target_mean")
        rows: dict[str, list[float]] = {k: [] for k in keys}
        print(f"{args.run_dir}: iteration {runner.iteration}, max_grad_norm {cfg.max_grad_norm}")
        eps_med, eps_p99 = _eps_share(runner.ppo.optimizer, actor)
        print(
            f"share of the actor's Adam steps that eps removes: median {eps_med:.2%}, "
            f"99th percentile {eps_p99:.2%}"
        )
        for _ in range(args.iterations):
            runner.rollout()
            model.update_value_normalizer(runner.storage.returns)  # as PPO.update does first
            for batch in runner.storage.minibatches(cfg.num_minibatches, runner.ppo.generator):
                model.zero_grad(set_to_none=True)
                runner.ppo.minibatch_loss(batch).total.backward()
                a, c = _norm(actor), _norm(critic)
                joint = (a * a + c * c) ** 0.5
                scale = min(1.0, cfg.max_grad_norm / joint)
                error = batch["returns"] - batch["values"]  # (B,)
                rmse = float(error.pow(2).mean().sqrt())
                target = float(batch["returns"].mean())
                for k, v in zip(rows, (a, c, joint, scale, rmse, target), strict=True):
                    rows[k].append(v)
        runner.close()
    med = {k: statistics.median(v) for k, v in rows.items()}
    print(f"minibatches: {len(rows['actor'])}")
    print(
        f"median gradient norm before the clip: actor {med['actor']:.4g}, critic "
        f"{med['critic']:.4g}, joint {med['joint']:.4g}"
    )
    print(
        f"median clip scale: {med['scale']:.3g}; the actor's gradient after the clip: "
        f"{med['actor'] * med['scale']:.3g} (max {max(rows['actor']):.4g} before)"
    )
    print(
        f"median critic error RMS(return - value): {med['value_rmse']:.4g}, mean target "
        f"{med['target_mean']:.4g}; value clip {'on' if cfg.clip_value_loss else 'off'} "
        f"(clip_coef {cfg.clip_coef}"
        f"{' standard deviations of the returns' if cfg.normalize_value else ''})"
    )


if __name__ == "__main__":
    main()
