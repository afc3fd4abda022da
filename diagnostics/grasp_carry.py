"""Can a trained Pick/Move policy's grasp carry the object (docs/notes/oracle-v0.md)? The policy
acts alone (deterministic) for `--park-steps`, by when it holds the object; then the scripted
solver's inverse kinematics (mvp.envs.scripted) moves the hand by the object's remaining error to
the goal at `--speed` metres per step (the solver's own carry: 0.004, i.e. 0.24 m/s), while the
policy keeps choosing the gripper action. Per env: the pinch axis at the hand-off (the angle of
lf - rf above the horizontal: 0 a side pinch as the solver's, 90 one finger over the object and
one under it), the object's height then and at the end, its final distance to the goal and to the
nearest finger point; then how many envs still hold it (nearest finger within HELD_DIST).

    python diagnostics/grasp_carry.py RUN_DIR [--envs 16] [--seed 7] [--park-steps 120]
        [--steps 180] [--speed 0.004] [--move goal|up|side|still]

`--move up` carries straight up to the goal's height, `side` only across to the goal's x-y,
`still` holds the hand where it is (a control for the hand-off itself). Franka only (the solver
steers the Franka hand point; the Kuka hand has no single gripper action to keep).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mvp.envs.scripted import Command, MoveSolver
from mvp.envs.tasks.pick import GOAL_HEIGHT, HELD_DIST
from mvp.rl.build import model_obs
from mvp.rl.evaluate import load_policy

MOVES = ("goal", "up", "side", "still")


def hand_target(move: str, hand: np.ndarray, obj: np.ndarray, goal: np.ndarray, hold: np.ndarray):
    """Where the hand point should go for one env: moved by the object's error to the goal, its
    vertical or horizontal part, or kept at `hold`."""
    error = goal - obj
    if move == "up":
        error = error * (0.0, 0.0, 1.0)
    elif move == "side":
        error = error * (1.0, 1.0, 0.0)
    elif move == "still":
        return hold
    return hand + error


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--park-steps", type=int, default=120)
    ap.add_argument("--steps", type=int, default=180, help="steps of the carry")
    ap.add_argument("--speed", type=float, default=0.004, help="metres per step (60 per second)")
    ap.add_argument("--move", choices=MOVES, default="goal")
    args = ap.parse_args()
    ckpt, cfg, env, model, encoder = load_policy(args.run_dir, args.envs, args.seed)
    task, n = env.task, args.envs
    if env.robot.name != "franka" or "held" not in task.criteria_names:
        env.close()
        raise SystemExit(f"{args.run_dir} is a {cfg.task} run: this needs FrankaPick or FrankaMove")
    goal = getattr(task, "goal", None)
    solver = MoveSolver(env)
    obs = env.reset(seed=args.seed)
    ended = np.zeros(n, bool)
    with torch.no_grad():
        for t in range(1, args.park_steps + args.steps + 1):
            actions, _, _ = model.act(model_obs(obs, encoder), deterministic=True)
            r = env.readings
            obj = task.object_pos(r)
            if t == args.park_steps + 1:  # hand-off: the IK plans from the measured arm
                for i in range(n):
                    solver.q_des[i] = env.datas[i].qpos[solver.arm_qpos]
                hold = r.points["hand"].copy()
                axis = r.points["lf"] - r.points["rf"]
                tilt = np.degrees(np.arcsin(np.abs(axis[:, 2]) / np.linalg.norm(axis, axis=1)))
                z_start = obj[:, 2].copy()
                if goal is None:  # Pick: straight up to the goal height
                    goal = np.c_[obj[:, :2], np.full(n, GOAL_HEIGHT)]
            if t > args.park_steps:
                a = actions.numpy().copy()
                for i in range(n):
                    target = hand_target(args.move, r.points["hand"][i], obj[i], goal[i], hold[i])
                    grip = np.clip(a[i, 7:8], -1.0, 1.0)
                    a[i] = solver._action(i, Command(target, None, grip, args.speed))
                actions = torch.as_tensor(np.clip(a, -1.0, 1.0), dtype=torch.float32)
            obs, _, _, _, info = env.step(actions)
            ended |= info["done"].numpy()  # a done env's readings are its next episode's
    r = env.readings
    obj = task.object_pos(r)
    og = np.linalg.norm(goal - obj, axis=1)
    near = task.nearest_finger(r)
    print(
        f"{cfg.task}, {args.run_dir} (iteration {ckpt['iteration']}), {n} envs: policy for "
        f"{args.park_steps} steps, then the IK moves the hand ({args.move}) at {args.speed} m/step "
        f"for {args.steps} steps with the policy's gripper action"
    )
    print("env  pinch tilt (deg)  z at hand-off  z at end  og_d at end  nearest finger")
    for i in range(n):
        note = "  (episode ended)" if ended[i] else ""
        print(
            f"{i:3d}  {tilt[i]:16.0f}  {z_start[i]:13.3f}  {obj[i, 2]:8.3f}  {og[i]:11.3f}  "
            f"{near[i]:14.3f}{note}"
        )
    kept = (near <= HELD_DIST) & ~ended
    print(
        f"held at the end: {int(kept.sum())} of {n}; median pinch tilt {np.median(tilt):.0f} deg; "
        f"within 0.04 of the goal: {int(((og <= 0.04) & kept).sum())}"
    )
    env.close()


if __name__ == "__main__":
    main()
