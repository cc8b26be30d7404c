"""The depth sensors: a Primesense / Kinect v1 structured-light model and a close-range time-of-flight one.

Applied to the ideal z-buffer of the renderer; every effect is a plain
function of arrays so that it can be tested and calibrated alone (see
``docs/synthetic_calibration.md`` for the figures matched against the real
UMD samples). :func:`primesense_depth` is the Kinect-like sensor of the UMD
captures; :func:`tof_depth` the close-range time-of-flight camera of the
extended dataset (thesis section 4.4.1: a SoftKinetic camera, minimum range
about 0.3 m against the Kinect's 0.8 m). Both fail by material, through
:data:`MATERIAL_DEPTH` (the one table of how each material of
:data:`shmp.core.labels.MATERIAL_NAMES` returns depth), looked up on the
rendered material map (:func:`material_dropout`, :func:`material_noise_gain`).
:data:`SENSORS` names the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr, ndtri

from shmp.core.errors import ConfigError, FrameError
from shmp.core.labels import MATERIAL_NAMES
from shmp.synthetic._kernels import projector_shadow

__all__ = ["SensorModel", "depth_from_disparity", "disparity_step", "primesense_depth", "tof_depth", "colour_blur",
           "colour_sensor", "register_shift", "fatten_edges", "warp_edges", "jpeg_roundtrip", "GAMMA_LUT",
           "MATERIAL_DEPTH", "DARK_NOISE", "material_dropout", "material_noise_gain", "SENSORS", "sensor_model",
           "sensor_depth", "ripple", "OTHER_RIPPLE"]

#: How each material returns depth: material name -> (base dropout rate, noise gain).
#:
#: * The dropout rate is the probability that a pixel of the material has no
#:   reading before the dark, specular and grazing terms of the sensor are
#:   added (scaled by ``SensorModel.material_holes``). Metal 0.02 and rubber
#:   0.01, as in generator version 2.1 (so the shipped presets keep their
#:   bytes); not measured: the real UMD samples are hole-filled (0.00 % holes
#:   inside every labelled region of the 47 frames of ``real_sample``, 0.22 %
#:   on background; ``docs/synthetic_calibration.md``).
#: * The noise gain multiplies the depth noise on the material when
#:   ``SensorModel.material_noise`` is on (1 = as the sensor's own noise).
#:   Metal 2.0 was matched to the real samples: the mean deviation from a
#:   5x5 median inside cut regions (nearly all metal blades) is 0.55 mm,
#:   against 0.23 mm on grasp regions (handles: plastic, wood, rubber) and
#:   0.25 mm on contain regions, a ratio of 2.2 to 2.4 (an upper bound: the
#:   blades are narrow, so edges weigh more). The others are guesses: glossy
#:   ceramic and rubber, which swallows the infrared pattern, 1.3; porous
#:   sponge and food (infrared enters the skin) 1.2; fabric 1.1.
#:
#: Row ``none`` (id 0) is the background: the table, wall, board and
#: markers, which keep the sensor's own behaviour.
MATERIAL_DEPTH: dict[str, tuple[float, float]] = {
    "none": (0.0, 1.0),
    "ceramic": (0.0, 1.3),
    "fabric": (0.0, 1.1),
    "food": (0.0, 1.2),
    "metal": (0.02, 2.0),
    "paper": (0.0, 1.0),
    "plastic": (0.0, 1.0),
    "rubber": (0.01, 1.3),
    "sponge": (0.0, 1.2),
    "wood": (0.0, 1.0),
}
#: Extra noise gain on black surfaces when ``material_noise`` is on: the gain
#: rises by this much as the albedo luminance falls from ``dark_level`` to 0
#: (thesis section 4.4.2: dark spatulas and mallets give noisy depth).
DARK_NOISE = 1.0

_DROPOUT_BY_ID = np.array([MATERIAL_DEPTH[n][0] for n in MATERIAL_NAMES], np.float32)
_NOISE_BY_ID = np.array([MATERIAL_DEPTH[n][1] for n in MATERIAL_NAMES], np.float32)
_DROPOUT_BY_ID.setflags(write=False)
_NOISE_BY_ID.setflags(write=False)


def material_dropout(materials) -> np.ndarray:
    """Base dropout rate per pixel from a material map (:data:`MATERIAL_DEPTH`).

    Parameters
    ----------
    materials : uint8 (H, W)
        Material ids (:data:`shmp.core.labels.MATERIAL_NAMES`).

    Returns
    -------
    float32 (H, W)
    """
    return _DROPOUT_BY_ID[np.asarray(materials)]


def material_noise_gain(materials, albedo_lum, strength: float = 1.0, dark_level: float = 0.15) -> np.ndarray:
    """Gain on the depth noise per pixel: the material's noise gain plus the dark-surface term.

    ``1 + strength ((g_m - 1) + DARK_NOISE clip((dark_level - lum) / dark_level, 0, 1))``
    with ``g_m`` the noise gain of :data:`MATERIAL_DEPTH`.

    Parameters
    ----------
    materials : uint8 (H, W)
    albedo_lum : float32 (H, W)
        Surface albedo luminance in [0, 1].
    strength : float
        ``SensorModel.material_noise`` (0: gain 1 everywhere).
    dark_level : float

    Returns
    -------
    float32 (H, W)
    """
    dark = np.clip((np.float32(dark_level) - albedo_lum) / np.float32(dark_level), 0, 1)
    g = _NOISE_BY_ID[np.asarray(materials)] - np.float32(1.0) + np.float32(DARK_NOISE) * dark
    return (np.float32(1.0) + np.float32(strength) * g).astype(np.float32)


@dataclass(frozen=True)
class SensorModel:
    """Parameters of the depth and colour sensor (defaults calibrated on the real samples).

    Attributes
    ----------
    baseline : float
        Camera-projector baseline (m); 7.5 cm on the Kinect v1.
    subpixel : int
        Disparity is measured in 1/``subpixel`` pixel steps, so the depth step
        is ``z**2 / (fx * baseline * subpixel)`` (2.85e-3 z^2 m at fx = 570.3 px,
        about 3 mm at 1 m).
    disparity_noise : float
        Std of the (spatially correlated) disparity noise, px: axial noise
        grows with ``z**2``.
    noise_corr : float
        Gaussian correlation length of that noise, px.
    edge_jitter : float
        Probability that a pixel next to a depth discontinuity takes the depth
        of a random neighbour (edges jitter by a pixel).
    shadow_fill : float
        Fraction of projector-shadow pixels a band keeps missing; the rest
        are filled by the sensor's own interpolation (narrow bands vanish).
    shadow_keep : float
        Fraction of the wide (3 px and more) shadow bands kept missing
        (1: all; lower: hole filling as in the real UMD depth, which is
        nearly complete).
    grazing_cos : float
        Below this |cos| between surface normal and view ray, depth fails.
    dark_level, dark_rate : float
        Surfaces darker than ``dark_level`` (albedo luminance) lose depth
        with a probability rising to ``dark_rate``.
    specular_rate : float
        Probability scale of losing depth in a specular highlight (metal).
    dropout : float
        Rate of sparse random dropouts anywhere.
    z_min, z_max : float
        Working range (m); outside it there is no reading.
    colour_noise, colour_blur : float
        Std of colour (luminance) noise (8-bit levels) and of the Gaussian
        blur (px).
    registration_blend : bool
        Blend 2x2 neighbourhoods on smooth surfaces (fills the gaps between
        disparity levels). Off: the real samples keep those gaps (about 70 %
        of the millimetre values occur at 0.7 m, as pure 1/8 px quantisation
        predicts).
    fx_ref : float
        Focal length (px) of the physical 640x480 sensor: disparity noise and
        quantisation are those of the full-size sensor whatever the size of
        the image rendered (a reduced image is a resampled capture).
    chroma_noise : float
        Std (8-bit levels) of noise drawn independently per colour channel,
        correlated over 2x2 pixels as demosaicing leaves it, after the blur
        (0: none).
    defocus : float
        Radius (px at 640x480) of a disk blur kernel (0: none).
    motion_blur, motion_angle : float
        Length (px at 640x480) and direction (rad) of a line blur kernel
        (length below 1: none).
    jpeg_quality : int
        JPEG quality the frame is written with (:func:`jpeg_roundtrip` in memory).
    registration_shift : (du, dv)
        Registration error between depth and colour: the depth image's
        content is moved by ``du`` px right and ``dv`` px down (px at
        640x480, rounded after scaling to the image); the uncovered border
        has no depth. The labels stay with the colour image.
    edge_fattening : int
        Near surfaces spread this many px (at 640x480) over the far side of a
        depth discontinuity (the block matching of the sensor fattens the
        foreground).
    edge_holes : float
        Probability that a pixel at a depth discontinuity has no depth.
    edge_warp, edge_warp_corr : float
        Amplitude (std, px at 640x480) and correlation length (px) of a
        smooth random displacement of the depth near discontinuities: the
        real sensor's depth edges wander by a pixel or two along an object's
        outline instead of following it (0: none).
    material_holes : float
        Gain on the materials' base dropout rates (``fail`` of
        :func:`primesense_depth`).
    material_noise : float
        Strength of the material-driven depth noise (:func:`material_noise_gain`:
        metal, glossy and dark surfaces noisier). 0 (the Kinect default, as
        in generator version 2.1): off; 1: the gains of :data:`MATERIAL_DEPTH`.
        Needs the material map (``materials`` of :func:`primesense_depth`).
    kind : {"kinect", "tof"}
        Which depth model :func:`sensor_depth` applies: structured light
        (:func:`primesense_depth`) or time of flight (:func:`tof_depth`).
    tof_noise : float
        Time of flight: axial noise std (m) at 1 m on a white surface facing
        the camera; it grows linearly with depth and with
        ``1 / sqrt(albedo cos)`` (less returned light).
    tof_flying : float
        Time of flight: probability that a pixel at a depth discontinuity
        reads a mixture of the near and the far depth ("flying pixels").
    tof_amplitude : float
        Time of flight: below this returned amplitude (albedo luminance times
        |cos|) the reading is lost with a probability rising to 1.
    ripple_amplitude : float
        Ripple noise (m): a banded, low-frequency depth error, two sinusoidal
        waves of this amplitude each across the image (:func:`ripple`; its
        std is ``ripple_amplitude``), added to the ideal depth before the
        sensor's own noise. 0 (every default): none.
    ripple_period : float
        Wavelength of the ripple waves, px at 640x480.
    thin_parts : float
        Surfaces of an object that lie less than this (m, along the camera's
        axis) in front of what is behind them (the support) take the depth of
        what is behind them (:func:`shmp.synthetic.render.render_scene`): a
        knife's blade lying on a cloth vanishes from the depth, a handle
        thicker than this stays a bump. 0 (every default): off.
    depth_offset : (x, y, z)
        Position of the depth camera in the colour camera's frame (m; x
        right, y down, z forward): the depth is rendered from there, with the
        colour camera's orientation, and written as it is, not registered to
        the colour (:func:`shmp.synthetic.render.render_scene`). (0, 0, 0):
        the registered pair of every default.
    depth_fx_scale : float
        The depth camera's focal length over the colour camera's (an
        unregistered Kinect's infrared camera has a narrower field of view:
        about 1.1); 1: the same.
    """

    baseline: float = 0.075
    subpixel: int = 8
    disparity_noise: float = 0.07
    noise_corr: float = 1.2
    edge_jitter: float = 0.5
    shadow_fill: float = 0.3
    shadow_keep: float = 1.0
    grazing_cos: float = 0.12
    dark_level: float = 0.15
    dark_rate: float = 0.3
    specular_rate: float = 0.6
    dropout: float = 0.0008
    z_min: float = 0.45
    z_max: float = 4.0
    colour_noise: float = 2.0
    colour_blur: float = 0.7
    fx_ref: float = 570.3
    registration_blend: bool = False
    chroma_noise: float = 0.0
    defocus: float = 0.0
    motion_blur: float = 0.0
    motion_angle: float = 0.0
    jpeg_quality: int = 90
    registration_shift: tuple = (0, 0)
    edge_fattening: int = 0
    edge_holes: float = 0.0
    edge_warp: float = 0.0
    edge_warp_corr: float = 3.0
    material_holes: float = 1.0
    material_noise: float = 0.0
    kind: str = "kinect"
    tof_noise: float = 0.004
    tof_flying: float = 0.3
    tof_amplitude: float = 0.03
    ripple_amplitude: float = 0.0
    ripple_period: float = 80.0
    thin_parts: float = 0.0
    depth_offset: tuple = (0.0, 0.0, 0.0)
    depth_fx_scale: float = 1.0

    @property
    def unregistered(self) -> bool:
        """Whether the depth comes from a camera other than the colour camera (``depth_offset``, ``depth_fx_scale``)."""
        return any(float(c) != 0.0 for c in self.depth_offset) or float(self.depth_fx_scale) != 1.0


def ripple(shape, rng, amplitude: float, period: float):
    """Ripple noise: two sinusoidal waves of ``amplitude`` and wavelength ``period`` px across the image.

    Directions and phases are drawn from ``rng``: the first direction
    uniform, the second 60 to 120 degrees from it, phases uniform. The sum
    has a standard deviation of ``amplitude`` over whole periods.

    Parameters
    ----------
    shape : (H, W)
    rng : numpy Generator
    amplitude : float
        Amplitude of each wave (m).
    period : float
        Wavelength, px (of this image).

    Returns
    -------
    float32 (H, W)
    """
    H, W = shape
    a1 = rng.uniform(0, np.pi)
    a2 = a1 + np.deg2rad(rng.uniform(60, 120))
    p1, p2 = rng.uniform(0, 2 * np.pi, 2)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    k = 2 * np.pi / max(float(period), 1e-6)
    out = np.sin(k * (np.cos(a1) * u + np.sin(a1) * v) + p1) + np.sin(k * (np.cos(a2) * u + np.sin(a2) * v) + p2)
    return (amplitude * out).astype(np.float32)


def disparity_step(z, fx: float = 570.3, baseline: float = 0.075, subpixel: int = 8):
    """Depth step (m) of one disparity level at depth ``z``: ``z^2 / (fx b s)``."""
    z = np.asarray(z, np.float64)
    return z * z / (fx * baseline * subpixel)


def depth_from_disparity(z, fx: float, baseline: float, subpixel: int, noise=None):
    """Quantise depth in disparity: ``d = fx b / z`` rounded to 1/subpixel px.

    Parameters
    ----------
    z : float array, m (NaN/inf pass through)
    noise : float array or None
        Disparity noise (px) added before the rounding.
    """
    fb = fx * baseline
    with np.errstate(divide="ignore", invalid="ignore"):
        d = fb / z
        if noise is not None:
            d = d + noise
        dq = np.round(d * subpixel) / subpixel
        return (fb / dq).astype(np.float32)


def _smooth_noise(rng, shape, sigma, corr):
    """Spatially correlated noise of std ``sigma``: blurred white noise.

    The white noise is uniform (cheaper to draw than Gaussian); after a blur
    of ``corr >= 1`` px it is Gaussian to the eye (central limit).
    """
    n = (rng.random(shape, dtype=np.float32) - np.float32(0.5)) * np.float32(np.sqrt(12.0))
    if corr > 0:
        n = cv2.GaussianBlur(n, (0, 0), corr)
        # keep the std after the blur: a Gaussian of width s averages ~4 pi s^2 samples
        n *= np.float32(np.sqrt(4 * np.pi) * corr)
    return n * np.float32(sigma)


def primesense_depth(z, normal_cos, albedo_lum, specular, fail, fx, rng, model: SensorModel = SensorModel(),
                     materials=None):
    """Turn an ideal z-buffer into a Primesense-like depth map.

    Parameters
    ----------
    z : float32 (H, W)
        Ideal camera z (m); inf where nothing was hit.
    normal_cos : float32 (H, W)
        |cos| of the angle between surface normal and view ray.
    albedo_lum : float32 (H, W)
        Surface albedo luminance in [0, 1] (dark surfaces return little IR).
    specular : float32 (H, W)
        Specular highlight strength towards the camera, >= 0 (shiny metal).
    fail : float32 (H, W)
        Material base dropout rate (:func:`material_dropout` of the material map).
    fx : float
        Focal length (px) of the image (scaled with the image).
    rng : numpy Generator
    model : SensorModel
    materials : uint8 (H, W) or None
        Material ids; with ``model.material_noise > 0`` they scale the
        disparity noise (:func:`material_noise_gain`). Draws nothing more
        from ``rng``.

    Returns
    -------
    depth : float32 (H, W), m, NaN where missing

    Notes
    -----
    Order of effects: foreground fattening (``edge_fattening``), smooth
    wander of the depth edges (``edge_warp``), edge jitter, projector shadow
    (on the jittered geometry), correlated disparity noise and quantisation
    in 1/8 px disparity steps (optionally a 2x2 registration blend), then
    missing depth on dark, specular and grazing surfaces, at discontinuities
    (``edge_holes``) and sparse dropouts, and last the registration error
    (``registration_shift``). Disparity noise of a fixed std in px gives an
    axial noise that grows with ``z**2``, like the quantisation step. The
    effects a :class:`SensorModel` leaves at their defaults draw nothing
    from ``rng``.
    """
    H, W = z.shape
    z = np.where(np.isfinite(z), z, np.float32(np.inf)).astype(np.float32)
    fb = fx * model.baseline
    scale = fx / model.fx_ref
    # --- foreground fattening (block matching) -------------------------------
    k = int(round(model.edge_fattening * scale))
    if k > 0:
        z = fatten_edges(z, k)
    if model.edge_warp > 0:
        z = warp_edges(z, rng, model.edge_warp * scale, max(model.edge_warp_corr * scale, 1.0))
    # --- edge jitter -------------------------------------------------------
    zf = np.where(np.isfinite(z), z, np.float32(20.0))
    gx = np.abs(np.diff(zf, axis=1, append=zf[:, -1:]))
    gy = np.abs(np.diff(zf, axis=0, append=zf[-1:, :]))
    edge = (np.maximum(gx, gy) > 0.02 * np.minimum(zf, 5.0))
    edge = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    ev, eu = np.nonzero(edge)
    ev0, eu0 = ev, eu
    if len(ev):
        pick = rng.random(len(ev)) < model.edge_jitter
        ev, eu = ev[pick], eu[pick]
        du = rng.integers(-1, 2, len(ev))
        dv = rng.integers(-1, 2, len(ev))
        src = z[np.clip(ev + dv, 0, H - 1), np.clip(eu + du, 0, W - 1)]
        z = z.copy()
        z[ev, eu] = src
    # --- projector shadow --------------------------------------------------
    shadow = projector_shadow(z, fb, 0.5)
    blobs = _smooth_noise(rng, (H, W), 1.0, 1.2)
    if model.shadow_fill < 1.0 and shadow.any():
        # narrow bands are interpolated by the sensor: keep a band only where
        # a smoothed random field says so, so that wide bands survive
        keep = blobs > np.float32(ndtri(1.0 - model.shadow_fill))
        band = cv2.erode(shadow.astype(np.uint8), np.ones((1, 3), np.uint8)) > 0
        if model.shadow_keep < 1.0:  # hole filling that reaches the wide bands too
            band &= -blobs > np.float32(ndtri(1.0 - model.shadow_keep))
        shadow = band | (shadow & keep)
    # --- disparity noise and quantisation ---------------------------------
    noise = _smooth_noise(rng, (H, W), model.disparity_noise, model.noise_corr * min(scale, 1.0))
    if model.material_noise > 0 and materials is not None:
        noise *= material_noise_gain(materials, albedo_lum, model.material_noise, model.dark_level)
    d = depth_from_disparity(z, model.fx_ref, model.baseline, model.subpixel, noise)
    # --- registration resampling (optional 2x2 blend on continuous surfaces) --
    out = np.where(np.isfinite(d), d, np.float32(0.0)).astype(np.float32)
    if model.registration_blend:
        k2 = np.ones((2, 2), np.uint8)
        qmin = cv2.erode(out, k2, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        qmax = cv2.dilate(out, k2, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        qmean = cv2.boxFilter(out, -1, (2, 2), anchor=(0, 0), normalize=True, borderType=cv2.BORDER_REPLICATE)
        cont = (qmin > 0) & (qmax - qmin < 0.01 * np.maximum(qmax, 0.1))
        out = np.where(cont, qmean, out).astype(np.float32)
    # --- missing depth ------------------------------------------------------
    p = fail.astype(np.float32) * np.float32(model.material_holes)
    p += model.dark_rate * np.clip((model.dark_level - albedo_lum) / model.dark_level, 0, 1)
    p += model.specular_rate * np.clip(specular - 0.35, 0, 1)
    p += np.clip((model.grazing_cos - normal_cos) / model.grazing_cos, 0, 1)
    p += model.dropout
    # spatially correlated field: small blobs of missing depth, not salt;
    # P(blobs > ndtri(1 - p)) = p, evaluated exactly only where p exceeds the base rate
    missing = blobs > np.float32(ndtri(1.0 - model.dropout))
    sel = p > np.float32(model.dropout * 1.001)
    missing[sel] |= ndtr(-blobs[sel]) < p[sel]
    missing |= shadow | (out <= 0) | (out < model.z_min) | (out > model.z_max)
    if model.edge_holes > 0 and len(ev0):
        missing[ev0, eu0] |= rng.random(len(ev0)) < model.edge_holes
    out[missing] = np.nan
    du, dv = (int(round(c * scale)) for c in model.registration_shift)
    if du or dv:
        out = register_shift(out, du, dv)
    return out


def tof_depth(z, normal_cos, albedo_lum, specular, fail, fx, rng, model: SensorModel = SensorModel(),
              materials=None):
    """Turn an ideal z-buffer into a close-range time-of-flight depth map.

    The close-range camera of the extended dataset (thesis section 4.4.1: a
    SoftKinetic time-of-flight camera, minimum range about 0.3 m; the Intel
    F200 of the same class senses 0.2 to 1.2 m). Unlike structured light it
    measures depth per pixel: no disparity quantisation, no projector shadow,
    no block-matching fattening of edges, but flying pixels at depth
    discontinuities and noise that follows the returned light.

    Parameters
    ----------
    z, normal_cos, albedo_lum, specular, fail, fx, rng, materials
        As :func:`primesense_depth`.
    model : SensorModel
        ``z_min`` / ``z_max`` the working range (:data:`SENSORS` ``"tof"``:
        0.3 to 1.2 m), ``tof_noise``, ``tof_flying``, ``tof_amplitude``,
        ``material_noise``; the rates of missing depth (``dark_rate``,
        ``specular_rate``, ``grazing_cos``, ``dropout``, ``material_holes``)
        as in :func:`primesense_depth`.

    Returns
    -------
    depth : float32 (H, W), m, NaN where missing; never below ``z_min``.

    Notes
    -----
    Order of effects: flying pixels (a pixel at a discontinuity of more than
    2 % takes ``w z_near + (1 - w) z_far`` with ``w`` uniform, with
    probability ``tof_flying``), axial noise of std ``tof_noise z /
    sqrt(amplitude)`` (amplitude = albedo luminance times |cos|, floored at
    ``tof_amplitude``) times :func:`material_noise_gain`, white (per
    pixel); then missing depth where the amplitude is low,
    on specular highlights (saturation; metal), grazing surfaces, by
    material (:func:`material_dropout`) and sparse dropouts; last the
    working range.
    """
    H, W = z.shape
    z = np.where(np.isfinite(z), z, np.float32(np.inf)).astype(np.float32)
    # --- flying pixels --------------------------------------------------------
    zf = np.where(np.isfinite(z), z, np.float32(1e4)).astype(np.float32)
    k3 = np.ones((3, 3), np.uint8)
    near = cv2.erode(zf, k3, borderType=cv2.BORDER_REPLICATE)
    far = cv2.dilate(zf, k3, borderType=cv2.BORDER_REPLICATE)
    edge = (far - near) > np.float32(0.02) * near
    edge &= far < np.float32(1e3)  # a mixture with "nothing" has no depth
    ev, eu = np.nonzero(edge)
    if len(ev) and model.tof_flying > 0:
        pick = rng.random(len(ev)) < model.tof_flying
        w = rng.random(len(ev)).astype(np.float32)
        ev, eu, w = ev[pick], eu[pick], w[pick]
        z = z.copy()
        z[ev, eu] = w * near[ev, eu] + (np.float32(1.0) - w) * far[ev, eu]
    # --- noise ------------------------------------------------------------------
    amp = np.maximum(albedo_lum * normal_cos, np.float32(model.tof_amplitude)).astype(np.float32)
    sigma = np.float32(model.tof_noise) * np.where(np.isfinite(z), z, np.float32(0.0)) / np.sqrt(amp)
    if model.material_noise > 0 and materials is not None:
        sigma = sigma * material_noise_gain(materials, albedo_lum, model.material_noise, model.dark_level)
    out = (z + _smooth_noise(rng, (H, W), 1.0, 0.0) * sigma).astype(np.float32)
    out = np.where(np.isfinite(out), out, np.float32(0.0)).astype(np.float32)
    # --- missing depth ------------------------------------------------------------
    lum_cos = (albedo_lum * normal_cos).astype(np.float32)
    p = fail.astype(np.float32) * np.float32(model.material_holes)
    p += np.clip((np.float32(model.tof_amplitude) - lum_cos) / np.float32(model.tof_amplitude), 0, 1)
    p += model.dark_rate * np.clip((model.dark_level - albedo_lum) / model.dark_level, 0, 1)
    p += model.specular_rate * np.clip(specular - 0.35, 0, 1)
    p += np.clip((model.grazing_cos - normal_cos) / model.grazing_cos, 0, 1) if model.grazing_cos > 0 else 0
    p += model.dropout
    blobs = _smooth_noise(rng, (H, W), 1.0, 1.2)
    missing = ndtr(-blobs) < p
    missing |= (out <= 0) | (out < model.z_min) | (out > model.z_max)
    out[missing] = np.nan
    du, dv = (int(round(c * fx / model.fx_ref)) for c in model.registration_shift)
    if du or dv:
        out = register_shift(out, du, dv)
    return out


#: Ripple of the ``other`` sensor: amplitude (m) and wavelength (px at
#: 640x480). Measured on the cloth of ``../shared/other_lab/`` (Knife001 and
#: Hammer1001, flat cloth patches at 0.36 to 0.44 m, a quadratic surface
#: removed): the residual's std is 0.6 to 1.0 mm once the cloth's own shape
#: beyond 150 px is removed, most of its power at wavelengths of 70 to 200 px.
#: The cloth's own unevenness is in that figure too, so it is an upper bound.
OTHER_RIPPLE = (0.0008, 80.0)

#: The sensors the generator offers, by name: ``kinect`` (the Primesense
#: model of the UMD captures, 0.45 to 4 m; :func:`primesense_depth`),
#: ``tof`` (a close-range time-of-flight camera, 0.3 to 1.2 m, material
#: noise on; :func:`tof_depth`) and ``other`` (another lab's close-range
#: stereo/structured-light camera, as in ``../shared/other_lab/``: the
#: Kinect-like model with a range of 0.2 to 3 m, ripple noise of
#: :data:`OTHER_RIPPLE` and thin parts (under 1 cm) merged into what lies
#: behind them).
SENSORS: dict[str, SensorModel] = {
    "kinect": SensorModel(),
    "tof": SensorModel(kind="tof", z_min=0.3, z_max=1.2, material_noise=1.0, shadow_fill=0.0, edge_jitter=0.0),
    "other": SensorModel(z_min=0.2, z_max=3.0, ripple_amplitude=OTHER_RIPPLE[0], ripple_period=OTHER_RIPPLE[1],
                         thin_parts=0.01),
}


def sensor_model(sensor) -> SensorModel:
    """A :class:`SensorModel` from a name of :data:`SENSORS` or an instance.

    Raises
    ------
    ConfigError
        For an unknown name.
    """
    if isinstance(sensor, SensorModel):
        return sensor
    if sensor not in SENSORS:
        raise ConfigError(f"unknown sensor {sensor!r}; choose one of {', '.join(SENSORS)}")
    return SENSORS[sensor]


def sensor_depth(z, normal_cos, albedo_lum, specular, materials, fx, rng, model: SensorModel = SensorModel()):
    """The depth map of ``model``'s kind from an ideal z-buffer and the material map.

    :func:`primesense_depth` (``kind="kinect"``) or :func:`tof_depth`
    (``kind="tof"``), with the base dropout rates of :func:`material_dropout`,
    after the ripple noise (:func:`ripple`) when ``model.ripple_amplitude``
    is set.

    Parameters
    ----------
    z, normal_cos, albedo_lum, specular : float32 (H, W)
        As :func:`primesense_depth`.
    materials : uint8 (H, W)
        Material ids (:data:`shmp.core.labels.MATERIAL_NAMES`).
    fx : float
    rng : numpy Generator
    model : SensorModel

    Returns
    -------
    float32 (H, W), m, NaN where missing
    """
    fail = material_dropout(materials)
    if model.ripple_amplitude > 0:  # drawn first, only when on: the other sensors draw what they drew before
        z = z + ripple(z.shape, rng, model.ripple_amplitude, model.ripple_period * fx / model.fx_ref)
    if model.kind == "tof":
        return tof_depth(z, normal_cos, albedo_lum, specular, fail, fx, rng, model, materials)
    if model.kind != "kinect":
        raise ConfigError(f"unknown sensor kind {model.kind!r}; choose kinect or tof")
    return primesense_depth(z, normal_cos, albedo_lum, specular, fail, fx, rng, model, materials)


def fatten_edges(z, k: int):
    """Let near surfaces spread ``k`` px over far ones at depth discontinuities.

    A pixel takes the nearest depth of its ``(2k+1) x (2k+1)`` neighbourhood
    where that is more than 2 % nearer than its own (a discontinuity), as the
    correlation window of a structured-light sensor does; smooth surfaces
    are left alone.

    Parameters
    ----------
    z : float32 (H, W)
        Depth, m; inf where nothing was hit.
    k : int

    Returns
    -------
    float32 (H, W)
    """
    if k <= 0:
        return z
    zf = np.where(np.isfinite(z), z, np.float32(1e4)).astype(np.float32)
    near = cv2.erode(zf, np.ones((2 * k + 1, 2 * k + 1), np.uint8), borderType=cv2.BORDER_REPLICATE)
    jump = near < zf * np.float32(0.98)
    return np.where(jump, near, z).astype(np.float32)


def warp_edges(z, rng, amplitude: float, corr: float):
    """Displace the depth near discontinuities by a smooth random field (nearest-neighbour resampling).

    Parameters
    ----------
    z : float32 (H, W)
        Depth, m; inf where nothing was hit.
    rng : numpy Generator
    amplitude : float
        Std of each displacement component, px.
    corr : float
        Correlation length of the field, px.

    Returns
    -------
    float32 (H, W)
        Within ``2 amplitude + 2`` px of a discontinuity (a step of more than
        2 % of the depth) each pixel takes the depth of the pixel the field
        points to; elsewhere ``z`` unchanged.
    """
    H, W = z.shape
    zf = np.where(np.isfinite(z), z, np.float32(1e4)).astype(np.float32)
    k3 = np.ones((3, 3), np.uint8)
    jump = (cv2.dilate(zf, k3) - cv2.erode(zf, k3)) > np.float32(0.02) * zf
    if not jump.any():
        return z
    r = int(np.ceil(2 * amplitude)) + 2
    band = cv2.dilate(jump.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    # the field is smooth: draw it on a grid 2 px apart (blurred to corr / 2) and interpolate
    h, w = H // 2 + 2, W // 2 + 2
    dx = cv2.resize(_smooth_noise(rng, (h, w), amplitude, max(corr / 2, 0.5)), (2 * w, 2 * h))[:H, :W]
    dy = cv2.resize(_smooth_noise(rng, (h, w), amplitude, max(corr / 2, 0.5)), (2 * w, 2 * h))[:H, :W]
    vb, ub = np.nonzero(band)
    sv = np.clip(np.rint(vb + dy[vb, ub]), 0, H - 1).astype(np.intp)
    su = np.clip(np.rint(ub + dx[vb, ub]), 0, W - 1).astype(np.intp)
    out = z.copy()
    out[vb, ub] = z[sv, su]
    return out


def register_shift(depth, du: int, dv: int):
    """Move the content of a depth image by ``du`` px right and ``dv`` px down; the uncovered border is NaN.

    ``out[v, u] = depth[v - dv, u - du]``: the registration error between the
    depth and the colour camera (the colour image and the labels stay put).
    """
    H, W = depth.shape
    out = np.full((H, W), np.nan, np.float32)
    if abs(du) >= W or abs(dv) >= H:
        return out
    src = depth[max(0, -dv):H - max(0, dv), max(0, -du):W - max(0, du)]
    out[max(0, dv):H - max(0, -dv), max(0, du):W - max(0, -du)] = src
    return out


#: Camera response: linear radiance in [0, 1] (4096 steps) -> grey level, gamma 1/1.6.
GAMMA_LUT = (np.linspace(0, 1, 4096) ** (1 / 1.6) * 255.0).astype(np.float32)


def colour_blur(rgb, model: SensorModel = SensorModel(), scale: float = 1.0):
    """The optical blur of the colour camera, uint8 in and out.

    A Gaussian of ``model.colour_blur`` px, then (when set) a disk of radius
    ``model.defocus`` and a line of ``model.motion_blur`` px at
    ``model.motion_angle``; the last two are in px of the 640x480 sensor,
    multiplied by ``scale`` (the image's focal length over ``model.fx_ref``).

    Shading, the camera response (:data:`GAMMA_LUT`) and the luminance noise
    are applied per pixel by :func:`shmp.synthetic._kernels.shade`;
    JPEG compression when the frame is written (:func:`shmp.io.umd.write_frame`).
    """
    if model.colour_blur > 0:
        rgb = cv2.GaussianBlur(rgb, (0, 0), model.colour_blur)
    r = model.defocus * scale
    if r >= 0.5:
        n = int(np.ceil(r))
        yy, xx = np.mgrid[-n:n + 1, -n:n + 1]
        k = np.clip(r + 0.5 - np.hypot(xx, yy), 0, 1).astype(np.float32)  # anti-aliased disk
        rgb = cv2.filter2D(rgb, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)
    n = model.motion_blur * scale
    if n >= 1.0:
        h = int(np.ceil(n / 2))
        k = np.zeros((2 * h + 1, 2 * h + 1), np.float32)
        t = np.linspace(-n / 2, n / 2, 4 * h + 3)
        c, s = np.cos(model.motion_angle), np.sin(model.motion_angle)
        np.add.at(k, (np.rint(h + t * s).astype(int), np.rint(h + t * c).astype(int)), 1.0)
        rgb = cv2.filter2D(rgb, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)
    return rgb


def colour_sensor(rgb, rng, model: SensorModel = SensorModel(), fx: float = 570.3):
    """What the colour camera adds to the shaded image: blur, then per-channel noise.

    Parameters
    ----------
    rgb : uint8 (H, W, 3)
    rng : numpy Generator
        Drawn from only when ``model.chroma_noise > 0``.
    model : SensorModel
    fx : float
        Focal length (px) of the image; blur sizes scale with ``fx / model.fx_ref``.

    Returns
    -------
    uint8 (H, W, 3)
    """
    rgb = colour_blur(rgb, model, fx / model.fx_ref)
    if model.chroma_noise > 0:
        # demosaicing leaves chroma noise correlated over 2x2 pixels: uniform noise on a grid 2 px apart,
        # interpolated (every output pixel mixes its grid neighbours by 3/4 and 1/4 per axis, which
        # scales the std by 0.625) and rescaled to std chroma_noise; rounded to 8 bits
        H, W = rgb.shape[:2]
        n = rng.random((H // 2 + 1, W // 2 + 1, 3), dtype=np.float32)
        n = cv2.resize(n, (2 * (W // 2 + 1), 2 * (H // 2 + 1)), interpolation=cv2.INTER_LINEAR)[:H, :W]
        k = np.float32(np.sqrt(12.0) * model.chroma_noise / 0.625)
        n *= k
        n += np.float32(0.5) - np.float32(0.5) * k
        n += rgb
        np.clip(n, 0, 255, out=n)
        rgb = n.astype(np.uint8)
    return rgb


def jpeg_roundtrip(rgb, quality: int):
    """An RGB uint8 image after a JPEG round trip at ``quality`` (as :func:`shmp.io.umd.write_frame` writes it)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise FrameError("<memory>", "JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
