"""Robot models and the fast visual meshes: decimation changes how a robot looks, never its physics,
and leaves every visual geom where it was; missing models fail with a usable message."""

from __future__ import annotations

import pathlib
from collections.abc import Iterator

import mujoco
import numpy as np
import pytest
import torch

from mvp.envs import TASKS, PixMCEnv
from mvp.envs.assets import ModelNotFoundError, cache_dir, decimate_visual_meshes
from mvp.envs.robots import ROBOTS
from mvp.envs.scene import FAST_FACE_FRACTION

MESH = mujoco.mjtGeom.mjGEOM_MESH


def is_visual(model: mujoco.MjModel) -> np.ndarray:
    return (model.geom_contype == 0) & (model.geom_conaffinity == 0)


def mesh_of(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    m = model.geom_dataid[g]
    va, vn = model.mesh_vertadr[m], model.mesh_vertnum[m]
    fa, fn = model.mesh_faceadr[m], model.mesh_facenum[m]
    return model.mesh_vert[va : va + vn].astype(np.float64), model.mesh_face[fa : fa + fn]


def world_vertices(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    vert, _ = mesh_of(model, g)
    return data.geom_xpos[g] + vert @ data.geom_xmat[g].reshape(3, 3).T


def nearest_distance(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Distance from each point to its nearest reference point."""
    ref = torch.from_numpy(reference)
    return np.concatenate(
        [
            torch.cdist(torch.from_numpy(chunk), ref).min(1).values.numpy()
            for chunk in np.array_split(points, max(1, len(points) // 512))
        ]
    )


def forward(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return data


@pytest.fixture(scope="module", params=list(ROBOTS))
def robot_models(request, tmp_path_factory) -> Iterator[tuple[str, mujoco.MjModel, mujoco.MjModel]]:
    """(robot name, original model, model with decimated visual meshes), on a fresh mesh cache."""
    robot = ROBOTS[request.param]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MVP_CACHE_DIR", str(tmp_path_factory.mktemp("mesh-cache")))
        original = robot.build_spec().compile()
        spec = robot.build_spec()
        decimate_visual_meshes(spec, FAST_FACE_FRACTION)
        yield request.param, original, spec.compile()


# -- the Menagerie robots -----------------------------------------------------------------------
def test_collision_geometry_identical(robot_models) -> None:
    _, a, b = robot_models
    assert a.ngeom == b.ngeom and a.nbody == b.nbody
    for field in ("geom_bodyid", "geom_type", "geom_contype", "geom_conaffinity", "geom_group"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    col = np.flatnonzero(~is_visual(a))
    assert len(col) > 0
    for field in ("geom_size", "geom_pos", "geom_quat", "geom_friction", "geom_margin"):
        np.testing.assert_array_equal(getattr(a, field)[col], getattr(b, field)[col], field)
    col_mesh = [g for g in col if a.geom_type[g] == MESH]
    for g in col_mesh:
        (va, fa), (vb, fb) = mesh_of(a, g), mesh_of(b, g)
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_array_equal(fa, fb)


def test_inertia_identical(robot_models) -> None:
    """The Allegro takes link masses from its visual meshes: decimation must not change them."""
    _, a, b = robot_models
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), atol=1e-9, err_msg=field)


def test_visual_faces_reduced(robot_models) -> None:
    name, a, b = robot_models
    vis = np.flatnonzero(is_visual(a) & (a.geom_type == MESH))
    assert len(vis) > 0
    faces_a = {a.geom_dataid[g]: len(mesh_of(a, g)[1]) for g in vis}
    faces_b = {b.geom_dataid[g]: len(mesh_of(b, g)[1]) for g in vis}
    for g in vis:
        assert len(mesh_of(b, g)[1]) <= len(mesh_of(a, g)[1])
    assert sum(faces_b.values()) < 0.1 * sum(faces_a.values()), name


def test_visual_geoms_stay_in_place(robot_models) -> None:
    """Every decimated vertex lies on the original surface, in the world, at the default pose."""
    name, a, b = robot_models
    da, db = forward(a), forward(b)
    vis = np.flatnonzero(is_visual(a) & (a.geom_type == MESH))
    pooled = []
    for g in vis:
        dist = nearest_distance(world_vertices(b, db, g), world_vertices(a, da, g))
        assert dist.mean() < 5e-3, (name, g, dist.mean())
        pooled.append(dist)
    assert np.median(np.concatenate(pooled)) < 1e-3


@pytest.mark.parametrize("task", list(TASKS))
def test_physics_identical_across_visual_modes(make_env, task: str) -> None:
    fast = make_env(task, num_envs=2, seed=0, visual="fast")
    full = make_env(task, num_envs=2, seed=0, visual="full")
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        np.testing.assert_array_equal(getattr(fast.model, field), getattr(full.model, field))
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = rng.uniform(-1, 1, (2, fast.action_dim))
        out_fast, out_full = fast.step(actions), full.step(actions)
        assert torch.equal(out_fast[0]["state"], out_full[0]["state"])
        assert torch.equal(out_fast[1], out_full[1])


# -- decimation on a constructed spec -----------------------------------------------------------
def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    t = (1 + 5**0.5) / 2
    vert = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t)]
    vert += [(0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    face = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4)]
    face += [(11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8)]
    face += [(3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(v, dtype=float) / np.linalg.norm(v) for v in vert]
    for _ in range(subdivisions):
        mid: dict[tuple[int, int], int] = {}

        def midpoint(i: int, j: int, mid=mid) -> int:
            key = (min(i, j), max(i, j))
            if key not in mid:
                v = verts[i] + verts[j]
                verts.append(v / np.linalg.norm(v))
                mid[key] = len(verts) - 1
            return mid[key]

        new = []
        for i, j, k in face:
            a, b, c = midpoint(i, j), midpoint(j, k), midpoint(k, i)
            new += [(i, a, c), (j, b, a), (k, c, b), (a, b, c)]
        face = new
    return np.array(verts), np.array(face)


AXES = np.array([0.1, 0.05, 0.03])
ROT = np.array([[0.0, -1.0, 0.0], [0.6, 0.0, -0.8], [0.8, 0.0, 0.6]])  # a proper rotation
CENTER = np.array([0.3, -0.1, 0.2])
BODY_POS, BODY_QUAT = np.array([0.1, 0.2, 0.3]), np.array([0.9, 0.1, -0.3, 0.3])
GEOM_POS = np.array([0.05, 0.0, 0.0])


def ellipsoid(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """An ellipsoid off the origin and turned, so its compiled mesh frame is far from the geom's."""
    unit, face = icosphere(subdivisions)
    return (unit * AXES) @ ROT.T + CENTER, face


def make_spec(blob_faces: int = 3) -> mujoco.MjSpec:
    vert, face = ellipsoid(blob_faces)
    tiny_vert, tiny_face = icosphere(0)
    spec = mujoco.MjSpec()
    for name, v, f in [
        ("blob", vert, face),
        ("shared", vert, face),
        ("tiny", tiny_vert, tiny_face),
    ]:
        spec.add_mesh(name=name, uservert=v.reshape(-1).tolist(), userface=f.reshape(-1).tolist())
    body = spec.worldbody.add_body(name="body", pos=BODY_POS.tolist(), quat=BODY_QUAT.tolist())
    hidden = {"contype": 0, "conaffinity": 0}
    body.add_geom(name="vis", type=MESH, meshname="blob", pos=GEOM_POS.tolist(), **hidden)
    body.add_geom(type=MESH, meshname="blob", pos=GEOM_POS.tolist(), **hidden)  # unnamed
    body.add_geom(name="col", type=MESH, meshname="shared", pos=GEOM_POS.tolist())
    body.add_geom(name="vis_shared", type=MESH, meshname="shared", pos=GEOM_POS.tolist(), **hidden)
    body.add_geom(name="vis_tiny", type=MESH, meshname="tiny", **hidden)
    return spec


def ellipsoid_radius(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    """For each world vertex of geom g, its radius in the ellipsoid's own unit frame (1 = on it)."""
    body_mat = data.xmat[model.geom_bodyid[g]].reshape(3, 3)
    local = (world_vertices(model, data, g) - data.xpos[model.geom_bodyid[g]]) @ body_mat
    unit = ((local - GEOM_POS - CENTER) @ ROT) / AXES
    return np.linalg.norm(unit, axis=-1)


@pytest.fixture
def cache(tmp_path, monkeypatch) -> pathlib.Path:
    monkeypatch.setenv("MVP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def geom_id(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def test_decimation_of_a_constructed_spec(cache) -> None:
    original = make_spec().compile()
    spec = make_spec()
    decimate_visual_meshes(spec, 0.05, min_faces=60)
    model = spec.compile()
    data, data0 = forward(model), forward(original)
    unnamed = 1  # the second geom of the body

    for g in (geom_id(model, "vis"), unnamed, geom_id(model, "vis_shared")):
        faces = len(mesh_of(model, g)[1])
        assert faces < 0.1 * 1280, faces  # 5 % of 1280, at least 60 (a few more allowed)
        radius = ellipsoid_radius(model, data, g)
        assert np.abs(radius - 1).max() < 0.15 and np.abs(radius - 1).mean() < 0.05, g
        np.testing.assert_allclose(ellipsoid_radius(original, data0, g), 1.0, atol=1e-6)
    # The shared mesh keeps its original for the collision geom; its visual geom gets a copy.
    col, vis_shared = geom_id(model, "col"), geom_id(model, "vis_shared")
    np.testing.assert_array_equal(mesh_of(model, col)[0], mesh_of(original, col)[0])
    np.testing.assert_array_equal(mesh_of(model, col)[1], mesh_of(original, col)[1])
    for field in ("geom_size", "geom_pos", "geom_quat"):
        np.testing.assert_array_equal(getattr(model, field)[col], getattr(original, field)[col])
    assert model.geom_dataid[vis_shared] != model.geom_dataid[col]
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MESH, m) for m in range(model.nmesh)}
    assert names == {"blob", "shared", "shared__fast", "tiny"}
    # A mesh already under min_faces is kept as it is.
    tiny = geom_id(model, "vis_tiny")
    assert len(mesh_of(model, tiny)[1]) == 20
    np.testing.assert_allclose(
        np.sort(world_vertices(model, data, tiny), 0),
        np.sort(world_vertices(original, data0, tiny), 0),
        atol=1e-6,  # vertices are merged at 1e-6 before decimation
    )


def test_decimated_meshes_are_cached(cache) -> None:
    def decimated() -> mujoco.MjModel:
        spec = make_spec()
        decimate_visual_meshes(spec, 0.05, min_faces=60)
        return spec.compile()

    assert cache_dir() == cache
    first = decimated()
    files = sorted((cache / "meshes").glob("*.npz"))
    assert len(files) == 1  # blob and shared are one mesh; tiny needs no decimation
    assert decimated().mesh_vert.tobytes() == first.mesh_vert.tobytes()  # from the cache
    files[0].write_bytes(b"not an npz file")
    again = decimated()  # a corrupt entry is rebuilt
    assert again.mesh_vert.tobytes() == first.mesh_vert.tobytes()
    with np.load(files[0]) as entry:
        assert set(entry.files) == {"vert", "face"}


def test_cache_dir_default(monkeypatch, tmp_path) -> None:
    monkeypatch.delenv("MVP_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "mvp"


# -- models missing -----------------------------------------------------------------------------
@pytest.mark.parametrize("robot", list(ROBOTS))
def test_missing_models_name_menagerie_root(monkeypatch, tmp_path, robot: str) -> None:
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(ModelNotFoundError, match="MENAGERIE_ROOT"):
        ROBOTS[robot].build_spec()


@pytest.mark.parametrize("task", list(TASKS))
def test_env_without_models_names_menagerie_root(monkeypatch, tmp_path, task: str) -> None:
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(ModelNotFoundError, match="MENAGERIE_ROOT") as err:
        PixMCEnv(task, num_envs=1, obs=("state",))
    assert str(tmp_path) in str(err.value)


def test_a_damaged_mesh_file_is_named(monkeypatch, tmp_path) -> None:
    import os

    from mvp.envs.assets import ModelCompileError

    source = pathlib.Path(os.environ["MENAGERIE_ROOT"]) / "franka_emika_panda"
    robot = tmp_path / "franka_emika_panda"
    (robot / "assets").mkdir(parents=True)
    for f in source.rglob("*"):  # links to every file, one mesh replaced by junk
        if f.is_file():
            (robot / f.relative_to(source)).symlink_to(f)
    damaged = robot / "assets" / "finger_0.obj"
    damaged.unlink()
    damaged.write_bytes(bytes(range(256)))
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(ModelCompileError, match="mesh 'finger_0'") as err:
        PixMCEnv("FrankaReach", num_envs=1, obs=("state",))
    assert str(damaged) in str(err.value) and f"MENAGERIE_ROOT={tmp_path}" in str(err.value)


def test_missing_models_are_one_line_from_the_command(monkeypatch, tmp_path, capsys) -> None:
    from mvp.cli import main

    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(SystemExit) as exit_:
        main(["solve", "--task", "FrankaReach", "--episodes", "1"])
    err = capsys.readouterr().err
    assert exit_.value.code == 1 and len(err.strip().splitlines()) == 1
    assert f"MENAGERIE_ROOT={tmp_path} does not hold a usable" in err and "--debug" in err
    with pytest.raises(ModelNotFoundError):  # --debug: the error itself, with its traceback
        main(["solve", "--task", "FrankaReach", "--episodes", "1", "--debug"])
