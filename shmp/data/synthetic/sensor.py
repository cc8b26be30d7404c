"""A Primesense / Kinect v1 structured-light depth sensor model.

Applied to the ideal z-buffer of the renderer; every effect is a plain
function of arrays so that it can be tested and calibrated alone (see
``docs/synthetic_calibration.md`` for the figures matched against the real
UMD samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr, ndtri

from shmp.data.synthetic._kernels import projector_shadow

__all__ = ["SensorModel", "depth_from_disparity", "disparity_step", "primesense_depth", "colour_blur", "GAMMA_LUT"]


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
        Std of colour noise (8-bit levels) and of the Gaussian blur (px).
    registration_blend : bool
        Blend 2x2 neighbourhoods on smooth surfaces (fills the gaps between
        disparity levels). Off: the real samples keep those gaps (about 70 %
        of the millimetre values occur at 0.7 m, as pure 1/8 px quantisation
        predicts).
    fx_ref : float
        Focal length (px) of the physical 640x480 sensor: disparity noise and
        quantisation are those of the full-size sensor whatever the size of
        the image rendered (a reduced image is a resampled capture).
    """

    baseline: float = 0.075
    subpixel: int = 8
    disparity_noise: float = 0.07
    noise_corr: float = 1.2
    edge_jitter: float = 0.5
    shadow_fill: float = 0.3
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


def primesense_depth(z, normal_cos, albedo_lum, specular, fail, fx, rng, model: SensorModel = SensorModel()):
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
        Material base dropout rate.
    fx : float
        Focal length (px) of the image (scaled with the image).
    rng : numpy Generator
    model : SensorModel

    Returns
    -------
    depth : float32 (H, W), m, NaN where missing

    Notes
    -----
    Order of effects: edge jitter, projector shadow (on the jittered
    geometry), correlated disparity noise and quantisation in 1/8 px
    disparity steps (optionally a 2x2 registration blend), then missing depth
    on dark, specular and grazing surfaces and sparse dropouts.
    """
    H, W = z.shape
    z = np.where(np.isfinite(z), z, np.float32(np.inf)).astype(np.float32)
    fb = fx * model.baseline
    # --- edge jitter -------------------------------------------------------
    zf = np.where(np.isfinite(z), z, np.float32(20.0))
    gx = np.abs(np.diff(zf, axis=1, append=zf[:, -1:]))
    gy = np.abs(np.diff(zf, axis=0, append=zf[-1:, :]))
    edge = (np.maximum(gx, gy) > 0.02 * np.minimum(zf, 5.0))
    edge = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    ev, eu = np.nonzero(edge)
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
        shadow = band | (shadow & keep)
    # --- disparity noise and quantisation ---------------------------------
    scale = fx / model.fx_ref
    noise = _smooth_noise(rng, (H, W), model.disparity_noise, model.noise_corr * min(scale, 1.0))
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
    p = fail.astype(np.float32).copy()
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
    out[missing] = np.nan
    return out


#: Camera response: linear radiance in [0, 1] (4096 steps) -> grey level, gamma 1/1.6.
GAMMA_LUT = (np.linspace(0, 1, 4096) ** (1 / 1.6) * 255.0).astype(np.float32)


def colour_blur(rgb, model: SensorModel = SensorModel()):
    """The slight optical blur of the colour camera (Gaussian, ``model.colour_blur`` px), uint8 in and out.

    Shading, the camera response (:data:`GAMMA_LUT`) and the sensor noise are
    applied per pixel by :func:`shmp.data.synthetic._kernels.shade`; JPEG
    compression when the frame is written (:func:`shmp.data.io.write_frame`).
    """
    if model.colour_blur <= 0:
        return rgb
    return cv2.GaussianBlur(rgb, (0, 0), model.colour_blur)
