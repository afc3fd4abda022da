"""The batched env contract, for every registered task."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from mvp.envs import TASKS, PixMCEnv, UnknownTaskError, make_task
from mvp.envs.core import SUCCESS_STEPS, Latch
from mvp.envs.tasks.base import Readings, inverse_distance

N = 3


@pytest.fixture(scope="module", params=list(TASKS))
def env(request: pytest.FixtureRequest) -> PixMCEnv:
    e = PixMCEnv(request.param, N, obs=("pixels", "proprio", "state"), image_size=32, seed=0)
    yield e
    e.close()


def test_reset_and_step_shapes(env: PixMCEnv) -> None:
    obs = env.reset(seed=1)
    assert obs["pixels"].shape == (N, 3, 32, 32) and obs["pixels"].dtype == torch.uint8
    assert obs["proprio"].shape == (N, 2 * env.robot.dof) and obs["proprio"].dtype == torch.float32
    assert obs["state"].shape == (N, env.state_dim)
    assert obs["pixels"].float().std() > 5  # the camera sees a scene, not a blank frame
    rng = np.random.default_rng(0)
    for actions in (np.zeros((N, env.action_dim)), rng.uniform(-1, 1, (N, env.action_dim))):
        obs, reward, terminated, truncated, info = env.step(actions)
        assert reward.shape == (N,) and torch.isfinite(reward).all()
        assert terminated.dtype == torch.bool and truncated.dtype == torch.bool
        assert all(torch.isfinite(v).all() for v in obs.values() if v.dtype != torch.uint8)
        assert info["success"].shape == (N,)
        total = sum(info["reward_terms"].values())
        torch.testing.assert_close(total, reward)
        assert set(info["final_obs"]) == set(obs)


def test_proprio_formula(env: PixMCEnv) -> None:
    env.reset(seed=2)
    r = env.readings
    d = env.datas[0]
    q = d.qpos[env._qpos_adr]
    np.testing.assert_allclose(r.q[0], q, atol=1e-9)
    expected = 2 * (q - env.joint_lower) / (env.joint_upper - env.joint_lower) - 1
    np.testing.assert_allclose(env.proprio(r)[0, : env.robot.dof], expected, atol=1e-9)


def test_action_penalty_uses_clipped_actions(env: PixMCEnv) -> None:
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.full((N, env.action_dim), 2.0))
    expected = -0.01 * env.action_dim
    np.testing.assert_allclose(info["reward_terms"]["action_penalty"].numpy(), expected, rtol=1e-6)


def test_delta_target_rule(env: PixMCEnv) -> None:
    env.reset(seed=4)
    before = env.targets.copy()
    env.step(np.ones((N, env.action_dim)))
    step = np.array([a.speed_scale for a in env.robot.actions]) * 7.5 / 60
    np.testing.assert_allclose(env.targets, np.minimum(before + step, env.target_upper))


def test_determinism_same_seed() -> None:
    name = next(iter(TASKS))
    rng = np.random.default_rng(7)
    with (
        PixMCEnv(name, 2, obs=("pixels", "state"), image_size=32, seed=5) as a,
        PixMCEnv(name, 2, obs=("pixels", "state"), image_size=32, seed=5) as b,
        PixMCEnv(name, 2, obs=("state",), seed=6) as c,
    ):
        assert not torch.equal(a.reset(seed=5)["state"], c.reset(seed=6)["state"])
        b.reset(seed=5)
        for _ in range(5):
            act = rng.uniform(-1, 1, (2, a.action_dim))
            oa, ra, *_ = a.step(act)
            ob, rb, *_ = b.step(act)
            assert torch.equal(oa["state"], ob["state"]) and torch.equal(oa["pixels"], ob["pixels"])
            assert torch.equal(ra, rb)


@pytest.mark.parametrize("name", list(TASKS))
def test_truncation_at_episode_length(name: str) -> None:
    with PixMCEnv(name, 1, obs=("state",), seed=0) as e:
        zeros = np.zeros((1, e.action_dim))
        for step in range(1, e.episode_length + 1):
            obs, _, terminated, truncated, info = e.step(zeros)
            assert not terminated.any()
            assert bool(truncated[0]) == (step == e.episode_length)
        assert e.episode_step[0] == 0  # reset inside the step
        assert not torch.equal(info["final_obs"]["state"], obs["state"])
        assert info["episode_length"][0] == e.episode_length


@pytest.mark.parametrize("name", list(TASKS))
def test_arm_on_table_terminates(name: str) -> None:
    with PixMCEnv(name, 1, obs=("state",), seed=0) as e:
        d = e.datas[0]
        # Tilt the shoulder forward until the upper arm lies on the table.
        q = d.qpos.copy()
        q[e._qpos_adr[1]] = e.joint_upper[1]
        q[e._qpos_adr[3]] = -0.1 if name.startswith("Franka") else 0.0
        d.qpos[:] = q
        mujoco.mj_forward(e.model, d)
        e.targets[0] = q[e._qpos_adr][e._action_joint]
        _, _, terminated, truncated, info = e.step(np.zeros((1, e.action_dim)))
        assert bool(info["arm_contact"][0]) and bool(terminated[0]) and not bool(truncated[0])


def _constructed(task, points: dict[str, np.ndarray]) -> Readings:
    n = len(next(iter(points.values())))
    return Readings(
        q=np.zeros((n, task.robot.dof)),
        qd=np.zeros((n, task.robot.dof)),
        points=points,
        touch=np.zeros((n, 7)),
        extra={},
    )


@pytest.mark.parametrize("name", ["FrankaReach", "KukaReach"])
def test_reach_reward_terms_at_constructed_states(name: str) -> None:
    task = make_task(name)
    task.num_envs = 3
    task.goal = np.array([[0.5, 0.0, 0.7]] * 3)
    d = np.array([0.0, 0.03, 0.2])
    p = task.goal - np.stack([d, np.zeros(3), np.zeros(3)], axis=1)
    r = _constructed(task, {task.robot.reach_point: p})
    terms = task.reward_terms(r)
    np.testing.assert_allclose(terms["distance"], 0.08 / (0.04 + d))
    np.testing.assert_allclose(terms["goal_bonus"], [0.2, 0.2, 0.0])
    np.testing.assert_array_equal(task.success(r), [True, True, False])
    np.testing.assert_allclose(task.features(r)[:, 6:], task.goal - p)
    np.testing.assert_allclose(inverse_distance(np.array([0.001]), 0.04, 0.02), 1 / 0.06)


@pytest.mark.parametrize("name", ["FrankaReach", "KukaReach"])
def test_reach_reward_in_env_and_success_latch(name: str) -> None:
    with PixMCEnv(name, 1, obs=("state",), seed=0) as e:
        zeros = np.zeros((1, e.action_dim))
        # Goal at a known distance: reward term equals the formula on the next readings.
        p = e.readings.points[e.robot.reach_point]
        e.task.set_goal(np.array([0]), p + np.array([0.0, 0.0, 0.1]), e.datas)
        _, _, _, _, info = e.step(zeros)
        dist = np.linalg.norm(e.task.goal - e.readings.points[e.robot.reach_point], axis=-1)
        np.testing.assert_allclose(
            info["reward_terms"]["distance"].numpy(), 0.08 / (0.04 + dist), rtol=1e-5
        )
        assert e.criteria_names == ("once",) and info["criteria"]["once"].item() == 0.0
        # Goal on the hand: success after exactly SUCCESS_STEPS steps, then latched; `once`
        # from the first of them.
        for step in range(1, SUCCESS_STEPS + 1):
            p = e.readings.points[e.robot.reach_point]
            e.task.set_goal(np.array([0]), p, e.datas)
            _, _, _, _, info = e.step(zeros)
            assert float(info["success"][0]) == float(step >= SUCCESS_STEPS), step
            assert info["criteria"]["once"].item() == 1.0
        e.task.set_goal(np.array([0]), p + 0.3, e.datas)
        _, _, _, _, info = e.step(zeros)
        assert float(info["success"][0]) == 1.0
        # A new episode: one step at the goal, then away, is `once` but not success.
        e.reset(seed=1)
        p = e.readings.points[e.robot.reach_point]
        e.task.set_goal(np.array([0]), p, e.datas)
        e.step(zeros)
        e.task.set_goal(np.array([0]), p + 0.3, e.datas)
        for _ in range(SUCCESS_STEPS):
            _, _, _, _, info = e.step(zeros)
        assert info["success"].item() == 0.0 and info["criteria"]["once"].item() == 1.0


def test_a_task_criterion_may_not_take_the_envs_name() -> None:
    task = make_task("FrankaReach")
    task.criteria_names = ("once",)
    with pytest.raises(ValueError, match="'once' is taken by the env's own criterion"):
        PixMCEnv(task, 1)


def test_unknown_task_lists_names() -> None:
    with pytest.raises(UnknownTaskError) as err:
        PixMCEnv("FrankaRaech", 1)
    for name in TASKS:
        assert name in str(err.value)


def test_bad_actions() -> None:
    name = next(iter(TASKS))
    with (
        PixMCEnv(name, 2, obs=("state",), seed=0) as e,
        PixMCEnv(name, 2, obs=("state",), seed=0) as twin,
    ):
        with pytest.raises(ValueError, match="shape"):
            e.step(np.zeros((2, e.action_dim + 1)))
        qpos = e.datas[0].qpos.copy()
        targets = e.targets.copy()
        bad = np.zeros((2, e.action_dim))
        bad[1, 0] = np.nan
        with pytest.raises(ValueError, match="NaN"):
            e.step(torch.from_numpy(bad))
        np.testing.assert_array_equal(e.datas[0].qpos, qpos)
        np.testing.assert_array_equal(e.targets, targets)
        act = np.full((2, e.action_dim), 0.5)
        oa, ra, *_ = e.step(act)
        ob, rb, *_ = twin.step(act)
        assert torch.equal(oa["state"], ob["state"]) and torch.equal(ra, rb)
    with pytest.raises(ValueError, match="observation"):
        PixMCEnv(name, 1, obs=("depth",))


def test_final_obs_keeps_pre_reset_pixels() -> None:
    name = next(iter(TASKS))
    with PixMCEnv(name, 2, obs=("pixels",), image_size=16, seed=0) as e:
        zeros = np.zeros((2, e.action_dim))
        for _ in range(e.episode_length - 1):
            last, *_ = e.step(zeros)
        obs, _, _, truncated, info = e.step(zeros)
        assert truncated.all()
        # The final frame is the continuation of the episode, not the freshly reset scene.
        final = info["final_obs"]["pixels"].float()
        assert (final - last["pixels"].float()).abs().mean() < (
            obs["pixels"].float() - final
        ).abs().mean()


def test_latch_counts_consecutive_steps_and_holds_until_reset() -> None:
    latch = Latch(2)
    both, only_0, only_1 = np.array([True, True]), np.array([True, False]), np.array([False, True])
    for _ in range(SUCCESS_STEPS - 1):
        latch.update(both)
    latch.update(only_0)  # env 1 breaks its streak one step short
    np.testing.assert_array_equal(latch.reached, [True, False])
    for _ in range(SUCCESS_STEPS - 1):
        latch.update(only_1)  # env 0 now fails, env 1 starts over
    np.testing.assert_array_equal(latch.reached, [True, False])  # env 0 stays reached
    latch.update(only_1)
    np.testing.assert_array_equal(latch.reached, [True, True])
    latch.reset(np.array([0]))
    np.testing.assert_array_equal(latch.reached, [False, True])
    np.testing.assert_array_equal(latch.count, [0, SUCCESS_STEPS])
    with pytest.raises(ValueError, match="does not fit 2 envs"):
        latch.set(np.zeros(3, np.int64), np.zeros(3, bool))
    once = Latch(2, steps=1)
    once.update(only_1)
    once.update(only_0)
    np.testing.assert_array_equal(once.reached, [True, True])


@pytest.mark.parametrize("name", ["FrankaReach", "KukaCabinet", "FrankaCabinet", "KukaMove"])
def test_raw_and_weighted_terms_both_reported(make_env, name: str) -> None:
    """Each weighted term is its robot's weight times the raw term the env also reports."""
    env = make_env(name, num_envs=2)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros((2, env.action_dim), dtype=np.float32))
    raw, weighted = info["raw_terms"], info["reward_terms"]
    assert set(weighted) == set(raw) | {"action_penalty"}
    weights = env.task.weights.terms()
    for k, v in raw.items():
        np.testing.assert_allclose(weighted[k].numpy(), weights[k] * v.numpy(), rtol=1e-6)
    np.testing.assert_allclose(sum(weighted.values()).numpy(), reward.numpy(), rtol=1e-5)
    assert type(env.task).robots.keys() == {"franka", "kuka"}
