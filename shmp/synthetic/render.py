"""Render a scene of tools into a registered RGB-D frame with labels and ranks.

Pure numpy/numba (no OpenGL): the scene's triangle meshes are z-buffered by
:func:`shmp.synthetic._kernels.rasterize` into camera depth, normals,
object-local texture coordinates and part ids; colour is shaded per pixel
(an ambient term plus two lights, Blinn-Phong specular, per-material texture),
depth goes through the sensor model of :mod:`~shmp.synthetic.sensor`
(Primesense or time of flight, failing by material), labels and ranks are
looked up from the parts' roles and material ids from their materials.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import N_AFFORDANCES, NO_MATERIAL
from shmp.io.frame import Frame, FrameId, Intrinsics
from shmp.synthetic._kernels import rasterize, shade
from shmp.synthetic.catalog import MATERIALS, TEXTURES, ToolModel, role_label_ranks
from shmp.synthetic.mesh import Mesh, box, concat, grid, tube
from shmp.synthetic.sensor import GAMMA_LUT, SensorModel, colour_sensor, sensor_depth
from shmp.synthetic.support import Support

__all__ = ["Camera", "Placement", "Scene", "look_at", "render_scene", "rasterize_scene", "scene_triangles", "ZNEAR",
           "VIGNETTE", "PATTERN_WIDTH", "SCENE_PARTS", "depth_camera", "merge_thin_parts"]

#: Triangles with a vertex closer than this (m) are dropped; the background
#: is tessellated so that such triangles are never in view.
ZNEAR = 0.05
#: Vignetting: brightness falls by this factor times the squared ray slope.
VIGNETTE = 0.7


@dataclass
class Camera:
    """A camera pose: ``p_cam = R @ (p_world - position)`` (x right, y down, z forward)."""

    position: np.ndarray
    R: np.ndarray


def look_at(position, target, roll: float = 0.0) -> Camera:
    """Camera at ``position`` looking at ``target`` with world z up, rolled by ``roll`` rad."""
    position = np.asarray(position, np.float64)
    f = np.asarray(target, np.float64) - position
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ConfigError("camera looks straight down: choose an elevation below 90 degrees")
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    return Camera(position, np.stack([x, y, f]))


@dataclass
class Placement:
    """A tool at a rigid pose in the world: ``x_world = R @ x_tool + t``."""

    model: ToolModel
    R: np.ndarray
    t: np.ndarray


@dataclass
class Scene:
    """Everything one frame shows.

    The table top is the plane z = 0 centred on the origin; the board (if
    any) is a box of ``board_size = (width, depth, height)`` at ``board_pose``.
    ``lights`` holds ``(position, intensity)`` or ``(position, intensity,
    (r, g, b))`` per light (world positions; colour 1 = white); ``ambient`` is
    one level or one per channel; ``tint`` the camera's white-balance gains
    and ``exposure`` its gain. ``palette`` and ``patterns`` override the
    albedo and give a procedural overlay (a ``Part.pattern`` tuple) of the
    background parts by name (:data:`SCENE_PARTS`); ``vignette`` is the
    brightness fall-off towards the corners. ``support`` is a cloth or towel
    (:class:`~shmp.synthetic.support.Support`) the tools lie on, rendered
    after the tools' parts as one more part (material ``fabric``, affordance
    0); None (every default scene): none.
    """

    tools: list[Placement]
    camera: Camera
    board_pose: tuple | None = None
    board_size: tuple = (0.50, 0.38, 0.05)
    table_radius: float = 0.45
    wall_distance: float = 0.8
    lights: tuple = (((0.35, -0.45, 1.6), 0.55), ((-0.8, 0.6, 1.9), 0.35))
    ambient: float | tuple = 0.38
    tint: tuple = (0.97, 1.0, 1.06)
    exposure: float = 0.8
    palette: dict = field(default_factory=dict)
    patterns: dict = field(default_factory=dict)
    vignette: float = VIGNETTE
    support: Support | None = None


# --- background ---------------------------------------------------------------

#: The background parts, first in the part table (global part ids 0 .. 5); their
#: material label is 0 (``none``), as the board's markers painted on it.
SCENE_PARTS = ("table", "rim", "wall", "floor", "board_side", "board")
_SCENE_ALBEDO = {
    "table": (0.50, 0.50, 0.52), "rim": (0.55, 0.32, 0.13), "wall": (0.58, 0.56, 0.57),
    "floor": (0.10, 0.10, 0.11), "board_side": (0.32, 0.50, 0.80), "board": (0.06, 0.075, 0.27),
}
_SCENE_MAT = {"table": "matte", "rim": "wood", "wall": "matte", "floor": "matte", "board_side": "plastic",
              "board": "felt"}
_SCENE_TEX = {"table": "table", "rim": "wood", "wall": "wall", "floor": "plain", "board_side": "plain",
              "board": "board"}


@lru_cache(maxsize=8)
def _background(table_radius: float, wall_distance: float) -> Mesh:
    meshes = []
    # table disk, polar grid fine enough for the near-plane rule
    rim_w = 0.03
    r = np.linspace(0, table_radius - rim_w, 12)
    th = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    P = np.stack([r[:, None] * np.cos(th), r[:, None] * np.sin(th), np.zeros((12, 64))], -1)
    m = grid(P, 0, wrap_v=True)
    m.N[:] = (0, 0, 1)
    meshes.append(m)
    rc = table_radius - rim_w / 2
    path = np.stack([rc * np.cos(th), rc * np.sin(th), np.full(64, 0.004)], 1)
    meshes.append(_with_part(tube(path, rim_w / 2, 0.008, 8, closed=True, squareness=3.0), 1))
    # wall: a half cylinder behind the table (+y side), from the floor up
    a = np.linspace(-0.7, np.pi + 0.7, 48)
    zz = np.linspace(-0.75, 1.4, 8)
    P = np.stack([wall_distance * np.cos(a)[None].repeat(8, 0), wall_distance * np.sin(a)[None].repeat(8, 0),
                  zz[:, None].repeat(48, 1)], -1)
    meshes.append(_with_part(grid(P), 2))
    # floor: a ring around the table (under the table it is never seen from above it)
    r = np.linspace(table_radius - 0.05, 2.5, 6)
    th = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    P = np.stack([r[:, None] * np.cos(th), r[:, None] * np.sin(th), np.full((6, 48), -0.75)], -1)
    m = grid(P, 3, wrap_v=True)
    m.N[:] = (0, 0, 1)
    meshes.append(m)
    return concat(meshes)


@lru_cache(maxsize=8)
def _board(size: tuple) -> Mesh:
    w, d, h = size
    sides = _with_part(box((w, d, h), (0, 0, h / 2)), 4)
    vertical = np.abs(sides.N[sides.F[:, 0], 2]) < 0.5  # the top is the textured grid below; no bottom
    sides = Mesh(sides.V, sides.N, sides.F[vertical], sides.P[vertical])
    x = np.linspace(-w / 2, w / 2, 5)
    y = np.linspace(-d / 2, d / 2, 5)
    X, Y = np.meshgrid(x, y, indexing="ij")
    top = grid(np.stack([X, Y, np.full_like(X, h + 2e-4)], -1), 5)
    top.N[:] = (0, 0, 1)
    return concat([sides, top])


def _with_part(m: Mesh, p: int) -> Mesh:
    m.P[:] = p
    return m


# --- the part table -----------------------------------------------------------

#: Width of a ``Part.pattern`` row: ``(kind, freq, contrast, dx, dy, dz, r2, g2, b2)``.
PATTERN_WIDTH = 9


def _part_table(scene: Scene):
    """Per-part arrays: albedo, specular, shininess, texture, pattern, material id, label, ranks, object."""
    rows = []
    for name in SCENE_PARTS:
        alb = scene.palette.get(name, _SCENE_ALBEDO[name])
        rows.append((alb, _SCENE_MAT[name], _SCENE_TEX[name], scene.patterns.get(name), "none", -1, NO_MATERIAL))
    for k, pl in enumerate(scene.tools):
        for part in pl.model.parts:
            tex = part.texture or MATERIALS[part.material].texture
            rows.append((part.albedo, part.material, tex, part.pattern, part.role, k, part.material_id))
    if scene.support is not None:  # last, so that the parts before it keep their ids (and texture phases)
        sup = scene.support
        rows.append((sup.albedo, "fabric", "felt", sup.pattern, "none", -1, MATERIALS["fabric"].id))
    n = len(rows)
    albedo = np.zeros((n, 3), np.float32)
    ks = np.zeros(n, np.float32)
    shin = np.zeros(n, np.float32)
    tex = np.zeros(n, np.int32)
    pattern = np.zeros((n, PATTERN_WIDTH), np.float32)
    mat_id = np.zeros(n, np.uint8)
    label = np.zeros(n, np.uint8)
    ranks = np.zeros((n, N_AFFORDANCES), np.uint8)
    obj = np.zeros(n, np.int32)
    for i, (alb, mat, tx, pat, role, k, mid) in enumerate(rows):
        albedo[i] = alb
        ks[i], shin[i], mat_id[i] = MATERIALS[mat].specular, MATERIALS[mat].shininess, mid
        tex[i] = TEXTURES[tx]
        if pat is not None:
            pattern[i] = pat
        label[i], ranks[i] = role_label_ranks(role)
        obj[i] = k
    return albedo, ks, shin, tex, pattern, mat_id, label, ranks, obj


def _light_arrays(scene: Scene):
    """Directions (camera frame, towards the light), intensities, colours (k, 3) and ambient (3,) of a scene."""
    R, C = scene.camera.R, scene.camera.position
    # lights are far compared with the tool: directional, towards the light from the camera's target
    centre = C + 0.7 * R[2]
    lights = np.array([R @ (np.asarray(li[0], np.float64) - centre) for li in scene.lights], np.float64)
    lights /= np.linalg.norm(lights, axis=1, keepdims=True)
    inten = np.array([li[1] for li in scene.lights], np.float64)
    colour = np.array([li[2] if len(li) > 2 else (1.0, 1.0, 1.0) for li in scene.lights], np.float64)
    ambient = np.broadcast_to(np.asarray(scene.ambient, np.float64), (3,)).copy()
    return lights, inten, colour, ambient


# --- rendering ------------------------------------------------------------------

def _gather(scene: Scene):
    """World-space vertices, normals, texture coords, faces and global part ids."""
    Vs, Ns, Ts, Fs, Ps = [], [], [], [], []
    off = 0
    poff = 0

    def put(m: Mesh, R, t, p0):
        nonlocal off
        Vs.append(m.V @ R.T + t)
        Ns.append(m.N @ R.T)
        Ts.append(m.V)
        Fs.append(m.F + off)
        Ps.append(m.P + p0)
        off += m.V.shape[0]

    I = np.eye(3)
    # front to back (tools, board, room) so that fewer pixels are written twice
    poff = len(SCENE_PARTS)
    for pl in scene.tools:
        put(pl.model.mesh, np.asarray(pl.R), np.asarray(pl.t), poff)
        poff += len(pl.model.parts)
    if scene.support is not None:
        put(scene.support.mesh, np.asarray(scene.support.R), np.asarray(scene.support.t), poff)
    if scene.board_pose is not None:
        R, t = scene.board_pose
        put(_board(tuple(scene.board_size)), np.asarray(R), np.asarray(t), 0)
    put(_background(float(scene.table_radius), float(scene.wall_distance)), I, np.zeros(3), 0)
    return (np.concatenate(Vs), np.concatenate(Ns), np.concatenate(Ts), np.concatenate(Fs).astype(np.int32),
            np.concatenate(Ps).astype(np.int32))


def scene_triangles(scene: Scene):
    """The scene's triangles in camera coordinates, as the rasteriser takes them.

    Returns
    -------
    V : ndarray of float64, shape (n, 3)
        Vertices in the camera frame (m), C-contiguous.
    A : ndarray of float32, shape (n, 6)
        Per-vertex attributes: camera-frame normal and object-local coordinates.
    F : ndarray of int32, shape (m, 3)
        Vertex indices of each triangle, tools first, then board and room.
    P : ndarray of int32, shape (m,)
        Global part id of each triangle (an index into the part table).
    """
    Vw, Nw, T, F, P = _gather(scene)
    R, C = scene.camera.R, scene.camera.position
    Vc = (Vw - C) @ R.T
    A = np.concatenate([Nw @ R.T, T], 1).astype(np.float32)
    return np.ascontiguousarray(Vc), A, F, P


def rasterize_scene(scene: Scene, intrinsics: Intrinsics, size):
    """Z-buffer the scene: camera z (inf = nothing), normals and texture coords (H, W, 6), part ids."""
    W, H = size
    V, A, F, P = scene_triangles(scene)
    zbuf = np.full((H, W), np.inf, np.float32)
    abuf = np.zeros((H, W, 6), np.float32)
    pbuf = np.full((H, W), -1, np.int32)
    rasterize(V, A, F, P, intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, ZNEAR, zbuf, abuf, pbuf)
    return zbuf, abuf, pbuf


def render_scene(scene: Scene, intrinsics: Intrinsics, size, rng, sensor: SensorModel = SensorModel(),
                 frame_id: FrameId | None = None) -> Frame:
    """Render one frame of a scene.

    Parameters
    ----------
    scene : Scene
    intrinsics : Intrinsics
        0-based principal point, for an image of ``size``.
    size : (width, height)
    rng : numpy Generator
        Drives the sensor noise and texture noise (the scene itself is fixed).
    sensor : SensorModel
    frame_id : FrameId or None

    Returns
    -------
    Frame
        RGB (shaded, noisy, blurred; JPEG is applied by ``write_frame``),
        depth in metres with NaN where the sensor model lost it, labels (the
        rank-1 affordance of each tool pixel, 0 elsewhere) and ranks (9 for
        affordances that do not apply, 0 on background and unlabelled parts)
        and materials (each part's material id,
        :data:`shmp.core.labels.MATERIAL_NAMES`; 0 on the table, wall,
        floor, board and wherever nothing was hit; ``fabric`` on a cloth
        support).

    Notes
    -----
    Labels, ranks and materials always belong to the colour image. With
    ``sensor.unregistered`` the depth is rendered from a second camera
    (:func:`depth_camera` at ``sensor.depth_offset``, focal lengths times
    ``sensor.depth_fx_scale``) and written unregistered, as an uncalibrated
    Kinect pair gives it; with ``sensor.thin_parts`` thin object surfaces take
    the depth of what lies behind them (:func:`merge_thin_parts`). Both
    draw nothing from ``rng``.
    """
    W, H = int(size[0]), int(size[1])
    if W < 8 or H < 8:
        raise ConfigError(f"image size must be at least 8x8, got {W}x{H}")
    zbuf, abuf, pbuf = rasterize_scene(scene, intrinsics, (W, H))
    table = _part_table(scene)
    albedo_t, ks_t, shin_t, tex_t, pattern_t, mat_t, label_t, ranks_t, obj_t = table
    hit = pbuf >= 0
    part = np.where(hit, pbuf, 0)
    noise = (rng.random((H, W), dtype=np.float32) - np.float32(0.5)) * np.float32(3.46)
    cnoise = (rng.random((H, W), dtype=np.float32) - np.float32(0.5)) * np.float32(3.464 * sensor.colour_noise)
    rgb, ndv, spec, lum = _shade(scene, intrinsics, zbuf, abuf, pbuf, table, noise, cnoise)
    rgb = colour_sensor(rgb, rng, sensor, intrinsics.fx)
    materials = np.take(mat_t, part)
    if sensor.unregistered:  # the depth as a second camera sees the scene
        dscene = replace(scene, camera=depth_camera(scene.camera, sensor.depth_offset))
        dintr = Intrinsics(intrinsics.fx * sensor.depth_fx_scale, intrinsics.fy * sensor.depth_fx_scale,
                           intrinsics.cx, intrinsics.cy)
        zeros = np.zeros((H, W), np.float32)
        zbuf, abuf, pbuf = rasterize_scene(dscene, dintr, (W, H))
        _, ndv, spec, lum = _shade(dscene, dintr, zbuf, abuf, pbuf, table, zeros, zeros)
        dpart = np.where(pbuf >= 0, pbuf, 0)
    else:
        dscene, dintr, dpart = scene, intrinsics, part
    if sensor.thin_parts > 0:
        zbuf = merge_thin_parts(dscene, dintr, (W, H), zbuf, obj_t[dpart] >= 0, sensor.thin_parts)
    # depth through the sensor model, driven by the material map; the dark-surface term applies to tools only
    ir_lum = np.where(obj_t[dpart] < 0, np.float32(1.0), lum)
    dmaterials = materials if dpart is part else np.take(mat_t, dpart)
    depth = sensor_depth(zbuf, ndv, ir_lum, spec, dmaterials, intrinsics.fx, rng, sensor)
    # part 0 (the table) has label 0, ranks 0 and material 0, like pixels that hit nothing
    labels = np.take(label_t, part)
    ranks = np.take(ranks_t, part, axis=0)
    return Frame(rgb, depth, intrinsics, labels, ranks, frame_id, materials)


def _shade(scene: Scene, intrinsics: Intrinsics, zbuf, abuf, pbuf, table, noise, cnoise):
    """Shade a rasterised view: 8-bit RGB and the |cos|, specular and albedo luminance maps the depth sensor needs."""
    H, W = zbuf.shape
    albedo_t, ks_t, shin_t, tex_t, pattern_t = table[:5]
    lights, inten, lcolour, ambient = _light_arrays(scene)
    phase = (np.arange(len(albedo_t)) % 7).astype(np.float64) * 1.7
    rgb = np.empty((H, W, 3), np.uint8)
    ndv = np.empty((H, W), np.float32)
    spec = np.empty((H, W), np.float32)
    lum = np.empty((H, W), np.float32)
    tint = np.asarray(scene.tint, np.float64) * scene.exposure
    bw, bd = scene.board_size[0] / 2, scene.board_size[1] / 2
    shade(zbuf, abuf, pbuf, albedo_t, ks_t, shin_t, tex_t, pattern_t, phase, lights, inten, lcolour, ambient, tint,
          intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, float(scene.vignette), noise, bw, bd, GAMMA_LUT,
          cnoise, rgb, ndv, spec, lum)
    return rgb, ndv, spec, lum


def depth_camera(camera: Camera, offset) -> Camera:
    """The camera at ``offset`` (m, in ``camera``'s own frame: x right, y down, z forward) with its orientation."""
    return Camera(np.asarray(camera.position, np.float64) + np.asarray(camera.R).T @ np.asarray(offset, np.float64),
                  np.asarray(camera.R))


def merge_thin_parts(scene: Scene, intrinsics: Intrinsics, size, zbuf, on_object, thin: float):
    """Give the depth of what lies behind to object surfaces less than ``thin`` m in front of it.

    The scene is rasterised a second time without its tools and objects (the
    support, board and room only); where a pixel of an object
    (``on_object``) lies less than ``thin`` in front of that background
    along the camera's axis, it takes the background's depth: a thin
    blade lying on a cloth is missing from the depth, merged into the
    support, as some sensors show it.

    Parameters
    ----------
    scene : Scene
    intrinsics : Intrinsics
    size : (width, height)
    zbuf : float32 (H, W)
        The scene's z-buffer (inf = nothing).
    on_object : bool (H, W)
        Pixels whose nearest surface belongs to a tool or object.
    thin : float

    Returns
    -------
    float32 (H, W)
    """
    zbg, _, _ = rasterize_scene(replace(scene, tools=[]), intrinsics, size)
    merge = on_object & np.isfinite(zbg) & (zbg - zbuf < np.float32(thin))
    return np.where(merge, zbg, zbuf).astype(np.float32)
