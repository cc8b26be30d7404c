"""Domain randomisation of the synthetic generator: appearance, lighting, camera pose and sensor per frame.

A model trained on synthetic images transfers to real ones when the
synthetic images vary more than the real ones do, so that the real images
look like one more variation (Tobin et al. 2017; Tremblay et al. 2018;
AffNet-DR, Christensen et al. 2022). :class:`Randomization` says how widely
each frame is drawn; :data:`RANDOMIZATION_LEVELS` holds the named levels
(``none``: fixed scenes, no randomisation; ``default``; ``strong``), whose
ranges were matched against the real UMD frames (``docs/synthetic_calibration.md``).

:func:`randomize_scene` redraws a scene's colours, procedural patterns,
background, lights, white balance and exposure; :func:`randomize_sensor`
draws a frame's sensor (colour noise, blur, JPEG quality, depth noise, holes,
registration error); the camera pose is drawn by the scenes
(:func:`shmp.synthetic.scenes.turntable_scene`). Every draw comes from a
generator seeded by the frame (:func:`~shmp.synthetic.seeding.rng_for`),
so the same seed still gives the same bytes.
"""

from __future__ import annotations

import colorsys
import dataclasses
from dataclasses import dataclass

import numpy as np

from shmp.core.errors import ConfigError
from shmp.synthetic._kernels import PATTERN_GRAIN, PATTERN_NOISE, PATTERN_STRIPES
from shmp.synthetic.catalog import Part, ToolModel
from shmp.synthetic.render import Placement, Scene
from shmp.synthetic.sensor import SensorModel

__all__ = ["Randomization", "RANDOMIZATION_LEVELS", "resolve_randomization", "randomize_scene", "randomize_sensor",
           "recolour_tool", "kelvin_rgb", "pattern_row", "jitter_colour", "random_colour", "BASE_ILLUMINATION"]


@dataclass(frozen=True)
class Randomization:
    """How widely the generator draws each frame (domain randomisation).

    Ranges ``(lo, hi)`` are drawn uniformly unless said otherwise; spreads
    of colour gains are standard deviations of their logarithm.

    Attributes
    ----------
    name : str
        The level's name (written to the manifest).
    active : bool
        False: no randomisation at all (fixed scenes and sensor).
    hue, saturation, value : float
        Spread of a tool's colour: hue shift (fraction of the hue circle) and
        log gains of saturation and value, drawn once per tool and frame.
    saturation_shift, value_shift : float
        Mean of those log gains (the real tools are duller and darker than
        the catalogue's palettes).
    part_jitter : float
        Each part's own extra shift, as a fraction of the tool's spreads.
    random_colour : float
        Probability that a part gets a uniformly random colour.
    single_colour : float
        Probability that the whole tool is one random colour (no colour edge
        between its parts).
    pattern : float
        Probability that a part gets a procedural pattern (wood grain, smooth
        noise or stripes of a random second colour).
    board_colour : (r, g, b)
        Centre of the board's albedo (the real board is a dark purplish blue).
    board_hue, board_saturation, board_value : float
        Spread of the board colour around that centre.
    room_value, room_hue : float
        Spread of the table, rim and wall colours (log value gain, hue shift).
    background_random : float
        Probability that the board, and separately the table and the wall,
        get a uniformly random colour.
    background_pattern : float
        Probability that the board, the table and the wall each get a pattern.
    n_lights : (min, max)
        Number of directional lights (inclusive).
    light_elevation : (lo, hi)
        Elevation of each light above the table, degrees; azimuth uniform.
    key_intensity, fill_intensity : (lo, hi)
        Strength of the first light and of the others.
    kelvin : (lo, hi)
        Colour temperature of the lights, K.
    ambient : (lo, hi)
        Ambient level; its colour is drawn from ``ambient_kelvin``.
    ambient_kelvin : (lo, hi)
        Colour temperature of the ambient (sky-like) light, K.
    exposure : (lo, hi)
        Exposure gain on top of an auto exposure that keeps the mean
        illumination of the board at that of the version-1 scene (log-uniform).
    white_balance : float
        Spread of the per-channel white-balance gains.
    awb : (lo, hi)
        Fraction of the light's colour cast that the camera's automatic white
        balance removes.
    vignette : (lo, hi)
        Brightness fall-off towards the corners.
    colour_noise, chroma_noise : (lo, hi)
        Luminance noise and per-channel noise, 8-bit levels.
    blur : (lo, hi)
        Gaussian optical blur, px.
    defocus_rate, defocus : float, (lo, hi)
        Probability of a defocus (disk) blur and its radius, px.
    motion_rate, motion_length : float, (lo, hi)
        Probability of a motion (line) blur and its length, px.
    jpeg : (lo, hi)
        JPEG quality, integers inclusive.
    distance : (lo, hi)
        Camera distance to the aim point, m; drawn as ``lo + (hi - lo) B``
        with ``B ~ Beta(distance_beta)``.
    distance_beta : (a, b)
    elevation : (lo, hi)
        Camera elevation, degrees.
    roll : float
        Std of the camera roll, degrees.
    aim : float
        Half-width (m) of the in-plane offset of the aim point: the tool lies
        off the image centre.
    disparity_noise : (lo, hi)
        Gain on the sensor's disparity noise (axial noise grows with z^2).
    hole_free : float
        Probability that a frame's depth is hole-filled (gain 0 on every
        rate of missing depth below, as most real UMD frames are).
    holes : (lo, hi)
        Otherwise, the gain on the rates of missing depth on dark, specular
        and grazing surfaces, materials, projector shadows and dropouts.
    edge_holes : (lo, hi)
        Probability of missing depth at depth discontinuities.
    edge_fattening : (min, max)
        Foreground fattening at discontinuities, px (integers inclusive).
    edge_warp : (lo, hi)
        Amplitude of the smooth wander of the depth edges, px.
    registration : (du, dv, jitter)
        Registration error of depth against colour: ``(du, dv)`` plus a
        uniform draw in ``[-jitter, jitter]`` per axis, px, limited to
        ``registration_max`` px and rounded to whole pixels (of the image).
    registration_max : float
    """

    name: str = "default"
    active: bool = True
    # tool colours and textures
    hue: float = 0.06
    saturation: float = 0.35
    value: float = 0.35
    saturation_shift: float = -0.6
    value_shift: float = -0.6
    part_jitter: float = 0.4
    random_colour: float = 0.1
    single_colour: float = 0.1
    pattern: float = 0.2
    # background
    board_colour: tuple = (0.048, 0.072, 0.2)
    board_hue: float = 0.02
    board_saturation: float = 0.15
    board_value: float = 0.2
    room_value: float = 0.2
    room_hue: float = 0.03
    background_random: float = 0.04
    background_pattern: float = 0.15
    # lights
    n_lights: tuple = (1, 3)
    light_elevation: tuple = (35.0, 85.0)
    key_intensity: tuple = (0.35, 0.75)
    fill_intensity: tuple = (0.1, 0.4)
    kelvin: tuple = (3200.0, 7000.0)
    ambient: tuple = (0.25, 0.5)
    ambient_kelvin: tuple = (5500.0, 9000.0)
    # colour camera
    exposure: tuple = (0.75, 1.1)
    white_balance: float = 0.05
    awb: tuple = (0.6, 1.0)
    vignette: tuple = (0.3, 1.0)
    colour_noise: tuple = (0.8, 2.0)
    chroma_noise: tuple = (0.0, 0.8)
    blur: tuple = (0.2, 0.8)
    defocus_rate: float = 0.1
    defocus: tuple = (1.0, 2.0)
    motion_rate: float = 0.1
    motion_length: tuple = (2.0, 5.0)
    jpeg: tuple = (85, 98)
    # camera pose
    distance: tuple = (0.58, 1.0)
    distance_beta: tuple = (1.5, 3.0)
    elevation: tuple = (36.0, 64.0)
    roll: float = 3.0
    aim: float = 0.05
    # depth sensor
    disparity_noise: tuple = (0.7, 1.2)
    hole_free: float = 0.4
    holes: tuple = (0.0, 1.0)
    edge_holes: tuple = (0.0, 0.15)
    edge_fattening: tuple = (0, 2)
    edge_warp: tuple = (0.0, 1.5)
    registration: tuple = (0.0, 1.5, 1.0)
    registration_max: float = 2.5


#: The named levels: ``none`` (no randomisation), ``default`` and ``strong``.
RANDOMIZATION_LEVELS: dict[str, Randomization] = {
    "none": Randomization(name="none", active=False),
    "default": Randomization(),
    "strong": Randomization(
        name="strong", hue=0.12, saturation=0.5, value=0.5, part_jitter=0.6, random_colour=0.25, single_colour=0.2,
        pattern=0.4, board_hue=0.05, board_saturation=0.3, board_value=0.35, room_value=0.35, room_hue=0.08,
        background_random=0.15, background_pattern=0.35, n_lights=(1, 4), light_elevation=(25.0, 88.0),
        key_intensity=(0.25, 0.9), fill_intensity=(0.05, 0.5), kelvin=(2700.0, 8000.0), ambient=(0.15, 0.6),
        ambient_kelvin=(4500.0, 11000.0), exposure=(0.6, 1.2), white_balance=0.1, awb=(0.3, 1.0),
        vignette=(0.0, 1.2), colour_noise=(0.5, 5.0), chroma_noise=(0.0, 3.0), blur=(0.2, 1.2), defocus_rate=0.15,
        defocus=(1.0, 3.0), motion_rate=0.12, motion_length=(2.0, 7.0), jpeg=(60, 98), distance=(0.52, 1.15),
        elevation=(28.0, 72.0), roll=6.0, aim=0.08, disparity_noise=(0.6, 1.8), hole_free=0.25, holes=(0.0, 2.0),
        edge_holes=(0.0, 0.3), edge_fattening=(0, 3), edge_warp=(0.0, 2.5), registration=(0.0, 1.5, 2.0),
        registration_max=4.0),
}

#: Illumination of an upward-facing surface in the version-1 scene (ambient 0.38, lights 0.55 and 0.35):
#: the randomised scenes' auto exposure keeps the board as bright as that on average.
BASE_ILLUMINATION = 1.21


def resolve_randomization(level) -> Randomization:
    """A :class:`Randomization` from a level name (``none``, ``default``, ``strong``), an instance or None (``none``).

    Raises
    ------
    ConfigError
        For an unknown level name.
    """
    if level is None:
        return RANDOMIZATION_LEVELS["none"]
    if isinstance(level, Randomization):
        return level
    if level not in RANDOMIZATION_LEVELS:
        raise ConfigError(f"unknown randomization level {level!r}; choose one of {', '.join(RANDOMIZATION_LEVELS)}")
    return RANDOMIZATION_LEVELS[level]


# --- colours ------------------------------------------------------------------

def kelvin_rgb(kelvin: float) -> np.ndarray:
    """Linear RGB of a black body at ``kelvin`` K, scaled to luminance 1 (about white at 6500 K).

    Tanner Helland's fit of the black-body sRGB colour (1000-40000 K),
    linearised with gamma 2.2.
    """
    t = float(np.clip(kelvin, 1000.0, 40000.0)) / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * np.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    if t >= 66:
        b = 255.0
    elif t <= 19:
        b = 0.0
    else:
        b = 138.5177312231 * np.log(t - 10) - 305.0447927307
    c = (np.clip([r, g, b], 0.0, 255.0) / 255.0) ** 2.2
    return c / float(np.dot(c, (0.2126, 0.7152, 0.0722)))


def jitter_colour(rgb, rng, hue: float, saturation: float, value: float) -> tuple:
    """A colour with its hue shifted by ``N(0, hue)`` (a fraction of the circle), saturation and value log-normally."""
    return _shifted(rgb, rng.normal(0.0, hue), rng.normal(0.0, saturation), rng.normal(0.0, value))


def random_colour(rng) -> tuple:
    """A uniformly random hue with a saturation and value that real painted objects span."""
    h = rng.uniform(0.0, 1.0)
    s = rng.uniform(0.0, 1.0) ** 0.7
    v = rng.uniform(0.04, 0.95)
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h, s, v))


def _shifted(rgb, dh: float, ls: float, lv: float) -> tuple:
    h, s, v = colorsys.rgb_to_hsv(*np.clip(np.asarray(rgb, float), 0.0, 1.0))
    s = float(np.clip(s * np.exp(ls), 0.0, 1.0))
    v = float(np.clip(v * np.exp(lv), 0.02, 0.97))
    return tuple(float(c) for c in colorsys.hsv_to_rgb((h + dh) % 1.0, s, v))


def pattern_row(kind: int, freq: float, contrast: float, direction, colour2=(0.0, 0.0, 0.0)) -> tuple:
    """A ``Part.pattern`` tuple: ``(kind, freq, contrast, dx, dy, dz, r2, g2, b2)``.

    Parameters
    ----------
    kind : int
        :data:`~shmp.synthetic._kernels.PATTERN_GRAIN` (dark grain lines,
        ``contrast`` their depth), ``PATTERN_NOISE`` (smooth multiplicative
        noise of amplitude ``contrast``) or ``PATTERN_STRIPES`` (bands of
        ``colour2`` mixed in by ``contrast``).
    freq : float
        Cycles per metre along ``direction`` (object coordinates).
    contrast : float
    direction : 3 floats
        Unit vector of the pattern's main direction.
    colour2 : (r, g, b)
    """
    d = np.asarray(direction, float)
    d = d / max(np.linalg.norm(d), 1e-12)
    return (float(kind), float(freq), float(contrast), *map(float, d), *map(float, colour2))


def _random_pattern(rng) -> tuple:
    d = rng.normal(size=3)
    kind = (PATTERN_GRAIN, PATTERN_NOISE, PATTERN_STRIPES)[int(rng.integers(3))]
    if kind == PATTERN_GRAIN:
        return pattern_row(kind, rng.uniform(30, 120), rng.uniform(0.1, 0.35), d)
    if kind == PATTERN_NOISE:
        return pattern_row(kind, rng.uniform(8, 50), rng.uniform(0.05, 0.25), d)
    return pattern_row(kind, rng.uniform(12, 70), rng.uniform(0.5, 1.0), d, random_colour(rng))


def recolour_tool(model: ToolModel, rng, rz: Randomization) -> ToolModel:
    """A copy of ``model`` (same mesh) with its part colours and patterns drawn anew.

    One hue/saturation/value shift for the whole tool plus a smaller one per
    part; then, with the probabilities of ``rz``, random colours per part or
    one random colour for the whole tool, and procedural patterns.
    """
    dh = rng.normal(0.0, rz.hue)
    ls = rng.normal(rz.saturation_shift, rz.saturation)
    lv = rng.normal(rz.value_shift, rz.value)
    single = random_colour(rng) if rng.random() < rz.single_colour else None
    j = rz.part_jitter
    parts = []
    for p in model.parts:
        c = _shifted(p.albedo, dh + rng.normal(0.0, j * rz.hue), ls + rng.normal(0.0, j * rz.saturation),
                     lv + rng.normal(0.0, j * rz.value))
        if single is not None:
            c = jitter_colour(single, rng, 0.01, 0.05, 0.05)
        elif rng.random() < rz.random_colour:
            c = random_colour(rng)
        pat = _random_pattern(rng) if rng.random() < rz.pattern else None
        parts.append(Part(p.role, p.material, c, p.texture, pat))
    return dataclasses.replace(model, parts=parts)


# --- the scene ------------------------------------------------------------------

def _background(scene: Scene, rng, rz: Randomization):
    base = {"table": (0.42, 0.42, 0.45), "rim": (0.55, 0.32, 0.13), "wall": (0.50, 0.48, 0.50)}
    palette = dict(scene.palette)
    board = jitter_colour(rz.board_colour, rng, rz.board_hue, rz.board_saturation, rz.board_value)
    if rng.random() < rz.background_random:
        board = random_colour(rng)
    palette["board"] = board
    # the board's sides are the same paint, lighter in the real frames
    palette["board_side"] = jitter_colour(np.clip(np.asarray(board) * 3.0 + 0.1, 0, 1), rng, 0.01, 0.1, 0.1)
    for name, c in base.items():
        c = palette.get(name, c)
        c = jitter_colour(c, rng, rz.room_hue, 0.3 * rz.room_value, rz.room_value)
        if name != "rim" and rng.random() < rz.background_random:
            c = random_colour(rng)
        palette[name] = c
    patterns = dict(scene.patterns)
    for name in ("board", "table", "wall"):
        if rng.random() < rz.background_pattern:
            kind = (PATTERN_GRAIN, PATTERN_NOISE)[int(rng.integers(2))]
            patterns[name] = pattern_row(kind, rng.uniform(3, 40), rng.uniform(0.05, 0.3), rng.normal(size=3))
    return palette, patterns


def _lights(rng, rz: Randomization):
    n = int(rng.integers(rz.n_lights[0], rz.n_lights[1] + 1))
    lights = []
    up = 0.0  # illumination of an upward-facing surface
    mix = np.zeros(3)
    for k in range(n):
        az = rng.uniform(0, 2 * np.pi)
        el = np.deg2rad(rng.uniform(*rz.light_elevation))
        inten = rng.uniform(*(rz.key_intensity if k == 0 else rz.fill_intensity))
        col = kelvin_rgb(rng.uniform(*rz.kelvin))
        pos = 1.8 * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        lights.append((tuple(pos), float(inten), tuple(col)))
        up += inten * np.sin(el)
        mix += inten * np.sin(el) * col
    amb = rng.uniform(*rz.ambient)
    acol = kelvin_rgb(rng.uniform(*rz.ambient_kelvin))
    up += amb
    mix += amb * acol
    return tuple(lights), tuple(amb * acol), up, mix / up


def randomize_scene(scene: Scene, rng, rz: Randomization) -> Scene:
    """A copy of ``scene`` with appearance and lighting drawn from ``rz`` (the geometry is kept).

    Tool colours and patterns (:func:`recolour_tool`), board, table, rim and
    wall colours and patterns, 1 to n coloured directional lights and a
    coloured ambient level, auto exposure times a random gain, white-balance
    gains (partial automatic white balance plus a random cast) and
    vignetting. ``rz.active`` False returns ``scene`` itself.
    """
    if not rz.active:
        return scene
    tools = [Placement(recolour_tool(pl.model, rng, rz), pl.R, pl.t) for pl in scene.tools]
    palette, patterns = _background(scene, rng, rz)
    lights, ambient, up, mix = _lights(rng, rz)
    lo, hi = np.log(rz.exposure[0]), np.log(rz.exposure[1])
    exposure = 0.8 * BASE_ILLUMINATION / up * float(np.exp(rng.uniform(lo, hi)))
    awb = rng.uniform(*rz.awb)
    gains = mix ** -awb * np.exp(rng.normal(0.0, rz.white_balance, 3))
    gains /= gains[1]
    tint = tuple(float(t) for t in np.asarray(scene.tint) * gains)
    vignette = float(rng.uniform(*rz.vignette))
    return dataclasses.replace(scene, tools=tools, palette=palette, patterns=patterns, lights=lights,
                               ambient=ambient, exposure=exposure, tint=tint, vignette=vignette)


def randomize_sensor(base: SensorModel, rng, rz: Randomization) -> SensorModel:
    """One frame's sensor drawn around ``base``: colour noise, blur, JPEG, depth noise, holes, registration.

    The depth-noise gain applies to the structured-light disparity noise and
    the time-of-flight noise alike; ``kind``, the working range and
    ``material_noise`` are kept.

    ``rz.active`` False returns ``base`` itself.
    """
    if not rz.active:
        return base
    holes = 0.0 if rng.random() < rz.hole_free else rng.uniform(*rz.holes)
    du, dv, jit = rz.registration
    shift = np.array([du, dv], float) + rng.uniform(-jit, jit, 2)
    n = np.hypot(*shift)
    if n > rz.registration_max:
        shift = shift * rz.registration_max / n
    defocus = rng.uniform(*rz.defocus) if rng.random() < rz.defocus_rate else 0.0
    motion = rng.uniform(*rz.motion_length) if rng.random() < rz.motion_rate else 0.0
    return dataclasses.replace(
        base,
        colour_noise=float(rng.uniform(*rz.colour_noise)),
        chroma_noise=float(rng.uniform(*rz.chroma_noise)),
        colour_blur=float(rng.uniform(*rz.blur)),
        defocus=float(defocus),
        motion_blur=float(motion),
        motion_angle=float(rng.uniform(0, np.pi)),
        jpeg_quality=int(rng.integers(rz.jpeg[0], rz.jpeg[1] + 1)),
        disparity_noise=float(base.disparity_noise * (noise_gain := rng.uniform(*rz.disparity_noise))),
        tof_noise=float(base.tof_noise * noise_gain),
        dark_rate=float(base.dark_rate * holes),
        specular_rate=float(base.specular_rate * holes),
        dropout=float(base.dropout * max(holes, 0.05)),
        shadow_fill=float(np.clip(base.shadow_fill * holes, 0.0, 1.0)),
        shadow_keep=float(np.clip(base.shadow_keep * holes, 0.0, 1.0)),
        grazing_cos=float(base.grazing_cos * max(min(holes, 1.0), 0.02)),
        material_holes=float(holes),
        edge_holes=float(rng.uniform(*rz.edge_holes) * min(holes, 1.0)),
        edge_fattening=int(rng.integers(rz.edge_fattening[0], rz.edge_fattening[1] + 1)),
        edge_warp=float(rng.uniform(*rz.edge_warp)),
        registration_shift=(float(shift[0]), float(shift[1])),
    )
