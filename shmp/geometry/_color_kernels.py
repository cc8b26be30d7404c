"""Numba kernels of :mod:`shmp.geometry.color` (sRGB -> CIELAB), each with a numpy twin.

:func:`lab_of_srgb8` converts one uint8 sRGB pixel; it is inlined into
:func:`lab_from_linear_nb` here and into the fused SLIC feature kernel of
:mod:`shmp.superpixels`, so the Lab values of both are the same to the bit.
:func:`lab_from_linear_np` is the vectorised numpy twin the tests compare
against. Constants are skimage.color's (D65 white, 2-degree observer).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "LAB_MATRIX",
    "srgb_linear_np",
    "lab_of_srgb8",
    "lab_from_linear_nb",
    "lab_from_linear_np",
]

_XYZ_FROM_RGB = np.array([[0.412453, 0.357580, 0.180423],
                          [0.212671, 0.715160, 0.072169],
                          [0.019334, 0.119193, 0.950227]])
_WHITE_D65 = np.array([0.95047, 1.0, 1.08883])
#: rows: X/Xn, Y/Yn, Z/Zn from linear RGB
LAB_MATRIX = _XYZ_FROM_RGB / _WHITE_D65[:, None]


def srgb_linear_np(c):
    """sRGB companding inverse of values in [0, 1] (float64)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)


@njit(cache=True, inline="always")
def _cbrt_pos(t):
    """Cube root of ``t > 0``: range reduction to [1/8, 1], a quadratic guess
    and two Halley steps (relative error ~1e-13; faster than libm cbrt)."""
    s = 1.0
    while t < 0.125:
        t *= 8.0
        s *= 0.5
    while t > 1.0:
        t *= 0.125
        s *= 2.0
    y = 0.41034846 + t * (0.94989531 - 0.3711107 * t)
    y3 = y * y * y
    y = y * (y3 + 2.0 * t) / (2.0 * y3 + t)
    y3 = y * y * y
    y = y * (y3 + 2.0 * t) / (2.0 * y3 + t)
    return s * y


@njit(cache=True, inline="always")
def _lab_f(t):
    if t > 0.008856:
        return _cbrt_pos(t)
    return 7.787 * t + 16.0 / 116.0


@njit(cache=True, inline="always")
def lab_of_srgb8(lin_u8_lut, M, r8, g8, b8):
    """CIELAB ``(L, a, b)`` (float64) of one uint8 sRGB pixel.

    ``lin_u8_lut`` is the 256-entry linearisation table
    (:data:`shmp.geometry.color.SRGB_LINEAR_LUT`) and ``M`` the linear-RGB to
    normalised-XYZ matrix (:data:`LAB_MATRIX`). The one per-pixel CIELAB
    routine of shmp: every kernel that needs Lab inlines it.
    """
    r = lin_u8_lut[r8]
    g = lin_u8_lut[g8]
    b = lin_u8_lut[b8]
    fx = _lab_f(M[0, 0] * r + M[0, 1] * g + M[0, 2] * b)
    fy = _lab_f(M[1, 0] * r + M[1, 1] * g + M[1, 2] * b)
    fz = _lab_f(M[2, 0] * r + M[2, 1] * g + M[2, 2] * b)
    return 116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)


@njit(cache=True, parallel=True)
def lab_from_linear_nb(lin_u8_lut, rgb_u8, M):
    """CIELAB (float32, H x W x 3) of a uint8 sRGB image through a 256-entry linearisation table."""
    h, w = rgb_u8.shape[:2]
    out = np.empty((h, w, 3), dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            L, a, b = lab_of_srgb8(lin_u8_lut, M, rgb_u8[v, u, 0], rgb_u8[v, u, 1], rgb_u8[v, u, 2])
            out[v, u, 0] = L
            out[v, u, 1] = a
            out[v, u, 2] = b
    return out


def lab_from_linear_np(lin):
    """Numpy twin: CIELAB of linear RGB (H, W, 3) in [0, 1]."""
    xyz = np.asarray(lin, dtype=np.float64) @ LAB_MATRIX.T
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16.0 / 116.0)
    lab = np.empty(xyz.shape, dtype=np.float32)
    lab[..., 0] = 116.0 * f[..., 1] - 16.0
    lab[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return lab
