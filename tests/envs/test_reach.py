"""FrankaReach / KukaReach against the task contract (docs/tasks.md, Reach):
reward 0.08 / (0.04 + d) + 0.4 * (0.5 if d <= 0.04) - 0.01 sum(a^2), success d <= 0.04 held for
10 consecutive steps and latched, features (p, goal, goal - p)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from mvp.envs import TASKS, PixMCEnv, make_task
from mvp.envs.tasks import Readings
from mvp.envs.tasks.reach import Reach

REACH_TASKS = [name for name in TASKS if isinstance(make_task(name), Reach)]
GOAL_CENTER = {"franka": (0.55, 0.0, 0.7), "kuka": (0.45, 0.0, 0.65)}
GOAL_RANGE = np.array([0.2, 0.3, 0.2])
SUCCESS_STEPS = 10
FAR = np.array([0.0, 0.0, 0.25])


def expected_terms(d: np.ndarray) -> dict[str, np.ndarray]:
    return {"distance": 0.08 / (0.04 + d), "goal_bonus": 0.4 * 0.5 * (d <= 0.04)}


def readings(task: Reach, p: np.ndarray) -> Readings:
    n, dof = len(p), task.robot.dof
    zeros = np.zeros((n, dof))
    touch = np.zeros((n, len(task.robot.arm_bodies)))
    return Readings(q=zeros, qd=zeros, points={task.robot.reach_point: p}, touch=touch, extra={})


def reach_point(env: PixMCEnv) -> np.ndarray:
    return env.readings.points[env.robot.reach_point].copy()


def reach_sites(env: PixMCEnv) -> list[str]:
    """The scene sites whose mean is the reach point (the Franka `hand` is the lf/rf midpoint)."""
    point = env.robot.reach_point
    return [f"point:{p}" for p in ([point] if point in env.robot.points else ["lf", "rf"])]


def goal_body(env: PixMCEnv) -> int:
    return mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "goal")


@pytest.mark.parametrize("task", REACH_TASKS)
def test_reward_terms_at_constructed_distances(task: str) -> None:
    reach = make_task(task)
    rng = np.random.default_rng(0)
    d = np.array([0.0, 0.01, 0.039, 0.041, 0.1, 0.7])
    direction = rng.normal(size=(len(d), 3))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    p = rng.uniform([0.3, -0.3, 0.5], [0.8, 0.3, 0.9], (len(d), 3))
    reach.num_envs = len(d)
    reach.goal = p + d[:, None] * direction
    r = readings(reach, p)

    terms = reach.reward_terms(r)
    assert set(terms) == {"distance", "goal_bonus"}
    for name, value in expected_terms(d).items():
        np.testing.assert_allclose(terms[name], value, rtol=1e-9, err_msg=name)
    np.testing.assert_array_equal(terms["goal_bonus"], [0.2, 0.2, 0.2, 0, 0, 0])
    np.testing.assert_allclose(terms["distance"][0], 2.0)  # 0.08 / 0.04 at the goal
    np.testing.assert_array_equal(reach.success(r), [True, True, True, False, False, False])
    np.testing.assert_array_equal(reach.terminated(r), np.zeros(len(d), dtype=bool))
    features = reach.features(r)
    assert features.shape == (len(d), reach.feature_dim) == (len(d), 9)
    np.testing.assert_allclose(features, np.concatenate([p, reach.goal, reach.goal - p], -1))


@pytest.mark.parametrize("task", REACH_TASKS)
def test_reward_in_env_matches_formula(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=3, obs=("proprio", "state"))
    env.reset(seed=0)
    ids = np.arange(env.num_envs)
    offsets = np.array([[0.1, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, -0.3]])
    goal = reach_point(env) + offsets
    env.task.set_goal(ids, goal, env.datas)
    body = goal_body(env)
    for i, d in enumerate(env.datas):
        np.testing.assert_allclose(d.mocap_pos[env.model.body_mocapid[body]], goal[i])

    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (env.num_envs, env.action_dim))
    obs, reward, terminated, _, info = env.step(actions)
    assert env.episode_step.tolist() == [1, 1, 1]  # same episode: readings are of this step
    p = reach_point(env)
    dist = np.linalg.norm(goal - p, axis=-1)
    assert dist[1] <= 0.04 < dist[0]  # the constructed states straddle the goal radius
    expected = expected_terms(dist)
    expected["action_penalty"] = -0.01 * (actions**2).sum(-1)
    terms = info["reward_terms"]
    assert set(terms) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(terms[name].numpy(), value, rtol=1e-5, atol=1e-6, err_msg=name)
    np.testing.assert_allclose(reward.numpy(), sum(expected.values()), rtol=1e-5, atol=1e-6)

    # The reach point is the scene's point sites, the goal marker sits at the goal, and the
    # oracle features are (p, goal, goal - p).
    for i, d in enumerate(env.datas):
        sites = [
            mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, s) for s in reach_sites(env)
        ]
        np.testing.assert_allclose(d.site_xpos[sites].mean(0), p[i], atol=1e-9)
        np.testing.assert_allclose(d.xpos[body], goal[i], atol=1e-12)
    features = obs["state"][:, env.proprio_dim :].numpy()
    np.testing.assert_allclose(features, np.concatenate([p, goal, goal - p], -1), atol=1e-6)


@pytest.mark.parametrize("task", REACH_TASKS)
def test_goal_reset_range(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=3, obs=("proprio", "state"))
    center = np.array(GOAL_CENTER[env.robot.name])
    body = goal_body(env)
    goals = []
    for seed in range(4):
        env.reset(seed=seed)
        goal = env.task.goal.copy()
        assert np.all(np.abs(goal - center) <= GOAL_RANGE + 1e-12)
        for i, d in enumerate(env.datas):
            np.testing.assert_allclose(d.xpos[body], goal[i], atol=1e-12)
        goals.append(goal)
    goals = np.concatenate(goals)
    assert len(np.unique(goals.round(6), axis=0)) == len(goals)
    # The goal has no collision: it never pushes the arm.
    geoms = np.flatnonzero(env.model.geom_bodyid == body)
    assert len(geoms) == 1
    g = geoms[0]
    assert env.model.geom_contype[g] == 0 and env.model.geom_conaffinity[g] == 0
    np.testing.assert_allclose(env.model.geom_size[g, 0], 0.04)
    np.testing.assert_allclose(env.model.geom_rgba[g, :3], (0.466, 0.674, 0.188))


@pytest.mark.parametrize("task", REACH_TASKS)
def test_success_latches_after_ten_consecutive_steps(shared_env, task: str) -> None:
    """env 0 holds the goal from step 1; env 1 holds it for 5 steps, misses one, then holds it.

    Success needs 10 consecutive steps (env 0: step 10, env 1: step 16), then stays 1 with the
    goal moved away until the episode ends, and is 0 again in the next episode."""
    env = shared_env(task, num_envs=2, obs=("proprio", "state"))
    env.reset(seed=1)
    ids = np.arange(2)
    zeros = np.zeros((2, env.action_dim))
    first = {0: SUCCESS_STEPS, 1: 6 + SUCCESS_STEPS}

    for t in range(1, env.episode_length + 1):
        at_goal = np.array([t <= first[0], t <= first[1] and t != 6])
        goal = reach_point(env) + np.where(at_goal[:, None], 0.0, FAR)
        env.task.set_goal(ids, goal, env.datas)
        _, _, terminated, truncated, info = env.step(zeros)
        assert not terminated.any()
        if t < env.episode_length:
            # the condition held exactly where it was constructed to
            np.testing.assert_array_equal(env.task.success(env.readings), at_goal, err_msg=str(t))
            bonus = info["reward_terms"]["goal_bonus"].numpy()
            np.testing.assert_allclose(bonus, 0.2 * at_goal)
        expected = [float(t >= first[0]), float(t >= first[1])]
        assert info["success"].tolist() == expected, f"step {t}"
        assert truncated.tolist() == [t == env.episode_length] * 2

    # A new episode started in the last step: its success is not latched.
    env.task.set_goal(ids, reach_point(env) + FAR, env.datas)
    _, _, _, _, info = env.step(zeros)
    assert info["success"].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("task", REACH_TASKS)
def test_reset_clears_success(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=2, obs=("proprio", "state"))
    env.reset(seed=2)
    ids = np.arange(2)
    zeros = np.zeros((2, env.action_dim))
    for _ in range(SUCCESS_STEPS):
        env.task.set_goal(ids, reach_point(env), env.datas)
        _, _, _, _, info = env.step(zeros)
    assert info["success"].tolist() == [1.0, 1.0]
    env.reset()
    env.task.set_goal(ids, reach_point(env), env.datas)
    _, _, _, _, info = env.step(zeros)
    assert info["success"].tolist() == [0.0, 0.0]
    assert torch.all(info["reward_terms"]["goal_bonus"] == 0.2)


@pytest.mark.parametrize("name", REACH_TASKS)
def test_reach_starts_from_its_lookout_pose_and_sees_the_goal(make_env, name: str) -> None:
    """Reach's arm starts from the lookout pose (the other tasks from the robot's default pose),
    from which the wrist camera sees most goals at reset; from the robot's default pose, whose
    hand starts inside the goal range, it saw about half of the Franka's."""
    env = make_env(name, num_envs=64)
    env.reset(seed=0)
    k = env.robot.arm_actions
    np.testing.assert_allclose(env.default_q[:k], Reach.robots[env.robot.name].lookout_pose)
    other = make_env(name.replace("Reach", "Pick"), num_envs=1)
    np.testing.assert_allclose(other.default_q[:k], env.robot.default_q[:k])
    np.testing.assert_allclose(env.default_q[k:], other.default_q[k:])  # hand / gripper
    assert env.in_wrist_view(env.task.goal).mean() >= 0.85
    v0 = make_env(make_task(name, version=0), num_envs=1)  # version 0: the robot's default pose
    np.testing.assert_allclose(v0.default_q, other.default_q)


def test_in_wrist_view_projects_through_the_camera(make_env) -> None:
    env = make_env("FrankaReach", num_envs=1)
    env.reset(seed=0)
    cam = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, "wrist")
    pos, rot = env.datas[0].cam_xpos[cam], env.datas[0].cam_xmat[cam].reshape(3, 3)
    ahead, right, up = -rot[:, 2], rot[:, 0], rot[:, 1]
    half = np.tan(np.deg2rad(env.model.cam_fovy[cam]) / 2)
    for point, seen in (
        (pos + 0.5 * ahead, True),
        (pos - 0.5 * ahead, False),  # behind the camera
        (pos + 0.5 * ahead + 0.5 * (half - 0.01) * right, True),  # just inside the edge
        (pos + 0.5 * ahead + 0.5 * (half + 0.01) * up, False),  # just outside it
    ):
        assert env.in_wrist_view(point[None]).tolist() == [seen]


def test_points_in_view_after_an_episode_ends_are_the_new_episodes(make_env) -> None:
    env = make_env("FrankaReach", num_envs=16)
    env.reset(seed=1)
    before = env.task.goal.copy()
    zeros = np.zeros((16, env.action_dim))
    for _ in range(env.episode_length):
        _, _, _, _, info = env.step(zeros)
    assert info["done"].all()  # truncated together, and reset in the same step
    assert not np.allclose(env.task.goal, before)
    seen = env.points_in_view()["goal"]
    np.testing.assert_array_equal(seen, env.in_wrist_view(env.task.goal))
