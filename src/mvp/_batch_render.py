"""A batched renderer of one camera's frames for many envs of one model: every env a tile of one
framebuffer, every geom one instanced draw over the envs that see it, one readback.

What it draws is what MuJoCo's own renderer (`mjr_render`, fixed-function OpenGL) draws for the
scenes of PixMC's `fast` visual mode, reproduced in GLSL: the same triangles (MuJoCo's own
tessellation of spheres, boxes and planes; meshes with MuJoCo's normals), the
same per-vertex lighting (the fixed-function equation with a local viewer: the headlight and the
model's lights, spot cone and attenuation included), the same materials (ambient and diffuse from
the geom's colour, specular grey, shininess x 128, emission) and the floor's texture. It does not
draw shadows, reflections, fog, haze, skyboxes, transparency, text or decorations: a model that
needs them is refused (`UnsupportedScene`), so that the frames never silently differ. One case
cannot be told from the model: a camera below a plane (MuJoCo then draws the plane from behind,
transparent; here it is culled, as a PixMC wrist camera never goes below the floor). The frames
check (tests/envs/test_batch_render.py) compares it with MuJoCo's renderer on every task.

Each env's tile is clipped to its own view (`gl_ClipDistance`), so a triangle outside one env's
frustum never reaches its neighbour's tile. Geoms outside an env's view are not drawn for it
(mvp._frustum's test, the same conservative bounds).

Imports numpy, mujoco and moderngl only: it runs in the render worker processes
(mvp._render_worker), which must not load torch.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from mvp._frustum import FrustumCuller


class UnsupportedScene(ValueError):
    """The model draws something the batched renderer does not reproduce."""


def _glsl(value: Any) -> str:
    """A GLSL literal of a float or a vector of 2-4 floats."""
    if isinstance(value, (int, float)):
        return repr(float(value))
    return f"vec{len(value)}(" + ", ".join(repr(float(v)) for v in value) + ")"


def _constants(values: dict[str, Any]) -> str:
    """The lights' values as GLSL constants (arrays of one entry per light): uniforms would be
    trimmed by the compiler to the entries the shader reads."""
    out = []
    for name, value in values.items():
        if isinstance(value, list):
            kind = "float" if isinstance(value[0], (int, float)) else f"vec{len(value[0])}"
            items = ", ".join(_glsl(v) for v in value)
            out.append(f"const {kind} {name}[{len(value)}] = {kind}[{len(value)}]({items});")
        else:
            out.append(f"const vec{len(value)} {name} = {_glsl(value)};")
    return "\n".join(out) + "\n"


def _shade(lights: list[str], values: dict[str, Any]) -> str:
    """GLSL: `vec4 shade(vec3 eye, vec3 n)`, the fixed-function lighting of a vertex at eye-space
    position `eye` with unit normal `n` (local viewer; colour material: ambient = diffuse =
    mat_ambient), for lights `lights` in order: "head" (the headlight: directional, from the
    viewer), "dir" (a model's directional light) or "spot", whose colours, attenuation and cones
    are `values` (BatchRenderer._lights). Model light k's eye-space position and spot direction
    are LP{k} and LD{k}, defined by the caller. Each light written out."""
    terms = []
    for k, kind in enumerate(lights):
        if kind == "head":
            where = f"vec3 L{k} = vec3(0.0, 0.0, 1.0);\n    float att{k} = 1.0;"
        elif kind == "dir":
            where = f"vec3 L{k} = normalize(LP{k}.xyz);\n    float att{k} = 1.0;"
        else:
            where = (
                f"vec3 d{k} = LP{k}.xyz - eye;\n"
                f"    float dist{k} = length(d{k});\n"
                f"    vec3 L{k} = d{k} / dist{k};\n"
                f"    float att{k} = 1.0 / dot(light_atten[{k}], "
                f"vec3(1.0, dist{k}, dist{k} * dist{k}));\n"
            )
            if values["light_cutoff"][k] > -1.5:  # a cone (else OpenGL's 180: none, no exponent)
                where += (
                    f"\n    float cs{k} = dot(-L{k}, normalize(LD{k}));\n"
                    f"    att{k} *= cs{k} >= light_cutoff[{k}] ? "
                    f"pow(max(cs{k}, 0.0), light_exponent[{k}]) : 0.0;"
                )
        terms.append(
            f"""    {where}
    float ndl{k} = dot(n, L{k});
    vec4 t{k} = light_ambient[{k}] * mat_ambient;
    if (ndl{k} > 0.0) {{
        t{k} += ndl{k} * light_diffuse[{k}] * mat_ambient;
        float ndh{k} = max(dot(n, normalize(L{k} + V)), 0.0);
        t{k} += pow(ndh{k}, mat_shininess) * light_specular[{k}] * mat_specular;
    }}
    c += att{k} * t{k};"""
        )
    return (
        """
uniform vec4 mat_ambient;  // ambient = diffuse = the geom's rgba (colour material)
uniform vec4 mat_specular;
uniform vec4 mat_emission;
uniform float mat_shininess;
"""
        + _constants(values)
        + """
vec4 shade(vec3 eye, vec3 n) {
    vec3 V = normalize(-eye);  // local viewer
    vec4 c = mat_emission + global_ambient * mat_ambient;
"""
        + "\n".join(terms)
        + """
    return vec4(clamp(c.rgb, 0.0, 1.0), mat_ambient.a);
}
"""
    )


_COMMON = """
#version 330
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
in vec4 in_mv0;  // per instance: the modelview matrix's rows (eye from geom)
in vec4 in_mv1;
in vec4 in_mv2;
in vec2 in_tile; // the env's tile: column, row from the bottom
uniform mat4 proj;
uniform vec2 grid;  // tiles per row, tiles per column
out vec2 v_uv;
out float gl_ClipDistance[4];
"""

_PLACE = """
    vec4 clip = proj * eye;
    gl_ClipDistance[0] = clip.w + clip.x;  // clipped to this env's own view
    gl_ClipDistance[1] = clip.w - clip.x;
    gl_ClipDistance[2] = clip.w + clip.y;
    gl_ClipDistance[3] = clip.w - clip.y;
    // NDC [-1, 1] of the tile into the whole framebuffer's
    clip.x = (clip.x + clip.w * (2.0 * in_tile.x + 1.0)) / grid.x - clip.w;
    clip.y = (clip.y + clip.w * (2.0 * in_tile.y + 1.0)) / grid.y - clip.w;
    gl_Position = clip;
    v_uv = in_uv;
"""

_GEOM_FRAGMENT = """
#version 330
in vec4 v_color;
in vec2 v_uv;
uniform sampler2D tex;
uniform bool textured;
out vec4 f_color;
void main() {
    f_color = textured ? v_color * texture(tex, v_uv) : v_color;
}
"""

_FLOOR_MAIN = """
uniform sampler2D tex;
uniform bool textured;
uniform vec2 grid_start;  // the first interior grid line (x, y): -size + pad
uniform vec2 grid_step;   // the interior cells' size
uniform vec2 grid_cells;  // interior cells
uniform vec2 plane_size;  // the plane's half sizes
out vec4 f_color;

// the grid cell [lo, hi] of coordinate x along one axis, as MuJoCo lays out the grid lines
vec2 cell(float x, float start, float step, float cells, float half_size) {
    float end = start + cells * step;
    if (x < start) return vec2(-half_size, start);
    if (x >= end) return vec2(end, half_size);
    float i = min(floor((x - start) / step), cells - 1.0);
    return vec2(start + i * step, start + (i + 1.0) * step);
}

vec4 corner(mat4 mv, vec3 n, float x, float y) {
    return shade((mv * vec4(x, y, 0.0, 1.0)).xyz, n);
}

void main() {
    mat4 mv = transpose(mat4(f_mv0, f_mv1, f_mv2, vec4(0.0, 0.0, 0.0, 1.0)));
    vec3 n = normalize(mat3(mv) * vec3(0.0, 0.0, 1.0));
    vec2 cx = cell(v_xy.x, grid_start.x, grid_step.x, grid_cells.x, plane_size.x);
    vec2 cy = cell(v_xy.y, grid_start.y, grid_step.y, grid_cells.y, plane_size.y);
    float u = (v_xy.x - cx.x) / (cx.y - cx.x);
    float v = (v_xy.y - cy.x) / (cy.y - cy.x);
    // the quad (v0, v1, v2, v3) = (x0 y0, x1 y0, x1 y1, x0 y1) split along v1-v3, as Mesa splits
    // MuJoCo's quads: triangles (v0, v1, v3) and (v1, v2, v3)
    vec4 c1 = corner(mv, n, cx.y, cy.x);
    vec4 c3 = corner(mv, n, cx.x, cy.y);
    vec4 c;
    if (u + v <= 1.0) {
        c = (1.0 - u - v) * corner(mv, n, cx.x, cy.x) + u * c1 + v * c3;
    } else {
        c = (1.0 - v) * c1 + (u + v - 1.0) * corner(mv, n, cx.y, cy.y) + (1.0 - u) * c3;
    }
    f_color = textured ? c * texture(tex, v_uv) : c;
}
"""


def _shaders(lights: list[str], values: dict[str, Any], floor: bool) -> tuple[str, str]:
    """The vertex and fragment shaders of geoms (lit per vertex, as MuJoCo lights them) or, with
    `floor`, of a plane: drawn as a few large quads, each pixel given the colour Gouraud shading
    of MuJoCo's grid of quads would give it (the grid cell's triangle, its three corners lit and
    interpolated: perspective-correct interpolation is affine in the plane), then textured."""
    model = [k for k, kind in enumerate(lights) if kind != "head"]
    inputs = "".join(f"in vec4 in_lp{k};\nin vec3 in_ld{k};\n" for k in model)
    if not floor:
        defs = "".join(f"#define LP{k} in_lp{k}\n#define LD{k} in_ld{k}\n" for k in model)
        vertex = (
            _COMMON
            + inputs
            + defs
            + _shade(lights, values)
            + """
out vec4 v_color;
void main() {
    mat4 mv = transpose(mat4(in_mv0, in_mv1, in_mv2, vec4(0.0, 0.0, 0.0, 1.0)));
    vec4 eye = mv * vec4(in_pos, 1.0);
    v_color = shade(eye.xyz, normalize(mat3(mv) * in_normal));
"""
            + _PLACE
            + "}\n"
        )
        return vertex, _GEOM_FRAGMENT
    flat_out = "".join(f"flat out vec4 f_lp{k};\nflat out vec3 f_ld{k};\n" for k in model)
    flat_set = "".join(f"    f_lp{k} = in_lp{k};\n    f_ld{k} = in_ld{k};\n" for k in model)
    vertex = (
        _COMMON
        + inputs
        + flat_out
        + """
out vec2 v_xy;  // the point in the plane's frame
flat out vec4 f_mv0;
flat out vec4 f_mv1;
flat out vec4 f_mv2;
void main() {
    mat4 mv = transpose(mat4(in_mv0, in_mv1, in_mv2, vec4(0.0, 0.0, 0.0, 1.0)));
    vec4 eye = mv * vec4(in_pos, 1.0);
    v_xy = in_pos.xy;
    f_mv0 = in_mv0;
    f_mv1 = in_mv1;
    f_mv2 = in_mv2;
"""
        + flat_set
        + _PLACE
        + "}\n"
    )
    flat_in = "".join(f"flat in vec4 f_lp{k};\nflat in vec3 f_ld{k};\n" for k in model)
    defs = "".join(f"#define LP{k} f_lp{k}\n#define LD{k} f_ld{k}\n" for k in model)
    fragment = (
        "\n#version 330\nin vec2 v_uv;\nin vec2 v_xy;\n"
        "flat in vec4 f_mv0;\nflat in vec4 f_mv1;\nflat in vec4 f_mv2;\n"
        + flat_in
        + defs
        + _shade(lights, values)
        + _FLOOR_MAIN
    )
    return vertex, fragment


_FLOOR_BLOCKS = 4
"""A plane is drawn as _FLOOR_BLOCKS x _FLOOR_BLOCKS quads, each culled on its own, each pixel
shaded as MuJoCo's grid of quads would shade it (the floor of a PixMC scene is 3,600 quads of
MuJoCo's grid, 7,200 triangles: most of a frame's vertex work, were they drawn as MuJoCo draws
them)."""


@dataclass
class _Item:
    """One thing drawn: a geom (or a block of a plane's grid), its triangles in the geom's frame,
    its material, and its bounding sphere in that frame for culling."""

    objtype: int  # mjOBJ_GEOM or mjOBJ_SITE
    objid: int
    first: int  # first vertex in the vertex buffer
    count: int  # vertices (3 per triangle)
    center: np.ndarray  # (3,) bounding sphere's centre in the geom's frame
    radius: float  # inf: never culled
    rgba: np.ndarray
    specular: float
    shininess: float
    emission: float
    texid: int  # -1: untextured
    plane: tuple | None = None  # a plane's grid (start, step, cells, half sizes): drawn per pixel

    @property
    def kind(self) -> int:
        """Its program: 0 for geoms, 1 for planes."""
        return 0 if self.plane is None else 1


def _quads(quads: np.ndarray) -> np.ndarray:
    """(Q, 4, ...) quads (v0, v1, v2, v3) as (2Q, 3, ...) triangles split along v1-v3, as Mesa
    splits the GL_QUADS of MuJoCo's display lists: (v0, v1, v3), (v1, v2, v3)."""
    return np.concatenate([quads[:, [0, 1, 3]], quads[:, [1, 2, 3]]], axis=0)


def _sphere(slices: int, stacks: int) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's unit sphere (render_context.c, `sphere`): triangles (T, 3, 3) and their normals."""
    half = stacks // 2

    def vert(az: float, el: float) -> np.ndarray:
        return np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])

    tris, quads = [], []
    for sign in (-1, 1):
        el1 = np.float32(0.5 * math.pi * sign * (half - 1) / half)
        for j in range(slices):
            az1 = np.float32(2.0 * math.pi * j / slices)
            az2 = np.float32(2.0 * math.pi * (j + 1) / slices)
            v1, v2, pole = vert(az1, el1), vert(az2, el1), np.array([0.0, 0.0, sign])
            tris.append([v1, v2, pole] if sign > 0 else [pole, v2, v1])
    for sign in (-1, 1):
        for i in range(half - 1):
            el1 = np.float32(0.5 * math.pi * sign * i / half)
            el2 = np.float32(0.5 * math.pi * sign * (i + 1) / half)
            for j in range(slices):
                az1 = np.float32(2.0 * math.pi * j / slices)
                az2 = np.float32(2.0 * math.pi * (j + 1) / slices)
                q = [vert(az1, el1), vert(az2, el1), vert(az2, el2), vert(az1, el2)]
                quads.append(q if sign > 0 else q[::-1])
    pos = np.concatenate([np.array(tris), _quads(np.array(quads))], axis=0)
    return pos, pos.copy()  # a unit sphere's normal is its point


def _box(numquads: int) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's unit box [-1, 1]^3 (render_context.c, `makeBuiltin`): each face a numquads x
    numquads grid of quads with the face's normal, in MuJoCo's vertex order."""
    d = np.float32(2.0 / numquads)
    quads, normals = [], []
    for x in range(numquads):
        for y in range(numquads):
            a0, a1 = d * x - 1, d * (x + 1) - 1
            b0, b1 = d * y - 1, d * (y + 1) - 1
            faces = [
                ((0, 0, 1), [(a0, b0, 1), (a1, b0, 1), (a1, b1, 1), (a0, b1, 1)]),
                ((0, 0, -1), [(a0, b1, -1), (a1, b1, -1), (a1, b0, -1), (a0, b0, -1)]),
                ((1, 0, 0), [(1, a0, b0), (1, a1, b0), (1, a1, b1), (1, a0, b1)]),
                ((-1, 0, 0), [(-1, a0, b1), (-1, a1, b1), (-1, a1, b0), (-1, a0, b0)]),
                ((0, -1, 0), [(a0, -1, b0), (a1, -1, b0), (a1, -1, b1), (a0, -1, b1)]),
                ((0, 1, 0), [(a0, 1, b1), (a1, 1, b1), (a1, 1, b0), (a0, 1, b0)]),
            ]
            for n, q in faces:
                quads.append(q)
                normals.append([n] * 4)
    return _quads(np.array(quads, float)), _quads(np.array(normals, float))


def _plane_grid(size: np.ndarray) -> list[np.ndarray]:
    """MuJoCo's grid of a finite plane (render_context.c, `makePlane`): the x and y grid lines,
    in the plane's frame, in metres."""
    lines = []
    for k in range(2):
        sz2 = max(float(size[2]), float(size[k]) / (200 - 2))  # mjMAXPLANEGRID = 200
        nn = int(math.floor(float(size[k]) / max(1e-15, sz2)))
        nn -= nn % 2
        pad = float(size[k]) - nn * sz2
        nn += 2
        grid = np.zeros(nn + 1)
        for x in range(nn):
            if x == 0:
                left = -float(size[k])
                right = left + pad
            else:
                left = -float(size[k]) + pad + (x - 1) * sz2 * 2
                right = left + (pad if x == nn - 1 else sz2 * 2)
            grid[x], grid[x + 1] = left, max(left, right)
        lines.append(grid)
    return lines


def _mesh(model: Any, mesh: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A mesh's triangles, per-corner normals and texture coordinates as mjr_uploadMesh makes
    them: the stored vertex normal, or the face's normal where the two differ by more than
    acos(0.8) (meshes without texture coordinates)."""
    va, fa, fn = model.mesh_vertadr[mesh], model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    na = model.mesh_normaladr[mesh]
    faces = model.mesh_face[fa : fa + fn]
    vert = model.mesh_vert[va + faces].astype(np.float32)  # (F, 3, 3)
    normal = model.mesh_normal[na + model.mesh_facenormal[fa : fa + fn]].astype(np.float32)
    face = np.cross(vert[:, 1] - vert[:, 0], vert[:, 2] - vert[:, 0])
    face /= np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-30)
    if model.mesh_texcoordadr[mesh] >= 0:
        ta = model.mesh_texcoordadr[mesh]
        uv = model.mesh_texcoord[ta + model.mesh_facetexcoord[fa : fa + fn]].astype(np.float32)
    else:
        uv = np.zeros(vert.shape[:2] + (2,), np.float32)
        far = np.einsum("fkj,fj->fk", normal, face) < 0.8
        normal = np.where(far[:, :, None], face[:, None, :], normal)
    return vert, normal, uv


def _layout(program: Any, buffer: Any, fmt: str, names: list[str]) -> tuple:
    """A vertex array's binding of `buffer` (`fmt`: one part per name, then its divisor) with
    the attributes `program` does not read skipped as padding."""
    body, _, per = fmt.partition("/")
    parts, divisor = body.split(), f"/{per}" if per else ""
    keep, out = [], []
    for part, name in zip(parts, names, strict=True):
        if name in program:
            keep.append(name)
            out.append(part)
        else:
            out.append(f"{int(part[:-1]) * 4}x")  # float parts: 4 bytes each
    return (buffer, " ".join(out) + divisor, *keep)


_MAX_FRAMEBUFFER = 16384
"""The largest framebuffer side (llvmpipe's, and common GPUs')."""


class BatchRenderer:
    """Frames of `camera` at `height` x `width` for up to `max_envs` envs of `model`, drawn in
    one pass: `render(poses)` after `pose(data, slot)` for each env."""

    def __init__(self, model: Any, camera: str, height: int, width: int, max_envs: int):
        import moderngl  # the render worker's process only
        import mujoco

        self.model, self.height, self.width = model, height, width
        self.culler = FrustumCuller(model, camera, height, width)  # its planes and bounds
        self.cam = self.culler.cam
        self._check(model, mujoco, self.cam)
        self.cols = max(1, math.ceil(math.sqrt(max_envs)))
        self.rows = max(1, math.ceil(max_envs / self.cols))
        self.max_envs = max_envs
        if max(self.cols * width, self.rows * height) > _MAX_FRAMEBUFFER:
            raise UnsupportedScene(
                f"{max_envs} envs of {width} x {height} px need a framebuffer of "
                f"{self.cols * width} x {self.rows * height} px, more than {_MAX_FRAMEBUFFER}: "
                "use more render processes (num_workers) or renderer='mujoco'"
            )
        items, verts, index = self._items(model, mujoco)
        self.items = items
        light_values = self._lights(model, mujoco)
        # the EGL device MuJoCo's renderer would take (MUJOCO_EGL_DEVICE_ID: a GPU's index)
        device = int(os.environ.get("MUJOCO_EGL_DEVICE_ID", "0") or 0)
        self.ctx = ctx = moderngl.create_standalone_context(backend="egl", device_index=device)
        try:
            self._setup(model, items, verts, index, light_values, max_envs)
        except BaseException:
            ctx.release()
            raise

    def _setup(
        self,
        model: Any,
        items: list[_Item],
        verts: np.ndarray,
        index: np.ndarray,
        light_values: dict[str, Any],
        max_envs: int,
    ) -> None:
        """The programs, buffers, vertex arrays, framebuffer and textures on `self.ctx`."""
        import moderngl

        ctx, width, height = self.ctx, self.width, self.height
        self.progs = []
        for kind in range(2):
            vertex, fragment = _shaders(self.light_kinds, light_values, floor=kind == 1)
            p = ctx.program(vertex_shader=vertex, fragment_shader=fragment)
            p["proj"].write(self._projection(model).T.copy().tobytes())  # column-major
            p["grid"].value = (float(self.cols), float(self.rows))
            if "tex" in p:
                p["tex"].value = 0
            self.progs.append(p)
        self.vbo = ctx.buffer(verts.astype("f4").tobytes())
        self.ibo = ctx.buffer(index.astype("u4").tobytes())
        # per instance: the modelview's 3 rows, the tile, each model light's position and
        # direction in eye space
        nml = len(self._model_lights)
        self._stride = 12 + 2 + 7 * nml
        fmt = "4f 4f 4f 2f" + " 4f 3f" * nml + "/i"
        names = ["in_mv0", "in_mv1", "in_mv2", "in_tile"]
        for k, kind in enumerate(self.light_kinds):
            if kind != "head":
                names += [f"in_lp{k}", f"in_ld{k}"]
        self._inst = []
        self._vaos = []
        for it in items:
            buf = ctx.buffer(reserve=max_envs * self._stride * 4, dynamic=True)
            self._inst.append(buf)
            prog = self.progs[it.kind]
            self._vaos.append(
                ctx.vertex_array(
                    prog,
                    [
                        _layout(prog, self.vbo, "3f 3f 2f", ["in_pos", "in_normal", "in_uv"]),
                        _layout(prog, buf, fmt, names),
                    ],
                    index_buffer=self.ibo,
                    index_element_size=4,
                )
            )
        size = (self.cols * width, self.rows * height)
        self.fbo = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer(size, 4)],
            depth_attachment=ctx.depth_renderbuffer(size),
        )
        self._frame = np.empty((size[1], size[0], 3), np.uint8)
        self._textures = {}
        for texid in {it.texid for it in items if it.texid >= 0}:
            w, h, adr = model.tex_width[texid], model.tex_height[texid], model.tex_adr[texid]
            nch = model.tex_nchannel[texid]
            tex = ctx.texture((w, h), nch, model.tex_data[adr : adr + w * h * nch].tobytes())
            tex.build_mipmaps()
            tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = True
            self._textures[texid] = tex
        ng = len(items)
        self._xpos = np.zeros((max_envs, ng, 3))
        self._xmat = np.zeros((max_envs, ng, 9))
        self._campos = np.zeros((max_envs, 3))
        self._cammat = np.zeros((max_envs, 9))
        self._light_pos = np.zeros((max_envs, model.nlight, 3))
        self._light_dir = np.zeros((max_envs, model.nlight, 3))
        self._geom_of = np.array([it.objid if it.objtype == 5 else -1 for it in items])
        self._site_of = np.array([it.objid if it.objtype == 6 else -1 for it in items])
        self._center = np.array([it.center for it in items])  # (items, 3)
        self._radius = np.array([it.radius for it in items])
        # Planes last: the depth test then rejects the floor's pixels behind what stands on it
        # before they are shaded (their shading is the costly part); MuJoCo's scene order
        # otherwise. Where another surface lies exactly in a plane (a geom's face flat on the
        # floor) the two z-fight in both renderers, and the winner of a tie can differ.
        self._order = [j for j, it in enumerate(items) if it.plane is None]
        self._order += [j for j, it in enumerate(items) if it.plane is not None]
        self._rank = np.empty(len(items), int)
        self._rank[self._order] = np.arange(len(items))

    @classmethod
    def check(cls, model: Any, camera: str, height: int, width: int) -> None:
        """Raise UnsupportedScene where this renderer cannot draw `model`'s frames of `camera`
        as MuJoCo does; no OpenGL is touched (what `renderer="auto"` asks first)."""
        import mujoco

        self = cls.__new__(cls)
        self.model, self.height, self.width = model, height, width
        self.culler = FrustumCuller(model, camera, height, width)
        self.cam = self.culler.cam
        self._check(model, mujoco, self.cam)
        self._items(model, mujoco)
        self._lights(model, mujoco)

    @staticmethod
    def _check(model: Any, mujoco: Any, cam: int) -> None:
        why = []
        if int(model.cam_projection[cam]) != int(mujoco.mjtProjection.mjPROJ_PERSPECTIVE):
            why.append("an orthographic camera")
        if model.vis.quality.shadowsize > 0 and np.any(model.light_castshadow):
            why.append("shadows (visual.quality.shadowsize > 0 and a light casts them)")
        if model.nmat and np.any(model.mat_reflectance > 0):
            why.append("reflections (a material with reflectance > 0)")
        if model.vis.quality.offsamples > 0:
            why.append("multisampling (visual.quality.offsamples > 0)")
        if np.any(model.cam_sensorsize[cam]):
            why.append("camera intrinsics (sensorsize)")
        if any(int(t) == int(mujoco.mjtTexture.mjTEXTURE_SKYBOX) for t in model.tex_type):
            why.append("a skybox")
        srgb = int(mujoco.mjtColorSpace.mjCOLORSPACE_SRGB)
        if model.ntex and any(int(c) == srgb for c in model.tex_colorspace):
            why.append("sRGB textures (colorspace='sRGB')")
        for i in range(model.nlight):
            kind = int(model.light_type[i])
            if model.light_active[i] and kind not in (
                int(mujoco.mjtLightType.mjLIGHT_SPOT),
                int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
            ):
                why.append(f"light {i} of type {mujoco.mjtLightType(kind).name}")
        if why:
            raise UnsupportedScene(
                "the batched renderer does not draw " + ", ".join(why) + "; use renderer='mujoco'"
            )

    def _items(self, model: Any, mujoco: Any) -> tuple[list[_Item], np.ndarray, np.ndarray]:
        """What MuJoCo's scene holds for this model (default options, every geom in its own
        group), as draw items; their vertices (position, normal, texture coordinates: one row
        each, shared by the triangles that use it) and the triangles' indices into them."""
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * (model.ngeom + model.nsite)))
        cam = mujoco.MjvCamera()
        cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, self.cam
        opt = mujoco.MjvOption()
        mujoco.mjv_updateScene(model, data, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
        q = model.vis.quality
        sphere = _sphere(q.numslices, q.numstacks)
        box = _box(q.numquads)
        items: list[_Item] = []
        verts, index = [], []
        first = nvert = 0

        def add(
            g: Any,
            tri: np.ndarray,
            nor: np.ndarray,
            tuv: np.ndarray,
            center: Any,
            radius: float,
            plane: tuple | None = None,
        ) -> None:
            nonlocal first, nvert
            corners = np.concatenate(
                [tri.reshape(-1, 3), nor.reshape(-1, 3), tuv.reshape(-1, 2)], axis=1
            ).astype("f4")
            unique, inverse = np.unique(corners, axis=0, return_inverse=True)
            n = len(corners)
            verts.append(unique)
            index.append(inverse.ravel() + nvert)
            nvert += len(unique)
            items.append(
                _Item(
                    objtype=int(g.objtype),
                    objid=int(g.objid),
                    first=first,
                    count=n,
                    center=np.asarray(center, float),
                    radius=float(radius),
                    rgba=np.array(g.rgba, "f4"),
                    specular=float(g.specular),
                    shininess=float(g.shininess),
                    emission=float(g.emission),
                    texid=int(g.texid) if g.matid >= 0 else -1,
                    plane=plane,
                )
            )
            first += n

        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if int(g.objtype) not in (int(mujoco.mjtObj.mjOBJ_GEOM), int(mujoco.mjtObj.mjOBJ_SITE)):
                raise UnsupportedScene(
                    f"the scene draws a {mujoco.mjtObj(g.objtype).name} (not a geom or site); "
                    "use renderer='mujoco'"
                )
            if g.rgba[3] < 0.995:
                raise UnsupportedScene("transparent geoms are not drawn; use renderer='mujoco'")
            if int(g.objtype) == int(mujoco.mjtObj.mjOBJ_GEOM):
                bound = model.geom_rbound[g.objid]
            else:
                bound = float(np.linalg.norm(g.size))
            radius = bound * 1.01 + 1e-4 if bound > 0 else np.inf
            size = np.array(g.size, float)
            kind = int(g.type)
            G = mujoco.mjtGeom
            if kind == int(G.mjGEOM_MESH):
                mesh = g.dataid // 2  # mjvGeom.dataid: 2 x the mesh id (its original, not its hull)
                tri, nor, tuv = _mesh(model, mesh)
                if g.texid >= 0 and g.matid >= 0 and model.mesh_texcoordadr[mesh] < 0:
                    raise UnsupportedScene("a textured mesh without texture coordinates")
                add(g, tri, nor, tuv, np.zeros(3), radius)
            elif kind in (int(G.mjGEOM_SPHERE), int(G.mjGEOM_BOX)):
                tri, nor = sphere if kind == int(G.mjGEOM_SPHERE) else box
                if g.texid >= 0 and g.matid >= 0:
                    raise UnsupportedScene("textured spheres and boxes are not drawn")
                scaled = tri * size
                nor = nor / size  # inverse transpose of the scaling
                nor = nor / np.linalg.norm(nor, axis=-1, keepdims=True)
                add(g, scaled, nor, np.zeros(tri.shape[:2] + (2,)), np.zeros(3), radius)
            elif kind == int(G.mjGEOM_PLANE) and size[0] > 0 and size[1] > 0:
                self._plane(g, size, add)
            else:
                raise UnsupportedScene(
                    f"geoms of type {mujoco.mjtGeom(kind).name} are not drawn by the batched "
                    "renderer; use renderer='mujoco'"
                )
        return items, np.concatenate(verts), np.concatenate(index)

    @staticmethod
    def _plane(g: Any, size: np.ndarray, add: Any) -> None:
        """A finite plane as _FLOOR_BLOCKS x _FLOOR_BLOCKS quads along MuJoCo's grid lines, with
        the texture coordinates of MuJoCo's object-plane texgen, and the grid for the floor
        shader."""
        gx, gy = _plane_grid(size)
        scl = np.array(g.texrepeat, float)
        scl = scl / np.maximum(1e-15, size[:2])  # planes are drawn pre-scaled (in metres)
        if g.texuniform:
            scl = scl * size[:2]
        # the interior lines: evenly spaced from -size + pad; the first and last cells are the pads
        start = (gx[1], gy[1])
        step = (gx[2] - gx[1], gy[2] - gy[1])
        cells = (len(gx) - 3, len(gy) - 3)
        xs = np.linspace(-size[0], size[0], _FLOOR_BLOCKS + 1)
        ys = np.linspace(-size[1], size[1], _FLOOR_BLOCKS + 1)
        for i in range(_FLOOR_BLOCKS):
            for j in range(_FLOOR_BLOCKS):
                quad = np.array(
                    [
                        [(xs[i], ys[j], 0.0), (xs[i + 1], ys[j], 0.0)],
                        [(xs[i + 1], ys[j + 1], 0.0), (xs[i], ys[j + 1], 0.0)],
                    ]
                ).reshape(1, 4, 3)
                tri = _quads(quad)
                # MuJoCo 4.2's object-plane texgen for planes, in metres from the plane's
                # corner: s = scl0 (x + size0) / 2, t = -scl1 (y - size1) / 2
                tuv = np.stack(
                    [
                        0.5 * scl[0] * (tri[..., 0] + size[0]),
                        -0.5 * scl[1] * (tri[..., 1] - size[1]),
                    ],
                    -1,
                )
                nor = np.broadcast_to(np.array([0.0, 0.0, 1.0]), tri.shape)
                lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
                radius = np.linalg.norm(hi - lo) / 2 * 1.01 + 1e-4
                grid = (start, step, cells, (float(size[0]), float(size[1])))
                add(g, tri, nor, tuv, (lo + hi) / 2, radius, grid)

    def _lights(self, model: Any, mujoco: Any) -> dict[str, Any]:
        """The lights MuJoCo turns on (mjv_makeLights): the headlight, then the model's active
        lights. Sets `light_kinds` and `_model_lights`; returns the lights' uniforms."""
        amb, dif, spe, att, cut, exp = [], [], [], [], [], []
        self.light_kinds: list[str] = []
        self._model_lights: list[tuple[int, bool]] = []  # (light id, directional)
        hl = model.vis.headlight
        if hl.active:
            self.light_kinds.append("head")
            amb.append(hl.ambient)
            dif.append(hl.diffuse)
            spe.append(hl.specular)
            att.append((1.0, 0.0, 0.0))
            cut.append(-2.0)
            exp.append(0.0)
        for i in range(model.nlight):
            if not model.light_active[i]:
                continue
            directional = int(model.light_type[i]) == int(mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
            self.light_kinds.append("dir" if directional else "spot")
            self._model_lights.append((i, directional))
            amb.append(model.light_ambient[i])
            dif.append(model.light_diffuse[i])
            spe.append(model.light_specular[i])
            att.append((1.0, 0.0, 0.0) if directional else model.light_attenuation[i])
            # OpenGL refuses a cutoff outside [0, 90] (but 180) and an exponent outside
            # [0, 128], keeping its defaults (no cone, exponent 0): MuJoCo's frames then have
            # none, and neither do these
            cutoff, exponent = float(model.light_cutoff[i]), float(model.light_exponent[i])
            cone = not directional and 0.0 <= cutoff <= 90.0
            cut.append(math.cos(math.radians(cutoff)) if cone else -2.0)
            exp.append(exponent if not directional and 0.0 <= exponent <= 128.0 else 0.0)
        if len(self._model_lights) > 3:
            raise UnsupportedScene("more than 3 model lights; use renderer='mujoco'")
        nl = max(1, len(amb))
        pad = nl - len(amb)

        def vec4(rows: list) -> list[tuple[float, ...]]:
            return [(*map(float, r), 1.0) for r in rows] + [(0.0,) * 4] * pad

        return {
            "global_ambient": (0.0, 0.0, 0.0, 1.0) if amb else (0.3, 0.3, 0.3, 1.0),
            "light_ambient": vec4(amb),
            "light_diffuse": vec4(dif),
            "light_specular": vec4(spe),
            "light_atten": [tuple(map(float, a)) for a in att] + [(1.0, 0.0, 0.0)] * pad,
            "light_cutoff": [float(c) for c in cut] + [-2.0] * pad,
            "light_exponent": [float(e) for e in exp] + [0.0] * pad,
        }

    def _projection(self, model: Any) -> np.ndarray:
        """glFrustum as mjr_render sets it, depth reversed (1 at the near plane, 0 at the far
        one, compared with >=) as MuJoCo draws without clip control."""
        extent = model.stat.extent
        n = np.float32(model.vis.map.znear * extent)
        f = np.float32(model.vis.map.zfar * extent)
        top = np.float32(n * math.tan(model.cam_fovy[self.cam] * math.pi / 360.0))
        half = np.float32(0.5 * self.width / self.height * (2 * top))
        proj = np.array(
            [
                [n / half, 0, 0, 0],
                [0, n / top, 0, 0],
                [0, 0, (f + n) / (f - n), 2 * f * n / (f - n)],
                [0, 0, -1, 0],
            ],
            "f4",
        )
        return proj

    def pose(self, data: Any, slot: int) -> None:
        """Store env `slot`'s poses from `data` (after mj_kinematics or later)."""
        if not 0 <= slot < self.max_envs:
            raise ValueError(f"slot {slot}: this renderer holds {self.max_envs} envs (0 to n-1)")
        geoms, sites = self._geom_of, self._site_of
        g, s = geoms >= 0, sites >= 0
        self._xpos[slot, g] = data.geom_xpos[geoms[g]]
        self._xmat[slot, g] = data.geom_xmat[geoms[g]]
        if s.any():
            self._xpos[slot, s] = data.site_xpos[sites[s]]
            self._xmat[slot, s] = data.site_xmat[sites[s]]
        self._campos[slot] = data.cam_xpos[self.cam]
        self._cammat[slot] = data.cam_xmat[self.cam]
        if self.model.nlight:
            self._light_pos[slot] = data.light_xpos
            self._light_dir[slot] = data.light_xdir

    def render(self, slots: np.ndarray) -> np.ndarray:
        """The frames of the envs in `slots` (their poses stored): (len(slots), H, W, 3) uint8,
        rows top first, as mujoco.Renderer returns them."""
        slots = np.asarray(slots, int)
        n = len(slots)
        if n > self.max_envs:
            raise ValueError(f"{n} envs, more than the {self.max_envs} this renderer was made for")
        ctx = self.ctx
        # views (mjr_lookAt): rows s, u, -f; translation -s.eye, -u.eye, f.eye
        rot = self._cammat[slots].reshape(n, 3, 3)
        fwd = -rot[:, :, 2]
        s = np.cross(fwd, rot[:, :, 1])
        s /= np.linalg.norm(s, axis=1, keepdims=True)
        u = np.cross(s, fwd)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        eye = self._campos[slots]
        view = np.stack([s, u, -fwd], axis=1)  # (n, 3, 3)
        trans = -np.einsum("nij,nj->ni", view, eye)
        # culling: every item's bounding sphere against each env's frustum
        xpos, xmat = self._xpos[slots], self._xmat[slots].reshape(n, -1, 3, 3)
        centers = xpos + np.einsum("ngij,gj->ngi", xmat, self._center)
        normals = np.einsum("pk,nik->npi", self.culler.normals, rot)  # (n, 6, 3) world
        offsets = self.culler.offsets[None, :] - np.einsum("npi,ni->np", normals, eye)
        dist = np.einsum("ngi,npi->ngp", centers, normals) + offsets[:, None, :]
        visible = (dist <= self._radius[None, :, None]).all(axis=2)  # (n, items)
        item_idx, env_idx = np.nonzero(visible.T)  # sorted by item
        m = len(item_idx)
        inst = np.empty((m, self._stride), "f4")
        mv = inst[:, :12].reshape(m, 3, 4)
        vr = view[env_idx]
        mv[:, :, :3] = vr @ xmat[env_idx, item_idx]
        mv[:, :, 3] = np.einsum("mij,mj->mi", vr, xpos[env_idx, item_idx]) + trans[env_idx]
        inst[:, 12] = env_idx % self.cols
        inst[:, 13] = self.rows - 1 - env_idx // self.cols  # env 0 in the image's top row
        col = 14
        for i, directional in self._model_lights:
            d = np.einsum("nij,nj->ni", view, self._light_dir[slots, i])
            lp = np.empty((n, 4))
            if directional:
                lp[:, :3], lp[:, 3] = -d, 0.0
            else:
                lp[:, :3] = np.einsum("nij,nj->ni", view, self._light_pos[slots, i]) + trans
                lp[:, 3] = 1.0
            inst[:, col : col + 4] = lp[env_idx]
            inst[:, col + 4 : col + 7] = d[env_idx]
            col += 7
        order = np.argsort(self._rank[item_idx], kind="stable")  # the items' draw order
        inst, item_idx = inst[order], item_idx[order]
        starts = np.flatnonzero(np.diff(item_idx, prepend=-1))  # where each item's run begins
        ends = np.r_[starts[1:], m]
        with ctx:  # current (another GL context of this thread may be, e.g. MuJoCo's)
            return self._draw(n, inst, item_idx[starts], starts, ends)

    def _draw(
        self, n: int, inst: np.ndarray, items: np.ndarray, starts: np.ndarray, ends: np.ndarray
    ) -> np.ndarray:
        """Draw each item's run of instances `inst[start:end]`, in the items' draw order, then
        read the frames."""
        ctx = self.ctx
        self.fbo.use()
        ctx.enable(ctx.DEPTH_TEST | ctx.CULL_FACE)
        ctx.depth_func = ">="
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=0.0)
        for r in range(len(items)):
            j = int(items[r])
            it = self.items[j]
            self._inst[j].write(inst[starts[r] : ends[r]].tobytes())
            p = self.progs[it.kind]
            if it.plane is not None:
                for name, value in zip(
                    ("grid_start", "grid_step", "grid_cells", "plane_size"),
                    it.plane,
                    strict=True,
                ):
                    if name in p:
                        p[name].value = value
            rgba = tuple(map(float, it.rgba))
            e = it.emission
            for name, value in (
                ("mat_ambient", rgba),
                ("mat_specular", (it.specular, it.specular, it.specular, 1.0)),
                ("mat_emission", (e * rgba[0], e * rgba[1], e * rgba[2], 1.0)),
                ("mat_shininess", it.shininess * 128.0),
                ("textured", it.texid >= 0),
            ):
                if name in p:  # (a scene without lights reads no specular terms)
                    p[name].value = value
            textured = it.texid >= 0
            if textured:
                self._textures[it.texid].use(0)
            self._vaos[j].render(
                vertices=it.count, first=it.first, instances=int(ends[r] - starts[r])
            )
        used = -(-n // self.cols)  # tile rows holding these envs (from the top)
        h, w = self.height, self.width
        frame = self._frame[: used * h]
        viewport = (0, (self.rows - used) * h, self.cols * w, used * h)
        self.fbo.read_into(frame, viewport=viewport, components=3, alignment=1)
        img = frame.reshape(used, h, self.cols, w, 3)
        img = img[::-1].transpose(0, 2, 1, 3, 4)[:, :, ::-1]  # tiles top row first, rows flipped
        return img.reshape(-1, h, w, 3)[:n]

    def gl_info(self) -> dict[str, str]:
        """The context's OpenGL vendor, renderer and version."""
        info = self.ctx.info
        return {
            "vendor": str(info.get("GL_VENDOR", "")),
            "renderer": str(info.get("GL_RENDERER", "")),
            "version": str(info.get("GL_VERSION", "")),
        }

    def close(self) -> None:
        """Free the GL context (the one current before is current again)."""
        if self.ctx is None:
            return
        with self.ctx:
            for obj in (*self._vaos, *self._inst, self.vbo, self.ibo, self.fbo, *self.progs):
                obj.release()
            for tex in self._textures.values():
                tex.release()
        self.ctx.release()
        self.ctx = None
