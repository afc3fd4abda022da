"""How far a trained policy's arm targets run ahead of its arm joints (docs/notes/oracle-v0.md). The
policy acts deterministically for one episode per env; at every step, per arm joint, the lead
|target - measured joint position|, whether the target sits at a joint limit that the joint
itself is more than 0.1 rad from (wound up against a stall), and whether the hand or a finger
touches the table. The env's delta-target rule lets targets run ahead of a stalled arm, and the
policy does not observe them (mvp.envs.core); in free motion at full action the lead is about
0.6 rad.

    python diagnostics/target_lead.py RUN_DIR [--envs 16] [--seed 11] [--lead M]

`--lead M` runs the policy with the task's `arm_target_bound` set to M (0: the run's own rule).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
import torch

from mvp.rl.build import model_obs
from mvp.rl.evaluate import load_policy

WOUND = 0.1
"""A target at a limit counts as wound up when its joint is more than this (rad) from it."""


def table_contacts(env) -> np.ndarray:
    """(N,) whether any contact pairs the table (a world geom) with a non-arm robot body."""
    m = env.model
    arm = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in env.robot.arm_bodies}
    root = m.body_rootid
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, env.robot.base_body)
    hit = np.zeros(env.num_envs, bool)
    for i, d in enumerate(env.datas):
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            for world, other in ((b1, b2), (b2, b1)):
                if world == 0 and root[other] == root[base] and other not in arm:
                    hit[i] = True
    return hit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--lead", type=float, default=0.0)
    args = ap.parse_args()
    ckpt, cfg, env, model, encoder = load_policy(args.run_dir, args.envs, args.seed)
    if args.lead:
        env.task.arm_target_bound = args.lead
    n, k = args.envs, env.robot.arm_actions
    lo, hi = env.target_lower[:k], env.target_upper[:k]
    obs = env.reset(seed=args.seed)
    live = np.ones(n, bool)  # still in its first episode
    success, leads, wound, touch = np.zeros(n), [], [], []
    with torch.no_grad():
        while live.any():
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=True)
            obs, _, _, _, info = env.step(actions)
            done = info["done"].numpy()
            q = env.target_q[:, :k]
            t = env.targets[:, :k]
            low, high = np.isclose(t, lo) & (q - lo > WOUND), np.isclose(t, hi) & (hi - q > WOUND)
            at_limit = low | high
            ok = live & ~done  # a done env's readings are its next episode's
            leads.append(np.abs(t - q)[ok])
            wound.append(at_limit[ok])
            touch.append(table_contacts(env)[ok])
            success[live & done] = info["success"].numpy()[live & done]
            live &= ~done
    leads, wound, touch = np.concatenate(leads), np.concatenate(wound), np.concatenate(touch)
    bound = env.task.arm_target_bound
    print(
        f"{cfg.task}, {args.run_dir} (iteration {ckpt['iteration']}), {n} envs, one episode "
        f"each, arm_target_bound {bound}: success {success.mean():.3f}; {len(leads)} steps"
    )
    print("joint  lead median  lead p90  lead max  target wound up at a limit (share of steps)")
    for j in range(k):
        print(
            f"{j + 1:5d}  {np.median(leads[:, j]):11.2f}  {np.percentile(leads[:, j], 90):8.2f}  "
            f"{leads[:, j].max():8.2f}  {wound[:, j].mean():.2f}"
        )
    print(
        f"largest arm lead per step: median {np.median(leads.max(1)):.2f} rad, "
        f"p90 {np.percentile(leads.max(1), 90):.2f}; hand or fingers on the table in "
        f"{touch.mean():.2f} of steps"
    )
    env.close()


if __name__ == "__main__":
    main()
