"""Surface normals by PCA over a window, facing the camera (thesis section 3.3.2)."""

from __future__ import annotations

import cv2
import numpy as np

from shmp.core.errors import ConfigError
from shmp.geometry import _normal_kernels as _nk
from shmp.geometry._checks import check_points, check_range_tol, check_window

__all__ = ["surface_normals"]


def surface_normals(points, window=11, range_tol=0.01, min_points=3, method="pca"):
    """Unit surface normals by PCA over a window, facing the camera.

    Thesis section 3.3.2. For each pixel, the neighbours in a
    ``window x window`` patch whose range ``|q|`` is within ``range_tol``
    times the centre's range (the gating of the authors' code, which keeps
    a window from straddling a depth discontinuity) are collected; with at
    least ``min_points`` of them, the normal is the eigenvector of the
    smallest eigenvalue of their covariance, oriented so that ``n . p < 0``.

    Parameters
    ----------
    points : ndarray of float, shape (H, W, 3)
        From :func:`backproject`; NaN where unknown.
    window : int, default 11
        Odd window side in pixels.
    range_tol : float, default 0.01
        Relative range gate (1 %). ``method="box"`` ignores it.
    min_points : int, default 3
        Fewest gated neighbours (centre included) for a normal.
    method : {"pca", "box"}, default "pca"
        ``"pca"``: the gated PCA above (numba kernel). ``"box"``: covariance
        filtering with box filters over all finite neighbours (no range
        gate): faster, equal to ``"pca"`` away from depth discontinuities
        (tested), but it smears normals across them.

    Returns
    -------
    normals : ndarray of float32, shape (H, W, 3)
        Unit vectors with ``n . p < 0``; NaN where the point is missing,
        fewer than ``min_points`` neighbours pass the gate, or the patch is
        degenerate.

    Raises
    ------
    FrameError
        If ``points`` is not a float HxWx3 array.
    ConfigError
        If a parameter is out of range.
    """
    p = check_points(points)
    half = check_window(window)
    range_tol = check_range_tol(range_tol)
    if not isinstance(min_points, (int, np.integer)) or min_points < 3:
        raise ConfigError(f"min_points must be an integer >= 3, got {min_points!r}")
    if method == "pca":
        return _nk.normals_pca_nb(p, half, range_tol, int(min_points))
    if method == "box":
        n, s, ss = _box_moments(p, window)
        return _nk.normals_from_moments_nb(n, s, ss, p, float(min_points))
    raise ConfigError(f"method must be 'pca' or 'box', got {method!r}")


def _box_moments(p, window):
    """Window count and moments of all finite points by box filters (no range gate).

    Moments are taken about the image's mean point for precision. Returns
    ``n`` (H, W), the sums ``s`` (3, H, W) and the products ``ss`` (6, H, W)
    (pairs :data:`~shmp.geometry._normal_kernels.MOMENT_PAIRS`), float64:
    the input of :func:`~shmp.geometry._normal_kernels.normals_from_moments_nb`
    and of its numpy twin.
    """

    valid = np.isfinite(p[..., 0])
    ref = np.nanmean(p.reshape(-1, 3), axis=0) if valid.any() else np.zeros(3)
    q = np.where(valid[..., None], p - ref, 0.0).astype(np.float64)

    def box(a):
        return cv2.boxFilter(a, -1, (window, window), normalize=False, borderType=cv2.BORDER_CONSTANT)

    n = box(valid.astype(np.float64))
    s = np.stack([box(q[..., i]) for i in range(3)])
    ss = np.stack([box(q[..., i] * q[..., j]) for i, j in _nk.MOMENT_PAIRS])
    return n, s, ss
