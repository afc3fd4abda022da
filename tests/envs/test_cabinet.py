"""FrankaCabinet / KukaCabinet against the task contract (docs/tasks.md, Cabinet): the
reward terms, success and oracle features at constructed states, then the same in the env with the
drawer opened through its joint and the handle read back through its sensor."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mvp.envs import PixMCEnv, make_task
from mvp.envs.core import SUCCESS_STEPS
from mvp.envs.tasks import Readings
from mvp.envs.tasks.cabinet import Cabinet

HANDLE_AT_CENTRE = np.array([0.41, 0.0, 0.78])
ROOT_CENTER = np.array([0.05, 0.0, 0.45])
ROOT_RANGE = np.array([0.075, 0.075, 0.05])
TIPS = ("index", "middle", "ring", "thumb")


def readings(task: Cabinet, points: dict[str, np.ndarray], h: np.ndarray, open_: np.ndarray):
    n, dof = len(h), task.robot.dof
    points = dict(points)
    if "lf" in points:
        points["hand"] = 0.5 * (points["lf"] + points["rf"])
    return Readings(
        q=np.zeros((n, dof)),
        qd=np.zeros((n, dof)),
        points=points,
        touch=np.zeros((n, len(task.robot.arm_bodies))),
        extra={"handle": h, "open": open_[:, None]},
    )


def franka_expected(lf, rf, h, open_) -> dict[str, np.ndarray]:
    """The spec's Franka reward, written out independently of the task code."""
    d_l = np.maximum(np.linalg.norm(h - lf, axis=-1), 0.008)
    d_r = np.maximum(np.linalg.norm(h - rf, axis=-1), 0.008)
    lo, hi = np.minimum(lf[:, 2], rf[:, 2]), np.maximum(lf[:, 2], rf[:, 2])
    around = np.where((lo < h[:, 2]) & (h[:, 2] < hi), 0.5, 0.0)
    leaves = ((d_l >= 0.04) | (d_r >= 0.04)).astype(float)
    return {
        "lf_distance": 0.06 / (0.016 + d_l),
        "rf_distance": 0.06 / (0.016 + d_r),
        "around": 1.0 * around,
        "opened_bonus": 2.0 * np.where(open_ > 0.01, 0.5, 0.0),
        "open": 6.0 * open_,
        "pull": 3.0 * (around * (1 - leaves) * 2 * open_),
        "goal_bonus": 2.0 * np.where(0.4 - open_ <= 0.1, 0.5, 0.0),
    }


def kuka_expected(tips: dict[str, np.ndarray], h, open_, pull: bool) -> dict[str, np.ndarray]:
    """The spec's Kuka reward, v0's (`pull=False`) or v1's (with the pull term)."""
    d = {k: np.maximum(np.linalg.norm(h - p, axis=-1), 0.008) for k, p in tips.items()}
    terms = {f"{k}_distance": 0.04 / (0.04 + d[k]) for k in ("index", "middle", "ring")}
    terms["thumb_distance"] = 0.08 / (0.04 + d["thumb"])
    terms["opened_bonus"] = 2.0 * np.where(open_ > 0.01, 0.5, 0.0)
    terms["open"] = 6.0 * open_
    terms["goal_bonus"] = 2.0 * np.where(0.4 - open_ <= 0.1, 0.5, 0.0)
    if pull:
        holds = (d["index"] <= 0.04) & (d["thumb"] <= 0.04)
        terms["pull"] = 3.0 * holds * 2 * open_
    return terms


def test_franka_terms_success_features_at_constructed_states() -> None:
    task = make_task("FrankaCabinet")
    task.num_envs = 6
    h = np.tile([0.6, 0.05, 0.78], (6, 1))
    up, down = np.array([0.0, 0.0, 0.02]), np.array([0.0, 0.0, -0.02])
    # 0: holding, nearly open; 1: holding, under the success opening; 2: one finger 5 cm off;
    # 3: both fingers above the handle (not around); 4: fingers on the handle point (d_min);
    # 5: closed drawer, far hand.
    lf = h + np.array([up, up, up + [0.05, 0, 0], up + [0, 0, 0.015], [0, 0, 0.001], [0.3] * 3])
    rf = h + np.array([down, down, down, up, [0, 0, -0.001], [0.3, 0.3, 0.1]])
    open_ = np.array([0.35, 0.3, 0.4, 0.33, 0.005, 0.0])
    r = readings(task, {"lf": lf, "rf": rf}, h, open_)
    terms = task.reward_terms(r)
    expected = franka_expected(lf, rf, h, open_)
    assert set(terms) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(terms[name], value, rtol=1e-12, err_msg=name)
    np.testing.assert_allclose(terms["pull"][0], 3.0 * 0.5 * 2 * 0.35)
    np.testing.assert_allclose(terms["lf_distance"][4], 0.06 / (0.016 + 0.008))
    np.testing.assert_array_equal(task.success(r), [True, False, False, True, False, False])
    np.testing.assert_array_equal(task.terminated(r), [False] * 6)
    features = task.features(r)
    assert features.shape == (6, task.feature_dim) == (6, 16)
    np.testing.assert_allclose(
        features, np.concatenate([lf, rf, h, h - lf, h - rf, (0.4 - open_)[:, None]], axis=-1)
    )


def test_kuka_terms_success_features_at_constructed_states() -> None:
    """Version 0's Kuka reward (v1's adds the pull term: the next test)."""
    task = make_task("KukaCabinet", version=0)
    task.num_envs = 4
    h = np.tile([0.6, 0.0, 0.8], (4, 1))
    near = {k: h + [0.0, 0.01 * j, -0.02] for j, k in enumerate(TIPS)}
    tips = {k: v.copy() for k, v in near.items()}
    tips["thumb"][2] += [0.0, 0.0, -0.05]  # env 2: the thumb 5 cm further down
    tips["index"][3] += [0.2, 0.0, 0.0]  # env 3: the index far away
    palm = h + [0.1, 0.0, 0.02]
    open_ = np.array([0.33, 0.31, 0.4, 0.4])
    r = readings(task, {**tips, "palm": palm}, h, open_)
    terms = task.reward_terms(r)
    expected = kuka_expected(tips, h, open_, pull=False)
    assert set(terms) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(terms[name], value, rtol=1e-12, err_msg=name)
    np.testing.assert_array_equal(task.success(r), [True, False, False, False])
    features = task.features(r)
    assert features.shape == (4, task.feature_dim) == (4, 31)
    tip_list = [tips[k] for k in TIPS]
    np.testing.assert_allclose(
        features,
        np.concatenate(
            [palm, *tip_list, h, *(h - p for p in tip_list), (0.4 - open_)[:, None]], axis=-1
        ),
    )


@pytest.mark.parametrize("options", [{}, {"pull": True}, {"version": 0, "pull": True}])
def test_v1_kuka_pull_term_pays_only_while_index_and_thumb_hold_the_handle(options) -> None:
    """Version 1 (or `pull=True` under either version) gives the Kuka a pull term on the
    success's hand condition; the other terms are v0's; `pull=False` drops the Franka's."""
    task = make_task("KukaCabinet", **options)
    assert (
        task.pull and make_task("FrankaCabinet").pull and make_task("FrankaCabinet", version=0).pull
    )
    assert not make_task("KukaCabinet", version=0).pull
    assert not make_task("KukaCabinet", pull=False).pull
    task.num_envs = 3
    h = np.tile([0.6, 0.0, 0.8], (3, 1))
    tips = {k: h + [0.0, 0.01 * j, -0.02] for j, k in enumerate(TIPS)}
    tips["thumb"][1] += [0.0, 0.0, -0.05]  # env 1: the thumb 5 cm further down: not holding
    tips["index"][2] += [0.0, 0.0, 0.07]  # env 2: the index 5 cm above the handle: no hold
    open_ = np.array([0.2, 0.2, 0.3])
    r = readings(task, {**tips, "palm": h + [0.1, 0.0, 0.02]}, h, open_)
    terms = task.reward_terms(r)
    expected = kuka_expected(tips, h, open_, pull=True)
    assert set(terms) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(terms[name], value, rtol=1e-12, err_msg=name)
    np.testing.assert_allclose(terms["pull"], [3.0 * 2 * 0.2, 0.0, 0.0])
    np.testing.assert_array_equal(task.success(r), [False, False, False])  # under 0.32 / no hold

    franka = make_task("FrankaCabinet", pull=False)
    franka.num_envs = 1
    h1 = h[:1]
    lf, rf = h1 + [0.0, 0.0, 0.02], h1 - [0.0, 0.0, 0.02]
    r = readings(franka, {"lf": lf, "rf": rf}, h1, np.array([0.3]))
    expected = franka_expected(lf, rf, h1, np.array([0.3]))
    assert expected["pull"][0] > 0 and set(franka.reward_terms(r)) == set(expected) - {"pull"}
    for bad in ("yes", 1, 0):  # 1 / 0 are not booleans here (`--task-options pull=1`)
        with pytest.raises(ValueError, match="pull must be true, false or none"):
            make_task("KukaCabinet", pull=bad)


def body(env: PixMCEnv, name: str) -> int:
    return mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, name)


@pytest.mark.parametrize("task", ["FrankaCabinet", "KukaCabinet"])
def test_cabinet_model_and_reset(shared_env, task: str) -> None:
    env = shared_env(task, num_envs=3, obs=("state",))
    m = env.model
    joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "drawer_slide")
    assert m.jnt_type[joint] == mujoco.mjtJoint.mjJNT_SLIDE
    np.testing.assert_allclose(m.jnt_range[joint], [0.0, 0.4])
    np.testing.assert_allclose(m.dof_damping[m.jnt_dofadr[joint]], 10.0)
    root = body(env, "cabinet")
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.body_quat[m.jnt_bodyid[joint]])
    np.testing.assert_allclose(rot.reshape(3, 3) @ m.jnt_axis[joint], [1, 0, 0])  # toward robot
    props = [body(env, f"prop{k}") for k in range(4)]
    for b in props:
        g = np.flatnonzero(m.geom_bodyid == b)[0]
        np.testing.assert_allclose(m.geom_size[g], 0.04)
        np.testing.assert_allclose(m.body_mass[b], 400 * 0.08**3)
    assert not env.task.table and env.episode_length == 500
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table") == -1

    roots = []
    for seed in range(3):
        env.reset(seed=seed)
        r = env.readings
        np.testing.assert_array_equal(env.task.opening(r), 0.0)
        for i, d in enumerate(env.datas):
            p = d.xpos[root]
            roots.append(p.copy())
            assert np.all(np.abs(p - ROOT_CENTER) <= ROOT_RANGE + 1e-12)
            # The handle keeps its place on the cabinet: (0.41, 0, 0.78) at the root's centre.
            np.testing.assert_allclose(r.extra["handle"][i], p - ROOT_CENTER + HANDLE_AT_CENTRE)
            # The props move with the cabinet: a 2 x 2 grid +-4.5 cm, at rest, upright.
            xy = np.array([d.xpos[b][:2] for b in props]) - p[:2]
            np.testing.assert_allclose(np.sort(np.abs(xy[:, 1])), [0.045] * 4, atol=1e-9)
            np.testing.assert_allclose(np.ptp(xy[:, 0]), 0.09, atol=1e-9)
            np.testing.assert_allclose(d.xquat[props], [[1, 0, 0, 0]] * 4, atol=1e-12)
    assert len(np.unique(np.round(roots, 6), axis=0)) == len(roots)


@pytest.mark.parametrize("task", ["FrankaCabinet", "KukaCabinet"])
def test_reward_in_env_with_the_drawer_opened(shared_env, task: str) -> None:
    """Drawer set to 0.15 m through its joint: the joint sensor, the handle sensor and every reward
    term agree with the spec formulas on the env's own readings."""
    env = shared_env(task, num_envs=2, obs=("state",))
    env.reset(seed=5)
    handle0 = env.readings.extra["handle"].copy()
    ids = np.arange(2)
    env.task.set_opening(ids, np.array([0.15, 0.0]), env.datas)
    zeros = np.zeros((2, env.action_dim))
    obs, reward, terminated, _, info = env.step(zeros)
    assert not terminated.any()
    r = env.readings
    open_ = env.task.opening(r)
    np.testing.assert_allclose(open_, [0.15, 0.0], atol=2e-3)  # damped, no force: it stays
    np.testing.assert_allclose(r.extra["handle"] - handle0, np.c_[open_, [0, 0], [0, 0]], atol=1e-9)
    h = r.extra["handle"]
    if env.robot.name == "franka":
        expected = franka_expected(r.points["lf"], r.points["rf"], h, open_)
    else:
        expected = kuka_expected({k: r.points[k] for k in TIPS}, h, open_, env.task.pull)
    expected["action_penalty"] = np.zeros(2)
    assert set(info["reward_terms"]) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(
            info["reward_terms"][name].numpy(), value, rtol=1e-5, atol=1e-6, err_msg=name
        )
    np.testing.assert_allclose(reward.numpy(), sum(expected.values()), rtol=1e-5, atol=1e-5)
    features = obs["state"][:, env.proprio_dim :].numpy()
    np.testing.assert_allclose(features[:, -1], 0.4 - open_, atol=1e-6)
    handle_cols = slice(6, 9) if env.robot.name == "franka" else slice(15, 18)
    np.testing.assert_allclose(features[:, handle_cols], h, atol=1e-6)


@pytest.mark.parametrize("task", ["FrankaCabinet", "KukaCabinet"])
def test_open_drawer_without_the_hand_is_no_success(make_env, task: str) -> None:
    # At the reset pose the Franka hand is where the open drawer goes: let it be pushed.
    env = make_env(task, num_envs=1, arm_contact_force=1e9)
    env.reset(seed=6)
    for step in range(1, SUCCESS_STEPS + 3):
        env.task.set_opening(np.array([0]), 0.35, env.datas)
        _, _, terminated, _, info = env.step(np.zeros((1, env.action_dim)))
        assert not terminated.any()
        assert info["reward_terms"]["goal_bonus"].item() == 1.0  # to_goal 0.05 <= 0.1
        # The original code's criterion, open >= 0.32 alone, latches after 10 steps.
        assert info["criteria"]["opened"].item() == float(step >= SUCCESS_STEPS)
        if step == SUCCESS_STEPS - 1:
            saved = env.get_state()
    assert info["success"].item() == 0.0  # the hand is not on the handle
    env.set_state(saved)  # the criterion's counter is part of the env state
    env.task.set_opening(np.array([0]), 0.35, env.datas)
    info = env.step(np.zeros((1, env.action_dim)))[-1]
    assert info["criteria"]["opened"].item() == 1.0
    del saved["criteria_count"], saved["criteria"]  # an env state from before the criteria
    env.set_state(saved)
    env.task.set_opening(np.array([0]), 0.35, env.datas)
    info = env.step(np.zeros((1, env.action_dim)))[-1]
    assert info["criteria"]["opened"].item() == 0.0  # its count restarted from zero


def test_franka_opens_the_drawer_by_its_handle() -> None:
    """The scripted grasp hooks the handle and pulls: the drawer opens to >= 0.32 m with the fingers
    on the handle for 10 steps, so success latches (the physics allows the task)."""
    from mvp.envs.scripted import make_solver

    with PixMCEnv("FrankaCabinet", 1, obs=("state",), seed=0) as env:
        solver = make_solver(env)
        for _ in range(400):
            _, _, terminated, _, info = env.step(solver.act())
            assert not terminated.any()
            if info["success"].item():
                break
        assert info["success"].item() == 1.0
        assert env.task.opening(env.readings)[0] >= 0.32
