"""What the BC policies learn from their inputs (docs/notes/bc-ranking.md): per task, the held-out
action error of the BC recipe of studies/bc-ranking.toml (100 demos, 2000 steps, the last 5 held
out) with four inputs: proprio alone (the features zeroed), the in-domain MAE's features +
proprio, random weights' features + proprio, and the oracle state. The error is split into the
episodes' first 40 steps (the approach, where the action depends on where the goal or object
is) and the rest.

    python diagnostics/bc_probe.py runs/study-bc-ranking/demos/FrankaReach-v1 ...
"""

from __future__ import annotations

import sys
import tempfile

import numpy as np
import torch

from mvp.envs import make_task
from mvp.imitation import bc
from mvp.imitation.demos import read_demos

EARLY = 40


def probe(folder: str) -> list[tuple[str, float, float]]:
    demos = read_demos(folder, keys=("proprio", "state"))
    task = make_task(demos.task, demos.task_version)
    proprio_dim = 2 * task.robot.dof
    out = []
    inputs = {
        "proprio only": ("pixels", "vit_patch8.mae_pixmc_cpu_tiny", False, True),
        "in-domain MAE + proprio": ("pixels", "vit_patch8.mae_pixmc_cpu_tiny", False, False),
        "random weights + proprio": ("pixels", "vit_patch8.mae_pixmc_cpu_tiny", True, False),
        "oracle state": ("state", "", False, False),
    }
    for label, (obs, encoder, random, zero) in inputs.items():
        cfg = bc.BCConfig(
            demos=folder,
            obs=obs,
            encoder=encoder,
            encoder_random=random,
            episodes=100,
            steps=2000,
            progress=False,
            tensorboard=False,
            run_dir=tempfile.mkdtemp(),
        )
        train_ids, val_ids = bc.split_episodes(demos, cfg)
        policy, enc = bc.build_policy(
            cfg,
            proprio_dim,
            proprio_dim + task.feature_dim,
            task.robot.action_dim,
            demos.image_size or 64,
        )
        feats = bc.cached_features(demos, enc) if enc is not None else None
        if zero and feats is not None:
            feats = [np.zeros_like(f) for f in feats]
        data = bc._tensors(demos, train_ids, feats, obs)
        if obs == "state":
            policy.input.norm.update(data["state"])
        bc._fit(cfg, policy, data, None, cfg.run_dir, {"task": demos.task}, {}, None)
        early, late = [], []
        with torch.no_grad():
            for i in val_ids:
                one = bc._tensors(demos, [i], feats, obs)
                err = policy({k: v for k, v in one.items() if k != "actions"}) - one["actions"]
                err = err.pow(2).mean(-1).numpy()
                early.append(err[:EARLY])
                late.append(err[EARLY:])
        out.append((label, float(np.concatenate(early).mean()), float(np.concatenate(late).mean())))
    return out


if __name__ == "__main__":
    for folder in sys.argv[1:]:
        print(f"## {folder}\n\n| input | action MSE, first {EARLY} steps | after |\n|---|---|---|")
        for label, early, late in probe(folder):
            print(f"| {label} | {early:.5f} | {late:.5f} |")
        print()
