"""Whether a trained Pick/Move policy stops at the goal or passes through it
(docs/notes/oracle-v0.md). The policy acts for one episode per env (deterministically unless
`--sample`); per env: does the object come within the success distance of the goal, and after it
first does, for what share of the remaining steps it stays within, the longest stay (the success
needs 10 steps in a row), the median distance and whether the object is still in the hand (a
finger point within the `held` distance of its centre). For the envs that never come within:
their closest approach. For every env whose episode lasts, whether policy and arm have come to a
stop over its last `--tail` steps: every arm joint's target stays within `STILL_TARGET` rad (a
target pinned at a joint limit counts as still, whatever the action pushing it) and the object
within `STILL_MOVE` m on every axis; with deterministic actions such a stop is a fixed point of
policy and arm, and its distance to the goal is where the policy settles.

    python diagnostics/goal_stay.py RUN_DIR [--envs 32] [--seed 5] [--sample] [--tail 100]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mvp.envs.core import SUCCESS_STEPS
from mvp.envs.tasks.pick import HELD_DIST
from mvp.rl.build import model_obs
from mvp.rl.evaluate import load_policy

STILL_TARGET = 0.01  # rad: each arm target's range over the tail
STILL_MOVE = 0.005  # m: the object's path over the tail fits in a box this wide on every axis


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in `flags`."""
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--envs", type=int, default=32)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--sample", action="store_true", help="sampled actions, not the mean")
    ap.add_argument("--tail", type=int, default=100, help="last steps checked for a stop")
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    ckpt, cfg, env, model, encoder = load_policy(args.run_dir, args.envs, args.seed)
    task, n, steps = env.task, args.envs, env.episode_length
    if "held" not in task.criteria_names:
        env.close()
        raise SystemExit(f"{args.run_dir} is a {cfg.task} run, not a Pick or Move task")
    if not 0 < args.tail < steps - 1:
        env.close()
        ap.error(f"--tail must be between 1 and {steps - 2} (the episode has {steps} steps)")
    near = task.setup.success_dist
    dist, finger = np.full((steps, n), np.nan), np.full((steps, n), np.nan)
    k = env.robot.arm_actions
    arm, pos = np.full((steps, n, k), np.nan), np.full((steps, n, 3), np.nan)
    obs, live = env.reset(seed=args.seed), np.ones(n, bool)  # live: still in its first episode
    with torch.no_grad():
        for t in range(steps):
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=not args.sample)
            obs, _, _, _, info = env.step(actions)
            done = info["done"].numpy()
            ok = live & ~done  # a done env's readings are its next episode's
            dist[t, ok] = task.goal_distance(env.readings)[ok]
            finger[t, ok] = task.nearest_finger(env.readings)[ok]
            arm[t, ok] = env.targets[ok, :k]
            pos[t, ok] = task.object_pos(env.readings)[ok]
            live &= ~done
            if not live.any():
                break
    env.close()
    reached = np.nanmin(dist, 0) <= near
    actions = "sampled" if args.sample else "mean"
    print(
        f"{cfg.task}, {args.run_dir} (iteration {ckpt['iteration']}), {n} envs, one episode each, "
        f"{actions} actions: {reached.sum()} come within {near} m of the goal"
    )
    print("env  first step  share within after  longest stay  median dist after  in hand after")
    stays = []
    for i in np.flatnonzero(reached):
        t0 = int(np.argmax(dist[:, i] <= near))
        after, hand = dist[t0:, i], finger[t0:, i]
        after, hand = after[~np.isnan(after)], hand[~np.isnan(hand)]
        stays.append(longest_run(after <= near))
        print(
            f"{i:3d}  {t0:10d}  {np.mean(after <= near):17.2f}  {stays[-1]:12d}  "
            f"{np.median(after):17.3f}  {np.mean(hand <= HELD_DIST):13.2f}"
        )
    print(
        f"stays of at least {SUCCESS_STEPS} steps: {sum(s >= SUCCESS_STEPS for s in stays)} of "
        f"{len(stays)}; never within: {n - reached.sum()}, closest approach (m) "
        f"{np.round(np.sort(np.nanmin(dist, 0)[~reached]), 3).tolist()}"
    )
    end = steps - 1  # the last step's readings are the next episode's (time-out reset)
    tail = slice(end - args.tail, end)
    lasted = ~np.isnan(dist[tail]).any(0)  # in its first episode to the end
    still = [
        i
        for i in np.flatnonzero(lasted)
        if np.ptp(arm[tail, i], axis=0).max() < STILL_TARGET
        and np.ptp(pos[tail, i], axis=0).max() < STILL_MOVE
    ]
    print(
        f"stopped over the last {args.tail} steps (arm targets within {STILL_TARGET} rad, "
        f"object within {STILL_MOVE} m): {len(still)} of the {lasted.sum()} episodes that last; "
        f"their object's distance to the goal (m) "
        f"{np.round(np.sort(dist[end - 1, still]), 3).tolist()}"
    )


if __name__ == "__main__":
    main()
