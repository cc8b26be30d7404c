"""The raw per-pixel feature maps that HMP codes (thesis section 2.7.1)."""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError, FrameError
from shmp.core.features import RAW_FEATURE_CHANNELS, RAW_FEATURE_KINDS
from shmp.geometry import _depth_kernels as _dk
from shmp.geometry._checks import check_points
from shmp.geometry.color import rgb_to_gray
from shmp.geometry.curvature import curvedness, principal_curvatures, shape_index
from shmp.geometry.depth import backproject, clean_depth
from shmp.geometry.normals import surface_normals
from shmp.io.frame import Frame

__all__ = ["raw_feature_maps", "CURVATURE_SCALE"]

#: Length (metres) that turns a curvature (1/m) into the dimensionless
#: ``tanh(k * CURVATURE_SCALE)`` of the ``curvature`` raw map: a radius of
#: 1 cm maps to tanh(1) = 0.76, 5 cm to 0.20, a plane to 0.
CURVATURE_SCALE = 0.01


def _fill_nearest(a, fallback, cache=None):
    """Replace NaN pixels of an HxWxC map by the nearest finite pixel's value.

    ``cache`` (a list) keeps ``(bad mask, nearest indices)`` pairs so that
    maps with the same missing pixels share one distance transform.
    """
    bad = np.isnan(a).any(axis=2) if a.shape[2] > 1 else np.isnan(a[..., 0])
    if not bad.any():
        return a
    if bad.all():
        out = np.empty_like(a)
        out[...] = np.asarray(fallback, dtype=a.dtype)
        return out
    for mask, idx in (cache or ()):
        if np.array_equal(mask, bad):
            iv, iu = idx
            break
    else:
        iv, iu = _dk.nearest_valid_nb(~bad)  # exact Euclidean nearest, as scipy's EDT indices
        if cache is not None:
            cache.append((bad, (iv, iu)))
    out = a.copy()
    out[bad] = a[iv[bad], iu[bad]]
    return out


def raw_feature_maps(frame, kinds=RAW_FEATURE_KINDS, *, points=None, normals=None,
                     normal_window=11, curvature_window=11, curvature_scale=CURVATURE_SCALE):
    """The raw per-pixel features that HMP codes (thesis section 2.7.1).

    Parameters
    ----------
    frame : Frame
    kinds : sequence of str, default :data:`shmp.core.features.RAW_FEATURE_KINDS`
        Any of ``"rgb", "gray", "depth", "normal", "curvature", "sicv"``.
    points, normals : ndarray of float32, shape (H, W, 3), optional
        Precomputed :func:`backproject` of the cleaned depth and
        :func:`surface_normals` (e.g. shared with superpixels); computed
        here when omitted. With ``points`` given the depth is not cleaned
        again: the ``depth`` map is ``points[..., 2]`` (which is the
        cleaned depth :func:`backproject` was given).
    normal_window, curvature_window : int, default 11
    curvature_scale : float, default :data:`CURVATURE_SCALE` (0.01 m)

    Returns
    -------
    dict of str to ndarray of float32, shape (H, W, C)
        Every map finite; ``C = RAW_FEATURE_CHANNELS[kind]``:

        * ``rgb`` (3): colour in [0, 1].
        * ``gray`` (1): :func:`rgb_to_gray`.
        * ``depth`` (1): :func:`clean_depth`, metres; pixels still missing
          after cleaning take the depth of the nearest pixel that has one.
        * ``normal`` (3): :func:`surface_normals` of the cleaned depth;
          unknown pixels take the nearest known normal.
        * ``curvature`` (2): ``tanh(k1 * s), tanh(k2 * s)`` with
          ``s = curvature_scale`` (dimensionless, in (-1, 1); raw 1/m
          values reach 100 on a 1 cm radius); unknown pixels take the
          nearest known value.
        * ``sicv`` (2): shape index in [-1, 1] (:func:`shape_index`, eq.
          3.1) and ``tanh(C * s)`` of the curvedness ``C``
          (:func:`curvedness`), from the same principal curvatures; a
          flat patch (``C * s < 1e-3``) has shape index 0 (undefined
          there); unknown pixels take the nearest known value.

        A frame without any valid depth gets depth 0, normals (0, 0, -1)
        and curvature 0.

    Raises
    ------
    FrameError
        If ``frame`` is not a :class:`~shmp.io.frame.Frame`, or
        ``points`` / ``normals`` do not match it.
    ConfigError
        If a kind is unknown.

    Notes
    -----
    Every geometric quantity is computed once: the cleaned depth, points
    and normals are shared by the maps (and may be shared with the
    superpixels through ``points`` / ``normals``), and maps with the same
    missing pixels share one nearest-pixel transform.
    """
    if not isinstance(frame, Frame):
        raise FrameError(None, f"raw_feature_maps needs a Frame, got {type(frame).__name__}")
    kinds = tuple(kinds)
    unknown = [k for k in kinds if k not in RAW_FEATURE_CHANNELS]
    if unknown:
        raise ConfigError(f"unknown raw feature kind(s) {unknown}; choose from {RAW_FEATURE_KINDS}")
    out = {}
    need_geo = any(k in ("depth", "normal", "curvature", "sicv") for k in kinds)
    if "rgb" in kinds:
        out["rgb"] = frame.rgb.astype(np.float32) / np.float32(255.0)
    if "gray" in kinds:
        out["gray"] = rgb_to_gray(frame.rgb)[..., None]
    if not need_geo:
        return {k: out[k] for k in kinds}
    if points is None:
        filled, _ = clean_depth(frame.depth)
        points = backproject(filled, frame.intrinsics)
    else:
        points = check_points(points)
        if points.shape[:2] != frame.shape:
            raise FrameError(None, f"points {points.shape} do not match the frame {frame.shape}")
        filled = points[..., 2]  # backproject keeps Z = the cleaned depth
    if normals is not None:
        normals = check_points(normals, "normals")
        if normals.shape != points.shape:
            raise FrameError(None, f"normals {normals.shape} do not match points {points.shape}")
    cache = []
    if "depth" in kinds:
        out["depth"] = _fill_nearest(filled[..., None], 0.0, cache)
    curv = "curvature" in kinds or "sicv" in kinds
    if ("normal" in kinds or curv) and normals is None:
        normals = surface_normals(points, window=normal_window)
    if "normal" in kinds:
        out["normal"] = _fill_nearest(normals, (0.0, 0.0, -1.0), cache)
    if curv:
        k1, k2 = principal_curvatures(points, normals, window=curvature_window)
        scale = np.float32(curvature_scale)
    if "curvature" in kinds:
        c = np.empty(k1.shape + (2,), dtype=np.float32)
        c[..., 0] = np.tanh(k1 * scale)
        c[..., 1] = np.tanh(k2 * scale)
        out["curvature"] = _fill_nearest(c, 0.0, cache)
    if "sicv" in kinds:
        c = np.empty(k1.shape + (2,), dtype=np.float32)
        cv = np.tanh(curvedness(k1, k2) * scale)
        c[..., 0] = np.where(cv < 1e-3, np.float32(0.0), shape_index(k1, k2))
        c[..., 1] = cv
        out["sicv"] = _fill_nearest(c, 0.0, cache)
    return {k: np.ascontiguousarray(out[k], dtype=np.float32) for k in kinds}
