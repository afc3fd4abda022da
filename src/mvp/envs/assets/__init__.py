"""Robot models from MuJoCo Menagerie, and the fast visual meshes built from them.

Models come through the `mujoco-menagerie` package: it downloads a model on first use, or reads it
from the folder named by `MENAGERIE_ROOT` (one sub-folder per robot) and downloads nothing.

The fast visual mode replaces every visual-only mesh by a decimated copy. Software rendering cost
grows with the triangle count (the Menagerie panda has 136k visual faces), so this is what makes
CPU pixel rendering fast. Decimated meshes are computed once and cached on disk, keyed by a hash of
the source mesh and the target face count. Collision meshes are never touched: physics is identical
in every visual mode.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
import re

import mujoco
import numpy as np

from mvp.errors import UserError
from mvp.files import write_atomic


class ModelNotFoundError(UserError, RuntimeError):
    """A robot model could not be obtained (offline and not under MENAGERIE_ROOT)."""


def menagerie_spec(robot: str, entry: str) -> mujoco.MjSpec:
    """The editable spec of one Menagerie model entry (e.g. `franka_emika_panda`, `panda`)."""
    import mujoco_menagerie  # only when a robot model is built

    try:
        return mujoco_menagerie.get(robot).spec(entry)
    except mujoco_menagerie.MenagerieError as err:
        root = os.environ.get("MENAGERIE_ROOT")
        where = (
            f"MENAGERIE_ROOT={root} does not hold a usable '{robot}' folder"
            if root
            else "the model could not be downloaded"
        )
        raise ModelNotFoundError(
            f"robot model '{robot}/{entry}' is unavailable: {where} ({err}). Without network, set "
            f"MENAGERIE_ROOT to a folder holding one sub-folder per Menagerie robot "
            f"(franka_emika_panda, kuka_iiwa_14, wonik_allegro)."
        ) from err


class ModelCompileError(UserError, ValueError):
    """A robot or scene model MuJoCo cannot compile (a damaged mesh file, say)."""


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """`spec.compile()`, whose error names the file behind the element MuJoCo names (MuJoCo's
    own says "Element name 'finger_0'", not which file on disk is damaged)."""
    try:
        return spec.compile()
    except ValueError as err:
        message = " ".join(str(err).split())
        named = re.search(r"Element name '([^']+)'", message)
        meshes = [m for m in spec.meshes if named and m.name == named[1] and m.file]
        if not meshes:
            raise
        mesh = meshes[0]
        path = os.path.join(spec.modelfiledir, spec.meshdir, mesh.file)
        where = path if os.path.isfile(path) else mesh.file
        root = os.environ.get("MENAGERIE_ROOT")
        fix = (
            f"restore it from the Menagerie (it is read from MENAGERIE_ROOT={root})"
            if root
            else "remove the robot's cached download to fetch it again"
        )
        raise ModelCompileError(
            f"MuJoCo cannot read the mesh '{mesh.name}' of the robot model ({where}): {message}; "
            f"the file is damaged or not a mesh: {fix}"
        ) from err


def cache_dir() -> pathlib.Path:
    """Where derived assets (decimated meshes) are cached: `$MVP_CACHE_DIR` or ~/.cache/mvp."""
    root = os.environ.get("MVP_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "mvp"
    )
    return pathlib.Path(root)


def _merge_vertices(vert: np.ndarray, face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # OBJ meshes repeat a vertex once per normal/uv; decimating them unmerged tears the surface.
    uniq, inverse = np.unique(np.round(vert, 6), axis=0, return_inverse=True)
    face = inverse.reshape(-1)[face]
    keep = (face[:, 0] != face[:, 1]) & (face[:, 1] != face[:, 2]) & (face[:, 0] != face[:, 2])
    return uniq, face[keep]


def _decimate(vert: np.ndarray, face: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification  # only when a mesh is decimated (then cached)

    vert, face = _merge_vertices(vert, face)
    if len(face) <= max_faces:
        return vert, face
    key = hashlib.sha256(
        vert.astype(np.float32).tobytes()
        + face.astype(np.int32).tobytes()
        + str(max_faces).encode()
    ).hexdigest()[:24]
    path = cache_dir() / "meshes" / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path) as cached:
                return cached["vert"], cached["face"]
        except (OSError, ValueError, KeyError):
            pass  # a corrupt cache entry is rebuilt below
    vd, fd = fast_simplification.simplify(
        vert.astype(np.float32), face.astype(np.int32), target_reduction=1.0 - max_faces / len(face)
    )
    # atomic: concurrent builders never see a half-written file
    write_atomic(path, lambda f: np.savez(f, vert=vd, face=fd))
    return vd, fd


def decimate_visual_meshes(spec: mujoco.MjSpec, face_fraction: float, min_faces: int = 60) -> None:
    """Point every visual-only mesh geom of `spec` at a decimated copy of its mesh, in place.

    Each mesh keeps `face_fraction` of its faces (at least `min_faces`). A mesh used only by visual
    geoms is replaced; one shared with a collision geom keeps its original for physics.
    """
    model = compile_spec(spec)
    # Some models (the Allegro hand) take link masses from their visual meshes; freeze every body's
    # inertia as compiled from the original meshes, so that decimation never changes the physics.
    for body in spec.bodies[1:]:
        b = model.body(body.name)
        body.explicitinertial = True
        body.mass = float(b.mass[0])
        body.ipos = b.ipos.tolist()
        body.iquat = b.iquat.tolist()
        body.inertia = b.inertia.tolist()
        body.fullinertia = [np.nan] * 6  # unset: the compiled diagonal + iquat replace it
    visual, collision = {}, set()
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mesh_id = int(model.geom_dataid[g])
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            visual.setdefault(mesh_id, []).append(g)
        else:
            collision.add(mesh_id)
    for mesh_id, geoms in visual.items():
        va, vn = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
        fa, fn = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
        vert, face = _decimate(
            model.mesh_vert[va : va + vn].astype(np.float64),
            model.mesh_face[fa : fa + fn],
            max(min_faces, int(fn * face_fraction)),
        )
        # Compiled vertices sit in the mesh's own inertial frame; move them back to the geom frame
        # so that the recompiled geom lands where the original did.
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.mesh_quat[mesh_id])
        vert = vert.astype(np.float64) @ rot.reshape(3, 3).T + model.mesh_pos[mesh_id]
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MESH, mesh_id)
        if mesh_id in collision:
            new_name = f"{name}__fast"
        else:
            spec.delete(spec.mesh(name))
            new_name = name
        spec.add_mesh(
            name=new_name, uservert=vert.reshape(-1).tolist(), userface=face.reshape(-1).tolist()
        )
        for g in geoms:
            geom_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            # geoms are matched by index when unnamed: the spec and the model list them in one order
            spec_geom = spec.geom(geom_name) if geom_name else spec.geoms[g]
            spec_geom.meshname = new_name
