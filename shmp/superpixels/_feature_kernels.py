"""The per-pixel feature planes of RGB-D SLIC: f = (CIELAB, 3D point, normal) of eq. 2.1.

:func:`features_nb` (from CIELAB) and :func:`features_rgb_nb` (from sRGB,
converted on the fly) write the ``N_FEAT`` planes, scaled by the weights of
eq. 2.1; :func:`features_np` is the numpy twin.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from shmp.geometry.color import lab_of_srgb8

#: Planes: L, a, b (/ alpha), x, y, z (/ beta), nx, ny, nz, point valid, normal valid.
N_FEAT = 11

__all__ = ["N_FEAT", "features_nb", "features_np", "features_rgb_nb"]

@njit(cache=True, inline="always")
def _geometry_channels(feat, v, u, points, normals, inv_beta):
    """Write the point (3-5), normal (6-8) and validity (9, 10) channels of pixel (v, u)."""
    x = points[v, u, 0]
    y = points[v, u, 1]
    z = points[v, u, 2]
    if np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
        feat[3, v, u] = x * inv_beta
        feat[4, v, u] = y * inv_beta
        feat[5, v, u] = z * inv_beta
        feat[9, v, u] = 1.0
        a = normals[v, u, 0]
        b = normals[v, u, 1]
        c = normals[v, u, 2]
        if np.isfinite(a) and np.isfinite(b) and np.isfinite(c):
            feat[6, v, u] = a
            feat[7, v, u] = b
            feat[8, v, u] = c
            feat[10, v, u] = 1.0


@njit(cache=True, parallel=True)
def features_nb(lab, points, normals, inv_alpha, inv_beta):
    """Channel planes ``feat`` (11, H, W) of the module docstring from Lab, points, normals."""
    h, w = lab.shape[:2]
    feat = np.zeros((N_FEAT, h, w), dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            feat[0, v, u] = lab[v, u, 0] * inv_alpha
            feat[1, v, u] = lab[v, u, 1] * inv_alpha
            feat[2, v, u] = lab[v, u, 2] * inv_alpha
            _geometry_channels(feat, v, u, points, normals, inv_beta)
    return feat


def features_np(lab, points, normals, inv_alpha, inv_beta):
    """Numpy twin of :func:`features_nb`."""
    inv_alpha = np.float32(inv_alpha)
    inv_beta = np.float32(inv_beta)
    feat = np.zeros((N_FEAT,) + lab.shape[:2], dtype=np.float32)
    feat[0:3] = np.moveaxis(lab * inv_alpha, 2, 0)
    pt = np.all(np.isfinite(points), axis=2)
    nr = pt & np.all(np.isfinite(normals), axis=2)
    feat[3:6] = np.moveaxis(np.where(pt[..., None], points * inv_beta, 0), 2, 0)
    feat[6:9] = np.moveaxis(np.where(nr[..., None], normals, 0), 2, 0)
    feat[9] = pt
    feat[10] = nr
    return feat


@njit(cache=True, parallel=True)
def features_rgb_nb(rgb, lin_lut, M, points, normals, inv_alpha, inv_beta):
    """:func:`features_nb` straight from uint8 sRGB (CIELAB computed on the fly).

    ``lin_lut`` and ``M`` are :data:`shmp.geometry.color.SRGB_LINEAR_LUT` and
    :data:`shmp.geometry.color.LAB_MATRIX`; the Lab values are those of
    :func:`shmp.geometry.color.rgb_to_lab` (the same inlined
    :func:`shmp.geometry.color.lab_of_srgb8`), rounded to float32 before the scaling.
    """
    h, w = rgb.shape[:2]
    feat = np.zeros((N_FEAT, h, w), dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            L, a, b = lab_of_srgb8(lin_lut, M, rgb[v, u, 0], rgb[v, u, 1], rgb[v, u, 2])
            feat[0, v, u] = np.float32(L) * inv_alpha
            feat[1, v, u] = np.float32(a) * inv_alpha
            feat[2, v, u] = np.float32(b) * inv_alpha
            _geometry_channels(feat, v, u, points, normals, inv_beta)
    return feat
