"""FrankaPick / KukaPick / FrankaMove / KukaMove against the task contract (docs/tasks.md,
Pick and Move): reward terms, success, the object-dropped termination and oracle features at
constructed states and in the env, the object options and distractors, and bad options."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mvp.envs import PixMCEnv, make_task
from mvp.envs.core import SUCCESS_STEPS
from mvp.envs.tasks import Readings, parse_task_options
from mvp.envs.tasks.pick import Pick

TIPS = ("index", "middle", "ring", "thumb")
SIDE = {"franka": 0.045, "kuka": 0.06}
ABOVE = {"franka": 0.015, "kuka": 0.02}
DROP = {"franka": 0.04, "kuka": 0.06}
BONUS = {"franka": 0.04, "kuka": 0.06}
MOVE_SUCCESS = {"franka": 0.04, "kuka": 0.0675}
PICK_MOVE = ["FrankaPick", "KukaPick", "FrankaMove", "KukaMove"]


def is_move(name: str) -> bool:
    return name.endswith("Move")


def readings(task: Pick, points: dict[str, np.ndarray], obj: np.ndarray) -> Readings:
    n, dof = len(obj), task.robot.dof
    points = dict(points)
    if "lf" in points:
        points["hand"] = 0.5 * (points["lf"] + points["rf"])
    return Readings(
        q=np.zeros((n, dof)),
        qd=np.zeros((n, dof)),
        points=points,
        touch=np.zeros((n, len(task.robot.arm_bodies))),
        extra={"object": obj},
    )


def expected_terms(
    robot: str, points, obj, z0, goal=None, gate=False, start_distance=None
) -> dict[str, np.ndarray]:
    """The spec's Pick / Move reward, written out independently of the task code; `gate`: v1's
    held gate (the lift and goal terms only with a finger point within 8 cm of the object);
    `start_distance`: v1's Move `carry` term, 4.0 * clip(1 - og_d / og_d0, 0, 1) while held
    (a finger point within 8 cm) and lifted."""
    if robot == "franka":
        weights, d_min = {"lf": 0.08, "rf": 0.08}, 0.02
    else:
        weights, d_min = {"index": 0.04, "middle": 0.04, "ring": 0.04, "thumb": 0.08}, 0.03
    terms = {}
    for k, w in weights.items():
        d = np.maximum(np.linalg.norm(obj - points[k], axis=-1), d_min)
        terms[f"{k}_distance"] = w / (0.04 + d)
    og_d = np.abs(0.8 - obj[:, 2]) if goal is None else np.linalg.norm(goal - obj, axis=-1)
    above = obj[:, 2] - z0 > ABOVE[robot]
    bonus = og_d <= BONUS[robot]
    if gate:
        near = np.min([np.linalg.norm(obj - points[k], axis=-1) for k in weights], axis=0)
        above, bonus = above & (near <= 0.08), bonus & (near <= 0.08)
    terms["lift_bonus"] = 4.0 * np.where(above, 0.5, 0.0)
    terms["goal_distance"] = 1.28 * np.where(above, 1.0 / (0.04 + og_d), 0.0)
    terms["goal_bonus"] = 4.0 * np.where(bonus, 0.5, 0.0)
    if start_distance is not None:
        near = np.min([np.linalg.norm(obj - points[k], axis=-1) for k in weights], axis=0)
        held = (obj[:, 2] - z0 > ABOVE[robot]) & (near <= 0.08)
        terms["carry"] = 4.0 * np.clip(1.0 - og_d / start_distance, 0.0, 1.0) * held
    return terms


def finger_points(robot: str, obj: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    names = ("lf", "rf") if robot == "franka" else TIPS
    pts = {k: obj + rng.normal(0, 0.05, obj.shape) for k in names}
    pts[names[0]][0] = obj[0]  # on the object: d_min applies
    if robot == "kuka":
        pts["palm"] = obj + [0.05, 0.0, 0.08]
    return pts


@pytest.mark.parametrize("name", PICK_MOVE)
def test_terms_success_termination_features_at_constructed_states(name: str) -> None:
    """Version 0's terms (v1 gates the Kuka's lift and goal terms: the next test)."""
    task = make_task(name, version=0)
    robot = task.robot.name
    n = 7
    task.num_envs = n
    task.start_height = z0 = 0.4 + SIDE[robot] / 2
    goal = np.tile([0.55, -0.1, 0.75], (n, 1)) if is_move(name) else None
    if goal is not None:
        task.goal = goal
    # Heights: resting, just under / over the lift threshold, at the goal, near it, fallen.
    z = z0 + np.array([0.0, ABOVE[robot] - 1e-3, ABOVE[robot] + 1e-3, 0.0, 0.0, 0.0, 0.0])
    obj = np.c_[np.full(n, 0.55), np.full(n, -0.1), z]
    obj[3, 2] = 0.8 if goal is None else goal[3, 2]
    obj[4, 2] = 0.8 - 0.09 if goal is None else goal[4, 2] - 0.03
    obj[5, 2] = 0.8 - 0.11 if goal is None else goal[5, 2] - 0.07
    obj[6, 2] = z0 - DROP[robot] - 1e-3
    rng = np.random.default_rng(0)
    pts = finger_points(robot, obj, rng)
    r = readings(task, pts, obj)

    terms = task.reward_terms(r)
    expected = expected_terms(robot, pts, obj, z0, goal)
    assert set(terms) == set(expected)
    for key, value in expected.items():
        np.testing.assert_allclose(terms[key], value, rtol=1e-12, err_msg=key)
    np.testing.assert_array_equal(terms["lift_bonus"], [0, 0, 2, 2, 2, 2, 0])
    og_d = np.abs(0.8 - obj[:, 2]) if goal is None else np.linalg.norm(goal - obj, axis=-1)
    limit = 0.1 if goal is None else MOVE_SUCCESS[robot]
    np.testing.assert_array_equal(task.success(r), og_d <= limit)
    assert task.success(r)[3] and not task.success(r)[5]
    fingers = ("lf", "rf") if robot == "franka" else TIPS
    near = np.min([np.linalg.norm(obj - pts[k], axis=-1) for k in fingers], axis=0) <= 0.08
    np.testing.assert_array_equal(task.criteria(r)["held"], task.success(r) & near)
    far = readings(task, {k: v + 1.0 for k, v in pts.items()}, obj)  # the hand 1.7 m away
    assert task.criteria(r)["held"][3]  # fingers within 8 cm of the object at the goal
    assert task.success(far)[3] and not task.criteria(far)["held"].any()
    np.testing.assert_array_equal(task.terminated(r), [False] * 6 + [True])

    features = task.features(r)
    dims = {"franka": 16, "kuka": 31}[robot] + (5 if is_move(name) else 0)
    assert features.shape == (n, task.feature_dim) == (n, dims)
    names = ("lf", "rf") if robot == "franka" else TIPS
    pos = [pts[k] for k in names]
    head = ([pts["palm"]] if robot == "kuka" else []) + pos + [obj] + [obj - p for p in pos]
    tail = [(0.8 - obj[:, 2])[:, None]] if goal is None else [goal, goal - obj]
    np.testing.assert_allclose(features, np.concatenate(head + tail, axis=-1))


@pytest.mark.parametrize("name", PICK_MOVE)
def test_held_reward_pays_lift_and_goal_terms_only_with_the_object_in_the_hand(name: str) -> None:
    """The held gate: v1's rule for the Kuka (`held_reward=True` for either robot); v0's Kuka
    and both versions' Franka are ungated unless asked."""
    kuka = name.startswith("Kuka")
    assert make_task(name).held_reward == kuka and not make_task(name, version=0).held_reward
    assert not make_task(name, held_reward=False).held_reward
    spec, task = make_task(name, held_reward=False), make_task(name, held_reward=True)
    robot = task.robot.name
    for t in (spec, task):
        t.num_envs, t.start_height = 2, 0.4 + SIDE[robot] / 2
        if is_move(name):
            t.goal, t.start_distance = np.tile([0.5, 0.0, 0.8], (2, 1)), np.full(2, 0.3)
    obj = np.tile([0.5, 0.0, 0.8], (2, 1))  # at the goal, both envs
    pts = finger_points(robot, obj, np.random.default_rng(1))
    pts = {k: v + [[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]] for k, v in pts.items()}  # env 1: 0.5 m off
    r = readings(task, pts, obj)
    gated, plain = task.reward_terms(r), spec.reward_terms(r)
    lift_and_goal = ("lift_bonus", "goal_distance", "goal_bonus")
    for key in plain:
        np.testing.assert_array_equal(gated[key][0], plain[key][0], err_msg=key)
        if key == "carry":  # held in its own right (v1 Move), gate or not
            assert gated[key].tolist() == plain[key].tolist() == [4.0, 0.0]
        elif key in lift_and_goal:
            assert plain[key][1] > 0 and gated[key][1] == 0, key
        else:
            assert gated[key][1] == plain[key][1] > 0, key
    np.testing.assert_array_equal(task.success(r), [True, True])  # success stays the spec's
    np.testing.assert_array_equal(task.criteria(r)["held"], [True, False])
    # The edge: a finger point just inside / just outside HELD_DIST of the object's centre.
    for offset, paid in ((0.079, True), (0.081, False)):
        near = {k: obj + [0.3, 0.0, 0.0] for k in pts}
        near[next(iter(k for k in pts if k != "palm"))] = obj + [0.0, offset, 0.0]
        assert (task.reward_terms(readings(task, near, obj))["lift_bonus"] > 0).all() == paid
    for bad in ("yes", 1, 0):  # 1 / 0 are not booleans here (`--task-options held_reward=1`)
        with pytest.raises(ValueError, match="held_reward must be true, false or none"):
            make_task(name, held_reward=bad)


def object_body(env: PixMCEnv, name: str = "object") -> int:
    return mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, name)


@pytest.mark.parametrize("name", ["FrankaMove", "KukaMove"])
def test_carry_term_pays_progress_to_the_goal_while_held(name: str) -> None:
    """v1's Move shaping: `carry` = 4.0 * clip(1 - og_d / og_d0, 0, 1), paid only with the object
    lifted and a finger point within 8 cm of it; v0 has no such term unless asked."""
    task = make_task(name)
    robot = task.robot.name
    n = 6
    task.num_envs = n
    task.start_height = z0 = 0.4 + SIDE[robot] / 2
    task.start_distance = np.full(n, 0.3)
    obj = np.c_[np.full(n, 0.5), np.zeros(n), np.full(n, z0 + 0.1)]
    obj[5, 2] = z0  # resting on the table: not lifted
    og_d = np.array([0.3, 0.15, 0.0, 0.4, 0.15, 0.15])
    task.goal = obj + np.c_[og_d, np.zeros(n), np.zeros(n)]
    names = ("lf", "rf") if robot == "franka" else TIPS
    pts = {k: obj + [0.0, 0.0, 0.03] for k in names}  # every finger point 3 cm above the centre
    pts = {k: v + [[0.0, 0.0, 0.3 * (i == 4)] for i in range(n)] for k, v in pts.items()}
    if robot == "kuka":
        pts["palm"] = obj + [0.05, 0.0, 0.08]
    terms = task.reward_terms(readings(task, pts, obj))
    # at its start distance, half way, at the goal, farther than at the start, out of the hand,
    # on the table
    np.testing.assert_allclose(terms["carry"], [0.0, 2.0, 4.0, 0.0, 0.0, 0.0], atol=1e-12)
    expected = expected_terms(robot, pts, obj, z0, task.goal, task.held_reward, 0.3)
    np.testing.assert_allclose(terms["carry"], expected["carry"], atol=1e-12)
    v0 = make_task(name, version=0)
    for k in ("num_envs", "start_height", "goal", "start_distance"):
        setattr(v0, k, getattr(task, k))
    assert "carry" not in v0.reward_terms(readings(v0, pts, obj))
    assert make_task(name, version=0, carry_reward=True).carry_reward
    assert not make_task(name, carry_reward=False).carry_reward
    for bad in ("yes", 1):
        with pytest.raises(ValueError, match="carry_reward must be true, false or none"):
            make_task(name, carry_reward=bad)


@pytest.mark.parametrize("name", ["FrankaMove", "KukaMove"])
def test_move_start_distance_and_env_state(make_env, name: str) -> None:
    """og_d0 is the goal distance of the object's centre at reset; the goal, the object's start
    and og_d0 travel with the env state, so a restored env steps as the original."""
    env = make_env(name, num_envs=3)
    env.reset(seed=5)
    obj = env.task.object_pos(env.readings)
    np.testing.assert_allclose(
        env.task.start_distance, np.linalg.norm(env.task.goal - obj, axis=-1), atol=1e-9
    )
    for _ in range(3):
        env.step(np.zeros((3, env.action_dim)))
    saved = env.get_state()
    other = make_env(name, num_envs=3)
    other.reset(seed=6)
    other.set_state(saved)
    for k in ("goal", "object_start", "start_distance"):
        np.testing.assert_array_equal(getattr(other.task, k), getattr(env.task, k), err_msg=k)
    actions = np.random.default_rng(0).uniform(-1, 1, (3, env.action_dim))
    a, b = env.step(actions), other.step(actions)
    np.testing.assert_array_equal(a[0]["state"].numpy(), b[0]["state"].numpy())
    np.testing.assert_array_equal(a[1].numpy(), b[1].numpy())


@pytest.mark.parametrize("name", PICK_MOVE)
def test_object_model_and_reset(shared_env, name: str) -> None:
    env = shared_env(name, num_envs=3, obs=("state",))
    m, robot = env.model, env.robot.name
    b = object_body(env)
    g = np.flatnonzero(m.geom_bodyid == b)[0]
    assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(m.geom_size[g], SIDE[robot] / 2)
    np.testing.assert_allclose(m.body_mass[b], 1000 * SIDE[robot] ** 3)
    np.testing.assert_allclose(m.geom_rgba[g, :3], (0, 0.447, 0.741))
    assert m.geom_condim[g] == 4 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    z0 = 0.4 + SIDE[robot] / 2
    assert env.task.start_height == pytest.approx(z0)
    seen = []
    for seed in range(3):
        env.reset(seed=seed)
        obj = env.task.object_pos(env.readings)
        assert np.all(np.abs(obj[:, 0] - 0.5) <= 0.1) and np.all(np.abs(obj[:, 1]) <= 0.2)
        np.testing.assert_allclose(obj[:, 2], z0)
        for d in env.datas:
            np.testing.assert_allclose(d.xquat[b], [1, 0, 0, 0])
            np.testing.assert_array_equal(d.cvel[b], 0.0)
        if is_move(name):
            goal = env.task.goal
            assert np.all(np.abs(goal - [0.5, 0.0, 0.7]) <= np.array([0.1, 0.2, 0.1]) + 1e-12)
            marker = object_body(env, "goal")
            for i, d in enumerate(env.datas):
                np.testing.assert_allclose(d.xpos[marker], goal[i])
            geom = np.flatnonzero(m.geom_bodyid == marker)[0]
            assert m.geom_contype[geom] == 0 and m.geom_conaffinity[geom] == 0
        seen.append(obj)
    assert len(np.unique(np.round(np.concatenate(seen), 6), axis=0)) == 9
    # Resting on the table: 30 steps without actions leave it (nearly) where it was.
    _, _, terminated, _, _ = env.step(np.zeros((3, env.action_dim)))
    for _ in range(29):
        env.step(np.zeros((3, env.action_dim)))
    np.testing.assert_allclose(env.task.object_pos(env.readings), obj, atol=2e-3)


@pytest.mark.parametrize("name", PICK_MOVE)
def test_reward_in_env_with_the_object_lifted(make_env, name: str) -> None:
    """Object placed 0.25 m above its start: the terms follow the formulas on the env's own
    readings (fingers at whatever distance the reset pose puts them)."""
    env = make_env(name, num_envs=2)
    env.reset(seed=3)
    robot = env.robot.name
    start = env.task.object_pos(env.readings).copy()
    lifted = start + [0.0, 0.0, 0.25]
    lifted[1] = start[1]  # env 1 stays on the table
    env.task.set_object_pose(np.arange(2), lifted, env.datas)
    obs, reward, terminated, _, info = env.step(np.zeros((2, env.action_dim)))
    assert not terminated.any()
    r = env.readings
    obj = env.task.object_pos(r)
    np.testing.assert_allclose(obj[0, 2], lifted[0, 2], atol=3e-3)  # one step of free fall
    names = ("lf", "rf") if robot == "franka" else TIPS
    goal = env.task.goal if is_move(name) else None
    points = {k: r.points[k] for k in names}
    gate = env.task.held_reward  # v1: the Kuka's lift and goal terms
    assert gate == (robot == "kuka")
    d0 = np.linalg.norm(goal - start, axis=-1) if is_move(name) else None  # v1's carry term
    expected = expected_terms(robot, points, obj, start[:, 2], goal, gate, d0)
    expected["action_penalty"] = np.zeros(2)
    assert set(info["reward_terms"]) == set(expected)
    for key, value in expected.items():
        np.testing.assert_allclose(
            info["reward_terms"][key].numpy(), value, rtol=1e-5, atol=1e-6, err_msg=key
        )
    # Lifted 0.25 m out of the hand: the gate holds the Kuka's lift bonus back.
    assert info["reward_terms"]["lift_bonus"].tolist() == [0.0 if gate else 2.0, 0.0]
    np.testing.assert_allclose(reward.numpy(), sum(expected.values()), rtol=1e-5, atol=1e-5)
    features = obs["state"][:, env.proprio_dim :].numpy()
    obj_cols = slice(6, 9) if robot == "franka" else slice(15, 18)
    np.testing.assert_allclose(features[:, obj_cols], obj, atol=1e-6)


@pytest.mark.parametrize("name", PICK_MOVE)
def test_object_at_the_goal_succeeds_after_ten_steps(make_env, name: str) -> None:
    """Placed at the goal, out of the hand: success latches after 10 steps, `held` never; the
    goal bonus pays where the task has no held gate (v1's Kuka has one)."""
    env = make_env(name, num_envs=1)
    bonus = 0.0 if env.task.held_reward else 2.0
    env.reset(seed=4)
    start = env.task.object_pos(env.readings)[0].copy()
    goal = env.task.goal[0] if is_move(name) else np.array([start[0], start[1], 0.8])
    for step in range(1, SUCCESS_STEPS + 2):
        env.task.set_object_pose(np.array([0]), goal[None], env.datas)
        _, _, terminated, truncated, info = env.step(np.zeros((1, env.action_dim)))
        assert not terminated.any() and not truncated.any()
        assert info["reward_terms"]["goal_bonus"].item() == bonus
        assert info["success"].item() == float(step >= SUCCESS_STEPS), step
        assert info["criteria"]["held"].item() == 0.0  # placed there, not in the hand
    # Released, it falls back to the table; success stays latched for the episode.
    for _ in range(30):
        _, _, terminated, _, info = env.step(np.zeros((1, env.action_dim)))
        assert not terminated.any()
    assert info["success"].item() == 1.0
    assert env.task.object_pos(env.readings)[0, 2] < 0.5


@pytest.mark.parametrize("name", ["FrankaPick", "KukaMove"])
def test_object_pushed_off_the_table_terminates(make_env, name: str) -> None:
    env = make_env(name, num_envs=2)
    env.reset(seed=5)
    start = env.task.object_pos(env.readings).copy()
    off = start.copy()
    off[0, 0] = 0.15  # env 0: just past the table edge (x = 0.2), at table height
    env.task.set_object_pose(np.arange(2), off, env.datas)
    zeros = np.zeros((2, env.action_dim))
    steps, terminated = 0, np.zeros(2, dtype=bool)
    while not terminated[0]:
        steps += 1
        assert steps < 40, "the object fell off the table without ending the episode"
        _, _, terminated, truncated, info = env.step(zeros)
        assert not terminated[1] and not truncated.any()
    assert not info["arm_contact"][0]  # ended by the object, not the arm
    assert steps > 3  # it had to fall the drop distance first
    assert env.episode_step.tolist() == [0, steps]
    # env 0 was reset in the same step: its object is back on the table.
    obj = env.task.object_pos(env.readings)
    assert obj[0, 2] == pytest.approx(env.task.start_height) and 0.3 < obj[0, 0] < 0.7


MESH_CUBE = """# a 5 cm cube, origin at its bottom face
v -0.025 -0.025 0
v 0.025 -0.025 0
v 0.025 0.025 0
v -0.025 0.025 0
v -0.025 -0.025 0.05
v 0.025 -0.025 0.05
v 0.025 0.025 0.05
v -0.025 0.025 0.05
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


@pytest.mark.parametrize(
    "options",
    [
        {"object": "sphere"},
        {"object": "cylinder"},
        {"object": "MESH"},
        {"distractor": "colour"},
        {"distractor": "shape"},
        {"distractor": "size", "object": "cylinder"},
    ],
)
def test_variants_build_reset_and_step(tmp_path, options: dict) -> None:
    if options.get("object") == "MESH":
        path = tmp_path / "cube.obj"
        path.write_text(MESH_CUBE)
        options = {"object": str(path), "mesh_scale": 2.0}  # a 10 cm cube, origin at its bottom
    task = make_task("FrankaPick", **options)
    with PixMCEnv(task, 2, obs=("state", "pixels"), image_size=32, seed=0) as env:
        m = env.model
        b = object_body(env)
        g = np.flatnonzero(m.geom_bodyid == b)[0]
        kind = options.get("object", "box")
        types = {"box": "BOX", "sphere": "SPHERE", "cylinder": "CYLINDER"}
        expected_type = getattr(mujoco.mjtGeom, f"mjGEOM_{types.get(kind, 'MESH')}")
        assert m.geom_type[g] == expected_type
        rest = 0.4 + (0.05 if kind.endswith(".obj") else 0.0225)  # centre of mass at rest
        assert env.task.start_height == pytest.approx(rest, abs=1e-6)
        for seed in range(3):
            env.reset(seed=seed)
            obj = env.task.object_pos(env.readings)
            np.testing.assert_allclose(obj[:, 2], rest, atol=1e-6)
            if task.distractor is not None:
                dist = [env.datas[i].xpos[object_body(env, "distractor")] for i in range(2)]
                dist = np.array(dist)
                assert np.all(np.linalg.norm(dist[:, :2] - obj[:, :2], axis=-1) >= 0.15)
                assert np.all((dist[:, 0] > 0.2) & (dist[:, 0] < 0.8))
                assert np.all(np.abs(dist[:, 1]) < 0.5)
        if task.distractor is not None:
            gd = np.flatnonzero(m.geom_bodyid == object_body(env, "distractor"))[0]
            spec = {
                "colour": ("BOX", 0.0225, (0.466, 0.674, 0.188)),
                "shape": ("SPHERE", 0.0225, (0, 0.447, 0.741)),
                "size": ("BOX", 0.03, (0, 0.447, 0.741)),
            }[task.distractor]
            assert m.geom_type[gd] == getattr(mujoco.mjtGeom, f"mjGEOM_{spec[0]}")
            np.testing.assert_allclose(m.geom_size[gd, 0], spec[1])
            np.testing.assert_allclose(m.geom_rgba[gd, :3], spec[2])
        for _ in range(20):
            obs, reward, terminated, _, _ = env.step(np.zeros((2, env.action_dim)))
            assert np.isfinite(reward.numpy()).all() and not terminated.any()
        # At rest on the table after 20 steps (a sphere may roll a little).
        np.testing.assert_allclose(env.task.object_pos(env.readings)[:, 2], rest, atol=2e-3)


def test_bad_options(tmp_path) -> None:
    with pytest.raises(ValueError, match="'box', 'sphere', 'cylinder'"):
        make_task("FrankaPick", object="banana")
    with pytest.raises(ValueError, match="'colour', 'shape', 'size'"):
        make_task("KukaMove", distractor="color")
    missing = tmp_path / "nowhere" / "mug.stl"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        make_task("FrankaPick", object=str(missing))
    with pytest.raises(ValueError, match="mesh_scale"):
        make_task("FrankaPick", mesh_scale=0.0)
    with pytest.raises(ValueError, match="object, distractor, mesh_scale"):
        make_task("FrankaPick", objects="box")
    with pytest.raises(ValueError, match="its options: arm_target_bound"):
        make_task("FrankaReach", object="box")
    with pytest.raises(ValueError, match="unknown task version 2; versions: 0, 1"):
        make_task("FrankaReach", version=2)
    with pytest.raises(ValueError, match="its options: pull"):
        make_task("KukaCabinet", distractor="shape")


def test_command_line_task_options() -> None:
    assert parse_task_options(
        "FrankaPick", ["object=meshes/mug.obj", "distractor=None", "mesh_scale=0.001"]
    ) == {"object": "meshes/mug.obj", "distractor": None, "mesh_scale": 0.001}
    assert parse_task_options("KukaCabinet", ["pull=TRUE"]) == {"pull": True}
    assert parse_task_options("KukaPick", ["held_reward=true"]) == {"held_reward": True}
    assert parse_task_options("KukaCabinet", ["pull=false"]) == {"pull": False}
    assert parse_task_options("FrankaPick", ["mesh_scale=2", "object=a=b"]) == {
        "mesh_scale": 2,
        "object": "a=b",
    }
    task = make_task("FrankaPick", **parse_task_options("FrankaPick", ["distractor=colour"]))
    assert task.distractor == "colour"
    with pytest.raises(ValueError, match="not KEY=VALUE; FrankaPick's options: object, distractor"):
        parse_task_options("FrankaPick", ["sphere"])
    with pytest.raises(ValueError, match="FrankaReach's options: arm_target_bound"):
        parse_task_options("FrankaReach", ["=3"])
    with pytest.raises(ValueError, match="'pul=true' is not an option of the task; KukaCabinet"):
        parse_task_options("KukaCabinet", ["pul=true"])
    with pytest.raises(ValueError, match="'distractor' is given twice .'distractor=colour' and"):
        parse_task_options("FrankaPick", ["distractor=colour", "distractor=shape"])
    with pytest.raises(ValueError, match="has no option 'pul'; its options: pull"):
        make_task("KukaCabinet", pul=True)
    # Each value is parsed by its option's type (`mvp tasks --options`), not guessed.
    assert parse_task_options("FrankaPick", ["object=1"]) == {"object": "1"}  # a text
    assert parse_task_options("FrankaMove", ["arm_target_bound=none"]) == {"arm_target_bound": None}
    for item, takes in (
        ("pull=1", "pull takes true, false or none"),
        ("arm_target_bound=wide", "arm_target_bound takes a number or none"),
    ):
        with pytest.raises(ValueError, match=f"KukaCabinet option {takes}"):
            parse_task_options("KukaCabinet", [item])
    with pytest.raises(ValueError, match="mesh_scale takes a number, got 'big'"):
        parse_task_options("FrankaPick", ["mesh_scale=big"])
