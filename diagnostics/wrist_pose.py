"""Search a robot's default arm pose for a wrist camera that sees the task: for each candidate
camera position and look-at point, inverse kinematics (damped least squares on the camera's
position and orientation, image up toward world up) finds arm joints, and the candidate is scored
by the share of each task's points of interest (Reach goals, Pick / Move objects, Move goals,
Cabinet handles, sampled from their reset ranges) that project inside the wrist image under the
reset's joint noise. Prints the best candidates; the pose chosen from them is the robot's
`default_q` (docs/tasks.md, "What the cameras see").

    python diagnostics/wrist_pose.py --robot franka [--samples 400] [--regions 'reach goal']
        [--xs 0.85 0.95 1.05] [--zs 0.9 1.0 1.1]
"""

from __future__ import annotations

import argparse
import itertools

import mujoco
import numpy as np

from mvp.envs import PixMCEnv
from mvp.envs.core import RESET_NOISE

# Reset ranges of the points of interest (docs/tasks.md): centre, half range.
REGIONS = {
    "franka": {
        "reach goal": ((0.55, 0.0, 0.7), (0.2, 0.3, 0.2)),
        "pick object": ((0.5, 0.0, 0.4225), (0.1, 0.2, 0.0)),
        "move goal": ((0.5, 0.0, 0.7), (0.1, 0.2, 0.1)),
        "cabinet handle": ((0.41, 0.0, 0.78), (0.075, 0.075, 0.05)),
    },
    "kuka": {
        "reach goal": ((0.45, 0.0, 0.65), (0.2, 0.3, 0.2)),
        "pick object": ((0.5, 0.0, 0.43), (0.1, 0.2, 0.0)),
        "move goal": ((0.5, 0.0, 0.7), (0.1, 0.2, 0.1)),
        "cabinet handle": ((0.41, 0.0, 0.78), (0.075, 0.075, 0.05)),
    },
}


def camera_frame(model: mujoco.MjModel, data: mujoco.MjData, cam: int):
    return data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3).copy()


def solve(env: PixMCEnv, q0: np.ndarray, pos: np.ndarray, look: np.ndarray) -> np.ndarray | None:
    """Arm joints putting the wrist camera at `pos` looking at `look`, image up toward +z."""
    model, data = env.model, mujoco.MjData(env.model)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "wrist")
    body = model.cam_bodyid[cam]
    k = env.robot.arm_actions
    adr = env._qpos_adr[:k]
    dof = env._qvel_adr[:k]
    lo, hi = env.joint_lower[:k], env.joint_upper[:k]
    back = pos - look
    back /= np.linalg.norm(back)  # the camera's +z (it looks along -z)
    right = np.cross(np.array([0.0, 0.0, 1.0]), back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    target = np.stack([right, up, back], axis=1)
    q = q0.copy()
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(300):
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        p, rot = camera_frame(model, data, cam)
        err_p = pos - p
        err_r = 0.5 * np.cross(rot.T, target.T).sum(axis=0)
        if np.linalg.norm(err_p) < 1e-4 and np.linalg.norm(err_r) < 1e-3:
            return q
        mujoco.mj_jac(model, data, jacp, jacr, p, body)
        jac = np.vstack([jacp[:, dof], 0.3 * jacr[:, dof]])
        err = np.concatenate([err_p, 0.3 * err_r])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 0.05**2 * np.eye(6), err)
        q = np.clip(q + dq, lo + 0.15, hi - 0.15)  # room for the reset noise inside the limits
    return None


def coverage(env: PixMCEnv, q: np.ndarray, rng: np.random.Generator, samples: int) -> dict:
    """Share of each region's sampled points in view, the arm's joints with the reset noise."""
    model, data = env.model, mujoco.MjData(env.model)
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "wrist")
    half = np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    k = env.robot.arm_actions
    adr = env._qpos_adr[:k]
    lo, hi = env.joint_lower[:k], env.joint_upper[:k]
    seen = {name: [] for name in REGIONS[env.robot.name]}
    for _ in range(samples):
        data.qpos[adr] = np.clip(q + rng.uniform(-RESET_NOISE, RESET_NOISE, k), lo, hi)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        p, rot = camera_frame(model, data, cam)
        for name, (centre, rng_half) in REGIONS[env.robot.name].items():
            point = np.asarray(centre) + rng.uniform(-1, 1, 3) * rng_half
            v = rot.T @ (point - p)
            ok = v[2] < 0 and abs(v[0] / -v[2]) <= half and abs(v[1] / -v[2]) <= half
            seen[name].append(ok)
    return {name: float(np.mean(v)) for name, v in seen.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", choices=("franka", "kuka"), default="franka")
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--regions", nargs="+", help="score these regions only, e.g. 'reach goal'")
    ap.add_argument("--xs", type=float, nargs="+", default=[0.75, 0.8, 0.85, 0.9])
    ap.add_argument("--zs", type=float, nargs="+", default=[0.8, 0.85, 0.9, 0.95, 1.0])
    args = ap.parse_args()
    if args.regions:
        unknown = set(args.regions) - set(REGIONS[args.robot])
        if unknown:
            ap.error(f"unknown regions {sorted(unknown)}; choose from {list(REGIONS[args.robot])}")
        REGIONS[args.robot] = {k: REGIONS[args.robot][k] for k in args.regions}
    task = "FrankaReach" if args.robot == "franka" else "KukaReach"
    with PixMCEnv(task, 1, obs=("state",)) as env:
        k = env.robot.arm_actions
        q_now = env.default_q[:k]
        rng = np.random.default_rng(0)
        now = coverage(env, q_now, rng, args.samples)
        print("current default:", " ".join(f"{n} {v:.2f}" for n, v in now.items()))
        results = []
        xs, zs = args.xs, args.zs
        looks = ((0.5, 0.0, 0.55), (0.5, 0.0, 0.6), (0.55, 0.0, 0.65), (0.45, 0.0, 0.6))
        for x, z, look in itertools.product(xs, zs, looks):
            q = solve(env, q_now, np.array([x, 0.0, z]), np.array(look))
            if q is None:
                continue
            cov = coverage(env, q, rng, args.samples)
            results.append((min(cov.values()), np.mean(list(cov.values())), x, z, look, q, cov))
        results.sort(key=lambda r: (-r[0], -r[1]))
        for worst, mean, x, z, look, q, cov in results[:8]:
            print(
                f"camera ({x}, 0, {z}) looking at {look}: worst {worst:.2f} mean {mean:.2f} "
                + " ".join(f"{n} {v:.2f}" for n, v in cov.items())
                + f"\n  q = {tuple(round(float(v), 3) for v in q)}"
            )


if __name__ == "__main__":
    main()
