"""Does a trained Move policy read the goal? How much its mean action moves with each part of the
oracle state, measured on the states its own deterministic episodes visit
(docs/notes/oracle-v0.md).

For every visited state s, the Jacobian J = d mean_action / d s (through the whole actor, its
input normalisation included), each column scaled by that feature's standard deviation over the
visited states: the change of the action for a typical variation of the feature. Printed per
feature group — proprio (joint positions, velocities), the finger and object features, the goal
and goal - object — as the RMS over states, action dimensions and the group's features, for all
visited states and for those with the object lifted (where only the goal says where to go).
Then what the reading does: over the lifted states, the least-squares slope of the object's
position on the goal's, per axis (1: the object goes where the goal is; 0: wherever the goal is,
as a policy blind to it), and the mean distance to the goal.

    python diagnostics/goal_sensitivity.py RUN_DIR [--envs 16] [--steps 300] [--seed 7]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mvp.rl.evaluate import load_policy


def group_sensitivity(jacobians: torch.Tensor, std: torch.Tensor, groups: dict[str, slice]):
    """RMS of the std-scaled Jacobian (S, A, D) over states, actions and each group's features."""
    scaled = jacobians * std  # (S, A, D)
    return {name: float(scaled[..., sl].pow(2).mean().sqrt()) for name, sl in groups.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    _, cfg, env, model, _ = load_policy(args.run_dir, args.envs, args.seed)
    try:
        if cfg.obs != "state" or not cfg.task.endswith("Move"):
            raise SystemExit(f"{args.run_dir} is a {cfg.task} ({cfg.obs}) run, not a Move task")
        task, proprio = env.task, env.proprio_dim
        dof = proprio // 2
        groups = {
            "joint positions": slice(0, dof),
            "joint velocities": slice(dof, proprio),
            "fingers and object": slice(proprio, env.state_dim - 6),
            "goal": slice(env.state_dim - 6, env.state_dim - 3),
            "goal - object": slice(env.state_dim - 3, env.state_dim),
        }
        states, lifted, objects, goals = [], [], [], []
        obs = env.reset(seed=args.seed)
        with torch.no_grad():
            for _ in range(args.steps):
                state = obs["state"].float()
                states.append(state.clone())
                lifted.append(torch.as_tensor(task.lifted(env.readings)))
                objects.append(task.object_pos(env.readings).copy())
                goals.append(task.goal.copy())
                actions, _, _ = model.act({"state": state}, deterministic=True)
                obs, *_ = env.step(actions)
    finally:
        env.close()
    s = torch.cat(states)
    up = torch.cat(lifted).bool()

    # States are independent rows: the gradient of a column sum is each row's own Jacobian row.
    x = s.clone().requires_grad_(True)
    mean = model.actor(model.input({"state": x}))  # (S, A)
    rows = [
        torch.autograd.grad(mean[:, a].sum(), x, retain_graph=True)[0] for a in range(mean.shape[1])
    ]
    jac = torch.stack(rows, 1)  # (S, A, D)
    std = s.std(0)
    print(f"{cfg.task}, {args.run_dir}: {len(s)} states ({int(up.sum())} with the object lifted)")
    all_states = group_sensitivity(jac, std, groups)
    lifted_states = group_sensitivity(jac[up], std, groups) if up.any() else {}
    print(f"{'features':22s} {'all states':>11s} {'lifted':>8s}")
    for name in groups:
        print(f"{name:22s} {all_states[name]:11.4f} {lifted_states.get(name, np.nan):8.4f}")
    obj, goal = np.concatenate(objects)[up.numpy()], np.concatenate(goals)[up.numpy()]
    if len(obj) > 1:
        g = goal - goal.mean(0)
        slope = (g * (obj - obj.mean(0))).sum(0) / (g * g).sum(0)
        dist = np.linalg.norm(goal - obj, axis=1).mean()
        x_, y_, z_ = slope
        print(
            f"object on goal, lifted states: slope x {x_:.2f} y {y_:.2f} z {z_:.2f}; "
            f"mean distance {dist:.3f} m"
        )


if __name__ == "__main__":
    main()
