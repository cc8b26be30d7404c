"""Numba kernels of :mod:`shmp.geometry.roi`, each with its numpy twin (the tests' reference).

:func:`box_sum_nb` sums a map over square windows (the smoothed height,
the opening and the dilation of the region); :func:`ransac_counts_nb` scores RANSAC draws (inliers per candidate plane);
:func:`roi_pass_nb` makes the one pass over the full-resolution points that
the region of interest needs: each pixel's signed distance to the support
plane, whether its foot lies inside the plane's convex hull, and whether its
colour is an outlier of the support's colour model.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "BOX",
    "COLOUR",
    "GEOMETRY",
    "box_sum_nb",
    "box_sum_np",
    "ransac_counts_nb",
    "ransac_counts_np",
    "roi_pass_nb",
    "roi_pass_np",
]

#: bits of :func:`roi_pass_nb`'s code map
GEOMETRY, COLOUR, BOX = 1, 2, 4


@njit(cache=True)
def ransac_counts_nb(S, N, d, tol):
    """Inliers of each plane ``N[j] . p + d[j]``: ``counts[j] = #{i : |S[i] . N[j] + d[j]| < tol}``."""
    m = N.shape[0]
    counts = np.zeros(m, np.int64)
    for j in range(m):
        a, b, c, e = N[j, 0], N[j, 1], N[j, 2], d[j]
        k = 0
        for i in range(S.shape[0]):
            r = S[i, 0] * a + S[i, 1] * b + S[i, 2] * c + e
            if -tol < r < tol:
                k += 1
        counts[j] = k
    return counts


def ransac_counts_np(S, N, d, tol):
    """numpy twin of :func:`ransac_counts_nb`."""
    return (np.abs(S @ N.T + d) < tol).sum(axis=0).astype(np.int64)


@njit(cache=True)
def roi_pass_nb(pts, n, offset, height, max_height, low, basis, eq, rgb, mu, ci, colour_tol):
    """One pass over the points: plane distance and the region's candidate bits.

    Parameters
    ----------
    pts : (H, W, 3) float32
    n, offset : (3,) float64, float
        The plane ``n . p + offset`` (signed distance, positive towards the camera).
    height, max_height : float
        A valid pixel between them above the plane, over the hull, gets :data:`GEOMETRY`.
    low : float
        Lowest distance (negative: below the plane) at which a pixel may get :data:`COLOUR`.
    basis : (3, 2) float64
        Plane coordinates of a foot.
    eq : (F, 3) float64
        Hull facets, ``eq[f, :2] . x + eq[f, 2] <= 0`` inside.
    rgb : (H, W, 3) uint8 or (0, 0, 3) uint8
        No colour test when empty.
    mu, ci : (3,) and (3, 3) float64
        The support's colour mean and inverse covariance (RGB, 0-255).
    colour_tol : float
        Squared Mahalanobis distance above which a colour is an outlier.

    Returns
    -------
    dist : (H, W) float32
        NaN where the point is missing.
    code : (H, W) uint8
        :data:`BOX` (over the hull and between ``low`` and ``max_height``),
        :data:`GEOMETRY`, :data:`COLOUR`, or'ed.
    """
    H, W = pts.shape[0], pts.shape[1]
    dist = np.empty((H, W), np.float32)
    code = np.zeros((H, W), np.uint8)
    use_rgb = rgb.shape[0] == H
    for y in range(H):
        for x in range(W):
            px, py, pz = pts[y, x, 0], pts[y, x, 1], pts[y, x, 2]
            r = px * n[0] + py * n[1] + pz * n[2] + offset
            dist[y, x] = r
            if not (low < r < max_height):  # also NaN
                continue
            fa = px * basis[0, 0] + py * basis[1, 0] + pz * basis[2, 0]
            fb = px * basis[0, 1] + py * basis[1, 1] + pz * basis[2, 1]
            inside = True
            for f in range(eq.shape[0]):
                if fa * eq[f, 0] + fb * eq[f, 1] + eq[f, 2] > 1e-6:
                    inside = False
                    break
            if not inside:
                continue
            c = BOX
            if r > height:
                c |= GEOMETRY
            if use_rgb:
                u0 = rgb[y, x, 0] - mu[0]
                u1 = rgb[y, x, 1] - mu[1]
                u2 = rgb[y, x, 2] - mu[2]
                m2 = (u0 * (ci[0, 0] * u0 + ci[0, 1] * u1 + ci[0, 2] * u2)
                      + u1 * (ci[1, 0] * u0 + ci[1, 1] * u1 + ci[1, 2] * u2)
                      + u2 * (ci[2, 0] * u0 + ci[2, 1] * u1 + ci[2, 2] * u2))
                if m2 > colour_tol:
                    c |= COLOUR
            code[y, x] = c
    return dist, code


def roi_pass_np(pts, n, offset, height, max_height, low, basis, eq, rgb, mu, ci, colour_tol):
    """numpy twin of :func:`roi_pass_nb`."""
    P = pts.astype(np.float64)
    r = P @ n + offset
    box = (r > low) & (r < max_height)
    feet = P @ basis
    box &= np.all(feet @ eq[:, :2].T + eq[:, 2] <= 1e-6, axis=-1)
    code = np.where(box, BOX, 0).astype(np.uint8)
    code[box & (r > height)] |= GEOMETRY
    if rgb.shape[0] == pts.shape[0]:
        u = rgb.astype(np.float64) - mu
        m2 = np.einsum("...i,ij,...j->...", u, ci, u)
        code[box & (m2 > colour_tol)] |= COLOUR
    return r.astype(np.float32), code


@njit(cache=True)
def box_sum_nb(a, r):
    """Sum of ``a`` (H, W) float32 over the ``(2 r + 1)``-square around each pixel (zero outside), float32.

    Separable, in row order: a running sum of rows (float64, exact for
    counts), then a running sum along each row.
    """
    H, W = a.shape
    acc = np.zeros(W, np.float64)
    for y in range(min(r, H)):
        for x in range(W):
            acc[x] += a[y, x]
    out = np.empty((H, W), np.float32)
    for y in range(H):
        if y + r < H:
            for x in range(W):
                acc[x] += a[y + r, x]
        if y - r - 1 >= 0:
            for x in range(W):
                acc[x] -= a[y - r - 1, x]
        s = 0.0
        for x in range(min(r, W)):
            s += acc[x]
        for x in range(W):
            if x + r < W:
                s += acc[x + r]
            if x - r - 1 >= 0:
                s -= acc[x - r - 1]
            out[y, x] = s
    return out


def box_sum_np(a, r):
    """numpy twin of :func:`box_sum_nb` (cumulative sums of the zero-padded map)."""
    H, W = a.shape
    c = np.zeros((H + 2 * r + 1, W + 2 * r + 1))
    c[r + 1:r + 1 + H, r + 1:r + 1 + W] = a
    c = c.cumsum(axis=0).cumsum(axis=1)
    k = 2 * r + 1
    return (c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]).astype(np.float32)
