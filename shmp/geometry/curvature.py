"""Principal curvatures, shape index and curvedness (thesis section 3.3.3, eq. 3.1).

Curvature sign convention (used by :func:`principal_curvatures`,
:func:`shape_index` and :func:`curvedness`): normals face the camera and a
principal curvature is **positive where the surface bends away from the
viewer** (convex as seen from the camera: the outside of a sphere or of a
cylinder) and negative where it bends towards the viewer (concave: the inside
of a bowl). With eq. 3.1 of the thesis this gives SI = -1 on the outside of a
sphere, SI = +1 on the inside of a bowl, SI = -1/2 on the outside of a
cylinder, SI = +1/2 inside a trough, and SI = 0 at a symmetric saddle.
(Koenderink's own naming calls SI = +1 a "cap"; his curvatures carry the
opposite sign to ours, so the same formula names the shapes the other way.)
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError, FrameError
from shmp.geometry import _curvature_kernels as _ck
from shmp.geometry import _quadric_kernels as _qk
from shmp.geometry._checks import check_points, check_range_tol, check_window

__all__ = ["principal_curvatures", "shape_index", "curvedness"]


def principal_curvatures(points, normals, window=11, range_tol=0.01, min_points=6, method="weingarten",
                         step=2):
    """Principal curvatures (1/metre) of the surface at every pixel.

    Thesis section 3.3.3: "the principal curvatures (kappa_1, kappa_2),
    kappa_1 > kappa_2 characterize how the surface bends in different
    directions". For each pixel the gated neighbours (as in
    :func:`surface_normals`) are expressed in the tangent frame
    ``(t1, t2)`` of the pixel's normal ``n``, and

    * ``method="weingarten"`` (default, fast): the 2x2 Weingarten map
      ``W`` with ``dn_t ~ W dp_t`` (``dp = q - p``, ``dn = n_q - n_p``
      projected on the tangent plane; neighbours need a normal) is fitted
      by least squares from window sums, and ``(k1, k2)`` are the
      eigenvalues of its symmetric part;
    * ``method="quadric"`` (the accurate reference, about 20 times
      slower): the height ``h = (q - p) . n`` is fitted by least squares
      with ``h = A a^2 + B ab + C b^2 + D a + E b + F``, and ``(k1, k2)``
      are the eigenvalues of ``-I^{-1} II`` (first and second fundamental
      forms of that Monge patch at the pixel).

    Both pass the same analytic tests (plane, sphere, bowl, cylinder, with
    noise and holes) and agree within a few percent on smooth surfaces
    (tested). The Weingarten fit differentiates the PCA normals, which
    already average a window, so it is smoother than the quadric on noisy
    depth and its support is about ``window + normal window`` pixels.

    Sign convention: positive where the surface bends away from the
    viewer (convex: a sphere of radius r seen from outside gives
    ``k1 = k2 = +1/r``), negative where it bends towards the viewer
    (the inside of a bowl gives ``k1 = k2 = -1/r``); a cylinder seen from
    outside gives ``k1 = 1/r, k2 = 0``.

    Parameters
    ----------
    points : ndarray of float, shape (H, W, 3)
    normals : ndarray of float, shape (H, W, 3)
        Camera-facing unit normals (:func:`surface_normals`).
    window : int, default 11
        Odd window side in pixels.
    range_tol : float, default 0.01
        Relative range gate, as for normals.
    min_points : int, default 6
        Fewest gated neighbours for a fit (6 unknowns of the quadric).
    method : {"weingarten", "quadric"}, default "weingarten"
        The normal-field fit or the quadric fit above (numba kernels
        :func:`shmp.geometry._curvature_kernels.curvatures_weingarten_nb` and
        :func:`shmp.geometry._quadric_kernels.curvatures_quadric_nb`).
    step : int, default 2
        ``method="weingarten"`` only: the fit reads every ``step``-th row
        and column of the window (offsets ``-h, -h + step, ...`` with
        ``h = window // 2``; 36 of the 121 pixels of an 11x11 window), about
        three times faster than ``step=1`` at the same extent; 1 reads all.

    Returns
    -------
    k1, k2 : ndarray of float32, shape (H, W)
        ``k1 >= k2``; NaN where the point or normal is missing or the fit
        is degenerate (collinear neighbours).

    Raises
    ------
    FrameError
        If the arrays are not float HxWx3 of the same shape.
    ConfigError
        If a parameter is out of range.
    """
    p = check_points(points)
    n = check_points(normals, "normals")
    if p.shape != n.shape:
        raise FrameError(None, f"points {p.shape} and normals {n.shape} differ in shape")
    half = check_window(window)
    range_tol = check_range_tol(range_tol)
    if not isinstance(min_points, (int, np.integer)) or min_points < 6:
        raise ConfigError(f"min_points must be an integer >= 6, got {min_points!r}")
    if method not in ("weingarten", "quadric"):
        raise ConfigError(f"method must be 'weingarten' or 'quadric', got {method!r}")
    if not isinstance(step, (int, np.integer)) or not 1 <= step <= half:
        raise ConfigError(f"step must be an integer in [1, window // 2], got {step!r}")
    if method == "weingarten":
        return _ck.curvatures_weingarten_nb(p, n, half, range_tol, int(min_points), int(step))
    return _qk.curvatures_quadric_nb(p, n, half, range_tol, int(min_points))


def shape_index(k1, k2):
    """Koenderink's shape index, eq. 3.1 of the thesis.

    ``SI = -(2 / pi) arctan((k1 + k2) / (k1 - k2))``, computed as
    ``-(2 / pi) arctan2(k1 + k2, k1 - k2)`` which equals it for
    ``k1 > k2`` and gives its limit at umbilics (``k1 == k2``):
    ``-sign(k1 + k2)``, and 0 for a plane (``k1 = k2 = 0``).

    With the sign convention of :func:`principal_curvatures`: -1 outside a
    sphere (convex), +1 inside a bowl (concave), -1/2 outside a cylinder,
    +1/2 inside a trough, 0 at a symmetric saddle.

    Parameters
    ----------
    k1, k2 : array_like of float
        Principal curvatures with ``k1 >= k2`` (NaN propagates).

    Returns
    -------
    ndarray of float32 in [-1, 1]

    Raises
    ------
    ConfigError
        If shapes differ or ``k1 < k2`` somewhere.
    """
    k1, k2 = _check_k(k1, k2)
    return (-(2.0 / np.pi) * np.arctan2(k1 + k2, k1 - k2) + 0.0).astype(np.float32)  # no -0


def curvedness(k1, k2):
    """Koenderink's curvedness, eq. 3.1 of the thesis: ``sqrt((k1^2 + k2^2) / 2)``.

    Parameters
    ----------
    k1, k2 : array_like of float
        Principal curvatures (1/m), ``k1 >= k2``.

    Returns
    -------
    ndarray of float32, 1/m, >= 0 (NaN propagates)

    Raises
    ------
    ConfigError
        If shapes differ or ``k1 < k2`` somewhere.
    """
    k1, k2 = _check_k(k1, k2)
    return np.sqrt((k1 * k1 + k2 * k2) / 2.0).astype(np.float32)


def _check_k(k1, k2):
    k1 = np.asarray(k1, dtype=np.float64)
    k2 = np.asarray(k2, dtype=np.float64)
    if k1.shape != k2.shape:
        raise ConfigError(f"k1 {k1.shape} and k2 {k2.shape} differ in shape")
    with np.errstate(invalid="ignore"):
        bad = k1 < k2 - 1e-6 * (np.abs(k1) + np.abs(k2))
    if np.any(bad):
        raise ConfigError("principal curvatures must satisfy k1 >= k2")
    return k1, k2
