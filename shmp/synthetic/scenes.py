"""The scenes of the synthetic dataset: the turntable of the real captures and three clutter scenes.

Turntable: one tool on the blue board, which turns through 360 degrees over
the views of the tool; the camera looks down from 40 to 60 degrees of
elevation, 0.6 to 1.0 m away, with small jitter in aim, distance, elevation
and roll. Clutter: several tools on the table, touching and occluding each
other, seen by a camera that moves along an arc. For the extended dataset
(thesis section 4.4.1) non-tool objects lie beside the tool on the board
(:func:`turntable_companions`) and among the tools of the clutter scenes
(``objects=True``); a close-range sensor brings the camera nearer
(``distance_scale``).

Every random draw comes from a generator seeded by ``(seed, names...)``
(:func:`~shmp.synthetic.seeding.rng_for`), never from the order of
rendering, so that frames can be rendered in any order and in parallel with
the same bytes.
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError
from shmp.io.frame import category_of
from shmp.synthetic._kernels import PATTERN_NOISE, PATTERN_STRIPES
from shmp.synthetic.mesh import rot_z
from shmp.synthetic.randomize import Randomization, jitter_colour, pattern_row, resolve_randomization
from shmp.synthetic.render import Placement, Scene, look_at
from shmp.synthetic.seeding import rng_for
from shmp.synthetic.support import SUPPORTS, Support, cloth_support, rest_on, turned
from shmp.synthetic.tools import ToolModel, build_tool, categories, is_object, object_names, tool_names

__all__ = ["turntable_scene", "clutter_tools", "clutter_scene", "N_CLUTTER_SCENES", "scene_name", "scene_index",
           "turntable_companions", "clutter_objects", "COMPANION_RATE", "session_cloth", "CLOTH_COLOURS"]

N_CLUTTER_SCENES = 3
BOARD_SIZE = (0.50, 0.38, 0.05)
#: Share of the tools that get a non-tool object beside them on the board in the extended dataset.
COMPANION_RATE = 0.5


def turntable_companions(tool: str, seed: int = 0) -> list[str]:
    """The non-tool objects lying beside ``tool`` on the board in the extended dataset.

    One object of :func:`~shmp.synthetic.catalog.object_names` for a share
    :data:`COMPANION_RATE` of the tools (drawn from ``(seed, tool)``), none
    for the others and for objects themselves.
    """
    if is_object(tool):
        return []
    rng = rng_for(seed, "companion", tool)
    if rng.random() >= COMPANION_RATE:
        return []
    names = object_names()
    return [names[int(rng.integers(len(names)))]]


def _companion_offset(model: ToolModel, yaw: float, centre, other: ToolModel, rng):
    """Where ``other`` lies beside ``model`` (board coordinates), or None when it finds no room on the board.

    ``model`` lies at ``centre`` turned by ``yaw`` on the board; ``other``'s
    disc (0.8 of its extent) must clear every vertex of ``model`` in plan by
    1 cm and lie on the board.
    """
    hw, hd = BOARD_SIZE[0] / 2, BOARD_SIZE[1] / 2
    V = model.mesh.V[:, :2] @ rot_z(yaw)[:2, :2].T + np.asarray(centre[:2])
    r = 0.8 * other.extent
    m = 0.6 * other.extent
    for _ in range(40):
        p = np.array([rng.uniform(-hw + m, hw - m), rng.uniform(-hd + m, hd - m)])
        if np.sqrt(((V - p) ** 2).sum(1).min()) > r + 0.01:
            return p
    return None


#: Fabric colours of the cloth and towel supports (linear albedo; jittered per session): navy as the
#: other lab's cloth, white, red, green, beige, grey and light blue towels.
CLOTH_COLOURS = ((0.06, 0.13, 0.42), (0.82, 0.82, 0.78), (0.55, 0.08, 0.08), (0.15, 0.35, 0.18),
                 (0.70, 0.60, 0.42), (0.35, 0.35, 0.37), (0.35, 0.50, 0.70))


def session_cloth(seed: int, *names) -> Support:
    """The cloth or towel of one session (:func:`~shmp.synthetic.support.cloth_support`), drawn from ``(seed, names)``.

    Its colour is one of :data:`CLOTH_COLOURS`, jittered; a third of the
    cloths are striped towels (stripes of a second colour, 8 to 25 cycles
    per metre), a third mottled (smooth noise of 5 to 12 %), the rest plain;
    the texture is the felt of the fabric material.
    """
    rng = rng_for(seed, "cloth", *names)
    albedo = jitter_colour(CLOTH_COLOURS[int(rng.integers(len(CLOTH_COLOURS)))], rng, 0.02, 0.15, 0.15)
    r = rng.random()
    d = (np.cos(rng.uniform(0, np.pi)), np.sin(rng.uniform(0, np.pi)), 0.0)
    if r < 1 / 3:
        c2 = jitter_colour(CLOTH_COLOURS[int(rng.integers(len(CLOTH_COLOURS)))], rng, 0.05, 0.2, 0.2)
        pattern = pattern_row(PATTERN_STRIPES, rng.uniform(8, 25), rng.uniform(0.4, 0.9), d, c2)
    elif r < 2 / 3:
        pattern = pattern_row(PATTERN_NOISE, rng.uniform(10, 40), rng.uniform(0.05, 0.12), d)
    else:
        pattern = None
    return cloth_support(rng, albedo, pattern)


def _check_support(support: str) -> None:
    if support not in SUPPORTS:
        raise ConfigError(f"unknown support {support!r}; choose one of {', '.join(SUPPORTS)}")


def scene_name(k: int) -> str:
    """``scene_01`` .. ``scene_03`` for the 0-based scene ``k``."""
    return f"scene_{k + 1:02d}"


def scene_index(name: str) -> int:
    """The 0-based scene of a clutter scene name: ``"scene_02" -> 1`` (inverse of :func:`scene_name`)."""
    return int(name.split("_")[1]) - 1


def _lights(rng):
    return (((0.35 + rng.normal(0, 0.1), -0.45 + rng.normal(0, 0.1), 1.6 + rng.normal(0, 0.1)),
             0.55 * rng.uniform(0.85, 1.15)),
            ((-0.8 + rng.normal(0, 0.15), 0.6 + rng.normal(0, 0.15), 1.9), 0.35 * rng.uniform(0.8, 1.2)))


def _palette(rng):
    g = rng.uniform(0.9, 1.1)
    return {"table": tuple(np.array([0.42, 0.42, 0.45]) * g),
            "board": tuple(np.array([0.06, 0.075, 0.27]) * rng.uniform(0.9, 1.1)),
            "wall": tuple(np.array([0.50, 0.48, 0.50]) * rng.uniform(0.9, 1.1))}


def _pose(rng, rz: Randomization):
    """Camera elevation (rad), distance (m), roll (rad) and in-plane aim offset (m, 2) of one randomised view."""
    el = np.deg2rad(rng.uniform(*rz.elevation))
    d = rz.distance[0] + (rz.distance[1] - rz.distance[0]) * rng.beta(*rz.distance_beta)
    roll = np.deg2rad(rng.normal(0, rz.roll))
    aim = rng.uniform(-1, 1, 2) * rz.aim
    return el, d, roll, aim


def turntable_scene(model: ToolModel, view: int, n_views: int, seed: int = 0, randomization=None,
                    companions=(), distance_scale: float = 1.0, support: str = "board") -> Scene:
    """The scene of view ``view`` (0-based) of ``n_views`` of a tool on the turntable.

    The session (camera distance and elevation, where the tool lies on the
    board, lights) depends on ``(seed, tool)``; the turntable angle and the
    jitter on ``(seed, tool, view)``. An active ``randomization``
    (:class:`~shmp.synthetic.randomize.Randomization`) draws the
    camera's elevation, distance and roll per view from its wider ranges and
    moves the aim point in the board plane (the tool lies off the image
    centre); the scene's appearance is drawn by
    :func:`~shmp.synthetic.randomize.randomize_scene`. ``companions``
    (ToolModels, the extended dataset's non-tool objects) lie beside the tool
    where they fit on the board, at a place and turn fixed per session;
    ``distance_scale`` multiplies the camera distance (0.6 for the
    close-range sensor). ``support="cloth"`` lays the tool (and its
    companions) on a folded cloth or towel of the session
    (:func:`session_cloth`) that turns with the turntable instead of the
    board: its folds are pressed flat under each object, and each object
    rests on the pressed cloth (:func:`~shmp.synthetic.support.rest_on`);
    the aim point follows the tool's height.
    """
    _check_support(support)
    s = rng_for(seed, "session", model.name)
    el0 = np.deg2rad(40 + 20 * s.beta(1.3, 3.0))
    d0 = 0.62 + 0.38 * s.beta(2.0, 7.0)
    yaw0 = s.uniform(0, 2 * np.pi)
    room = max(0.0, 0.16 - 0.5 * model.extent)
    off = s.uniform(-1, 1, 2) * min(room, 0.04)
    phase = np.deg2rad(s.normal(0, 6))  # view 0 sees the board square on, as frame 1 of the real captures
    lights = _lights(s)
    palette = _palette(s)
    exposure = 0.8 * s.uniform(0.9, 1.1)
    f = rng_for(seed, "view", model.name, view)
    spacing = 2 * np.pi / max(n_views, 1)
    phi = phase + spacing * view + f.normal(0, min(0.2 * spacing, np.deg2rad(3.0)))
    el = el0 + np.deg2rad(f.normal(0, 1.5))
    d = (d0 + f.normal(0, 0.01)) * distance_scale
    h = BOARD_SIZE[2]
    Rb = rot_z(phi)
    cloth = None
    if support == "cloth":
        cloth, h = rest_on(session_cloth(seed, model.name), model.mesh, rot_z(yaw0), off)
    centre = Rb @ np.array([off[0], off[1], 0.0]) + np.array([0.0, 0.0, h])
    target = centre + f.normal(0, 0.012, 3) + np.array([0.0, 0.0, 0.02])
    az = -np.pi / 2 + f.normal(0, 0.02)
    pos = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    roll = np.deg2rad(f.normal(0, 1.5))
    rz = resolve_randomization(randomization)
    if rz.active:
        el, d, roll, aim = _pose(rng_for(seed, "dr-pose", model.name, view), rz)
        d = d * distance_scale
        target = target + np.array([aim[0], aim[1], 0.0])
        pos = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    cam = look_at(pos, target, roll=roll)
    placed = [Placement(model, rot_z(phi + yaw0), centre)]
    for other in companions:
        c = rng_for(seed, "companion-place", model.name, other.name)
        p = _companion_offset(model, yaw0, off, other, c)
        if p is not None:
            turn = c.uniform(0, 2 * np.pi)
            hp = h
            if cloth is not None:
                cloth, hp = rest_on(cloth, other.mesh, rot_z(turn), p)
            at = Rb @ np.array([p[0], p[1], 0.0]) + np.array([0.0, 0.0, hp])
            placed.append(Placement(other, rot_z(phi + turn), at))
    if cloth is not None:
        return Scene(placed, cam, board_pose=None, board_size=BOARD_SIZE, lights=lights, palette=palette,
                     exposure=exposure, support=turned(cloth, phi))
    return Scene(placed, cam, board_pose=(Rb, np.zeros(3)), board_size=BOARD_SIZE, lights=lights,
                 palette=palette, exposure=exposure)


def clutter_tools(k: int, seed: int = 0) -> list[str]:
    """The tool names on clutter scene ``k`` (5 to 7 tools of distinct categories)."""
    rng = rng_for(seed, "clutter", k)
    cats = categories()
    n = int(rng.integers(5, 8))
    chosen = rng.choice(len(cats), n, replace=False)
    names = tool_names()
    out = []
    for c in sorted(chosen):
        pool = [t for t in names if category_of(t) == cats[c]]
        out.append(pool[int(rng.integers(len(pool)))])
    return out


def clutter_objects(k: int, seed: int = 0) -> list[str]:
    """The non-tool objects among the tools of clutter scene ``k`` in the extended dataset (2 or 3)."""
    rng = rng_for(seed, "clutter-objects", k)
    names = object_names()
    return [names[i] for i in sorted(rng.choice(len(names), int(rng.integers(2, 4)), replace=False))]


def _place(rng, model, placed):
    for _ in range(60):
        p = rng.uniform(-0.17, 0.17, 2)
        ok = all(np.hypot(*(p - q)) > 0.55 * (model.extent + e) for q, e in ((q, e) for q, e, _, _ in placed))
        if ok:
            break
    placed.append((p, model.extent, rng.uniform(0, 2 * np.pi), model))


def _clutter_layout(k: int, seed: int, objects: bool = False, part_ranges=None):
    rng = rng_for(seed, "clutter-layout", k)
    placed = []
    for name in clutter_tools(k, seed):
        _place(rng, build_tool(name, seed, part_ranges), placed)
    if objects:  # after the tools, from their own generator: the tools stay where they were
        orng = rng_for(seed, "clutter-object-layout", k)
        for name in clutter_objects(k, seed):
            _place(orng, build_tool(name, seed), placed)
    return placed


def clutter_scene(k: int, frame_index: int, n_frames: int, seed: int = 0, randomization=None,
                  objects: bool = False, distance_scale: float = 1.0, part_ranges=None,
                  support: str = "board") -> Scene:
    """Frame ``frame_index`` of ``n_frames`` of clutter scene ``k`` (0-based).

    The tools stay put on the table; the camera moves along an arc of about
    80 degrees of azimuth while its elevation and distance swing. An active
    ``randomization`` adds its roll spread and an in-plane aim offset.
    ``objects``: the extended dataset's non-tool objects
    (:func:`clutter_objects`) lie among the tools; ``distance_scale``
    multiplies the camera distance; ``part_ranges`` (a
    :class:`~shmp.synthetic.ranges.PartRanges` or None) sizes the tools
    (:func:`~shmp.synthetic.tools.build_tool`). ``support="cloth"``: the
    tools lie on a folded cloth or towel of the scene (:func:`session_cloth`)
    instead of the bare table, each resting on it with the folds under it
    pressed flat; the default ``"board"`` keeps the bare table (the clutter
    scenes have no board).
    """
    _check_support(support)
    placed = _clutter_layout(k, seed, objects, part_ranges)
    s = rng_for(seed, "clutter-session", k)
    lights = _lights(s)
    palette = _palette(s)
    t = frame_index / max(n_frames - 1, 1)
    f = rng_for(seed, "clutter-view", k, frame_index)
    az = -np.pi / 2 + np.deg2rad(-40 + 80 * t + f.normal(0, 1.0))
    el = np.deg2rad(50 + 9 * np.sin(2 * np.pi * t + s.uniform(0, 6.3)) + f.normal(0, 1.0))
    d = (0.8 + 0.12 * np.cos(2 * np.pi * t) + f.normal(0, 0.01)) * distance_scale
    target = np.array([0.0, 0.0, 0.03]) + f.normal(0, 0.01, 3)
    pos = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    roll = np.deg2rad(f.normal(0, 1.5))
    rz = resolve_randomization(randomization)
    if rz.active:
        _, _, roll, aim = _pose(rng_for(seed, "dr-clutter-pose", k, frame_index), rz)
        target = target + np.array([aim[0], aim[1], 0.0])
        pos = pos + np.array([aim[0], aim[1], 0.0])
    if support == "cloth":  # aimed at the cloth's top (a plateau when it lies over a box)
        cloth = session_cloth(seed, scene_name(k))
        lift = np.array([0.0, 0.0, float(cloth.base[len(cloth.x) // 2, len(cloth.y) // 2])])
        pos, target = pos + lift, target + lift
    cam = look_at(pos, target, roll=roll)
    if support == "cloth":
        tools = []
        for p, _, yaw, m in placed:
            cloth, z = rest_on(cloth, m.mesh, rot_z(yaw), p)
            tools.append(Placement(m, rot_z(yaw), np.array([p[0], p[1], z])))
        return Scene(tools, cam, board_pose=None, lights=lights, palette=palette, exposure=0.8, support=cloth)
    tools = [Placement(m, rot_z(yaw), np.array([p[0], p[1], 0.0])) for p, _, yaw, m in placed]
    return Scene(tools, cam, board_pose=None, lights=lights, palette=palette, exposure=0.8)
