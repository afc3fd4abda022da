"""Robot models, fast visual meshes and rendering backends: the paths that must fail clearly."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mvp.envs import PixMCEnv
from mvp.envs.assets import ModelNotFoundError, decimate_visual_meshes, menagerie_spec
from mvp.envs.render import RenderBackendError, make_renderer
from mvp.envs.robots import FRANKA


def test_missing_models_name_menagerie_root(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    with pytest.raises(ModelNotFoundError, match="MENAGERIE_ROOT"):
        menagerie_spec("franka_emika_panda", "panda")
    with pytest.raises(ModelNotFoundError, match="MENAGERIE_ROOT"):
        PixMCEnv("FrankaReach", 1)


def test_decimation_keeps_collision_and_placement(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MVP_CACHE_DIR", str(tmp_path))
    full = FRANKA.build_spec().compile()
    spec = FRANKA.build_spec()
    decimate_visual_meshes(spec, 0.05)
    fast = spec.compile()
    visual = lambda m: [g for g in range(m.ngeom) if m.geom_contype[g] == 0]  # noqa: E731
    collision = lambda m: [g for g in range(m.ngeom) if m.geom_contype[g] != 0]  # noqa: E731
    # Physics is untouched: the same collision geoms with the same meshes.
    cf, cs = collision(full), collision(fast)
    np.testing.assert_array_equal(full.geom_size[cf], fast.geom_size[cs])
    np.testing.assert_allclose(full.geom_pos[cf], fast.geom_pos[cs])
    for gf, gs in zip(cf, cs, strict=True):
        if full.geom_type[gf] == mujoco.mjtGeom.mjGEOM_MESH:
            assert (
                full.mesh_vertnum[full.geom_dataid[gf]] == fast.mesh_vertnum[fast.geom_dataid[gs]]
            )
    faces = lambda m: sum(m.mesh_facenum[m.geom_dataid[g]] for g in visual(m))  # noqa: E731
    assert faces(fast) < 0.1 * faces(full)
    # Visual geoms stay where they were (the mesh frame shifts a little with decimation).
    df, ds = mujoco.MjData(full), mujoco.MjData(fast)
    df.qpos[:7] = ds.qpos[:7] = FRANKA.default_q[:7]
    mujoco.mj_forward(full, df)
    mujoco.mj_forward(fast, ds)
    np.testing.assert_allclose(df.geom_xpos[visual(full)], ds.geom_xpos[visual(fast)], atol=1e-2)
    assert list((tmp_path / "meshes").glob("*.npz"))  # cached for the next build


def test_corrupt_mesh_cache_is_rebuilt(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MVP_CACHE_DIR", str(tmp_path))
    decimate_visual_meshes(FRANKA.build_spec(), 0.05)
    for f in (tmp_path / "meshes").glob("*.npz"):
        f.write_bytes(b"not a zip")
    spec = FRANKA.build_spec()
    decimate_visual_meshes(spec, 0.05)
    assert spec.compile().nmesh > 0


def test_no_backend_names_packages(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    with pytest.raises(RenderBackendError, match="libegl1.*libosmesa6"):
        make_renderer(model, 16, 16)


def test_unknown_visual_mode() -> None:
    with pytest.raises(ValueError, match="fast, full"):
        PixMCEnv("FrankaReach", 1, visual="pretty")
