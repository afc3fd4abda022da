"""Does a trained Pick/Move policy carry the object or bat it into the air
(docs/notes/oracle-v0.md)? For each env's first episode: the step the object first leaves the
table (lifted), its highest point, its fastest speed, the fastest finger-point speed and the
fastest arm joint (rad/s), the step it first flies free (lifted with every finger point more than
HELD_DIST from its centre), whether the episode met the spec's success and the `held` criterion,
and the object's distance to the goal (og_d: Pick the height to go, Move the 3-D distance) at its
closest and its median over the episode's second half; then how many episodes did each.

    python diagnostics/pick_flight.py RUN_DIR [--envs 16] [--seed 7] [--sample]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mvp.envs.core import POLICY_DT
from mvp.envs.tasks.fingers import finger_points
from mvp.envs.tasks.pick import HELD_DIST
from mvp.rl.build import model_obs
from mvp.rl.evaluate import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--sample", action="store_true", help="sampled actions, as in training")
    args = parser.parse_args()
    ckpt, cfg, env, model, encoder = load_policy(args.run_dir, args.envs, args.seed)
    task, n = env.task, args.envs
    if "held" not in task.criteria_names:
        env.close()
        raise SystemExit(f"{args.run_dir} is a {cfg.task} run, not a Pick or Move task")
    dof = task._dof_adr["object"]
    points = finger_points(task.robot)
    obs = env.reset(seed=args.seed)
    first_lift = np.full(n, -1)
    first_free = np.full(n, -1)
    top = np.zeros(n)
    obj_speed = np.zeros(n)
    hand_speed = np.zeros(n)
    joint_speed = np.zeros(n)
    arm = len(task.robot.arm_bodies)  # the arm's joints come first: Franka and Kuka 7
    ended = np.zeros(n, bool)
    success = np.zeros(n)
    held = np.zeros(n)
    og_d = np.full((task.episode_length, n), np.nan)
    last = np.stack([env.readings.points[p] for p in points], 1)
    with torch.no_grad():
        for t in range(1, task.episode_length + 1):
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=not args.sample)
            obs, _, _, _, info = env.step(actions)
            r = env.readings
            live = ~ended
            pos = np.stack([r.points[p] for p in points], 1)
            speed = np.linalg.norm(pos - last, axis=-1).max(1) / POLICY_DT
            last = pos
            obj = task.object_pos(r)
            vel = np.array([np.linalg.norm(d.qvel[dof : dof + 3]) for d in env.datas])
            near = task.nearest_finger(r)
            lifted = task.lifted(r)
            done = info["done"].numpy()
            step_live = live & ~done  # a done env's readings are its next episode's
            top[step_live] = np.maximum(top[step_live], obj[step_live, 2])
            obj_speed[step_live] = np.maximum(obj_speed[step_live], vel[step_live])
            hand_speed[step_live] = np.maximum(hand_speed[step_live], speed[step_live])
            qd = np.abs(r.qd[:, :arm]).max(1)
            joint_speed[step_live] = np.maximum(joint_speed[step_live], qd[step_live])
            og_d[t - 1, step_live] = task.goal_distance(r)[step_live]
            first_lift[step_live & lifted & (first_lift < 0)] = t
            first_free[step_live & lifted & (near > HELD_DIST) & (first_free < 0)] = t
            ended_now = live & done
            success[ended_now] = info["success"].numpy()[ended_now]
            held[ended_now] = info["criteria"]["held"].numpy()[ended_now]
            ended |= done
            if ended.all():
                break
    env.close()
    mode = "sampled" if args.sample else "deterministic"
    print(f"{cfg.task}, checkpoint at iteration {ckpt['iteration']}, {n} envs, {mode} actions")
    closest = np.nanmin(og_d, axis=0)
    late = og_d[task.episode_length // 2 :]
    median = np.array(
        [np.median(c[~np.isnan(c)]) if (~np.isnan(c)).any() else np.nan for c in late.T]
    )
    print(
        "env  lifted@  free@  top z  max obj m/s  max finger m/s  max joint rad/s  success  held"
        "  min og_d  median og_d (2nd half)"
    )
    for e in range(n):
        print(
            f"{e:3d}  {first_lift[e]:7d}  {first_free[e]:5d}  {top[e]:5.2f}  {obj_speed[e]:11.2f}"
            f"  {hand_speed[e]:14.2f}  {joint_speed[e]:15.2f}"
            f"  {int(success[e]):7d}  {int(held[e]):4d}"
            f"  {closest[e]:8.3f}  {median[e]:8.3f}"
        )
    print(
        f"lifted {np.mean(first_lift > 0):.2f}, flew free {np.mean(first_free > 0):.2f}, "
        f"success {success.mean():.2f}, held {held.mean():.2f} (of {n} episodes)"
    )


if __name__ == "__main__":
    main()
