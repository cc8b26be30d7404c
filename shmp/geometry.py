"""Geometry stage: depth clean-up, 3D points, normals, curvature and appearance maps.

Pure functions, arrays in and arrays out (thesis sections 2.4, 2.7.1 and 3.3).
Conventions: depth in metres with NaN for missing; 3D points in the camera
frame (x right, y down, z forward), metres; images are HxW[xC] float32.

Pipeline of a frame::

    filled, measured = clean_depth(frame.depth)
    points = backproject(filled, frame.intrinsics)
    normals = surface_normals(points)
    k1, k2 = principal_curvatures(points, normals)
    maps = raw_feature_maps(frame)          # what HMP codes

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
from scipy import ndimage

from shmp import _geometry_kernels as _gk
from shmp.data.frame import Frame, Intrinsics
from shmp.errors import ConfigError, FrameError

__all__ = [
    "clean_depth",
    "backproject",
    "surface_normals",
    "principal_curvatures",
    "shape_index",
    "curvedness",
    "hog_depth",
    "rgb_to_gray",
    "rgb_to_lab",
    "raw_feature_maps",
    "RAW_FEATURE_KINDS",
    "RAW_FEATURE_CHANNELS",
    "CURVATURE_SCALE",
]

#: The raw per-pixel features of thesis section 2.7.1, in the thesis's order.
RAW_FEATURE_KINDS = ("rgb", "gray", "depth", "normal", "curvature")
#: Number of channels of each raw feature map.
RAW_FEATURE_CHANNELS = {"rgb": 3, "gray": 1, "depth": 1, "normal": 3, "curvature": 2}
#: Length (metres) that turns a curvature (1/m) into the dimensionless
#: ``tanh(k * CURVATURE_SCALE)`` of the ``curvature`` raw map: a radius of
#: 1 cm maps to tanh(1) = 0.76, 5 cm to 0.20, a plane to 0.
CURVATURE_SCALE = 0.01


# --------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------
def _check_depth(depth, name="depth"):
    if not isinstance(depth, np.ndarray) or depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise FrameError(None, f"{name} must be a float HxW array in metres, got {_desc(depth)}")
    if np.any(np.isinf(depth)) or np.any(depth[np.isfinite(depth)] <= 0):
        raise FrameError(None, f"{name} must be positive metres with NaN for missing (found <= 0 or inf)")
    return np.ascontiguousarray(depth, dtype=np.float32)


def _check_points(points, name="points"):
    if not isinstance(points, np.ndarray) or points.ndim != 3 or points.shape[2] != 3 \
            or not np.issubdtype(points.dtype, np.floating):
        raise FrameError(None, f"{name} must be a float HxWx3 array, got {_desc(points)}")
    return np.ascontiguousarray(points, dtype=np.float32)


def _check_window(window, name="window"):
    if not isinstance(window, (int, np.integer)) or window < 3 or window % 2 == 0:
        raise ConfigError(f"{name} must be an odd integer >= 3, got {window!r}")
    return int(window) // 2


def _check_rgb(rgb):
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise FrameError(None, f"rgb must be an HxWx3 array, got {_desc(rgb)}")
    if rgb.dtype == np.uint8:
        return rgb.astype(np.float32) / np.float32(255.0)
    if np.issubdtype(rgb.dtype, np.floating):
        if rgb.size and (np.nanmin(rgb) < 0 or np.nanmax(rgb) > 1):
            raise FrameError(None, "a float rgb image must lie in [0, 1]")
        return rgb.astype(np.float32, copy=False)
    raise FrameError(None, f"rgb must be uint8 or float in [0, 1], got {rgb.dtype}")


def _desc(a):
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__


# --------------------------------------------------------------------------
# depth
# --------------------------------------------------------------------------
def clean_depth(depth, max_gap=8, edge_threshold=0.02, smooth_sigma=1.0):
    """Fill small holes and smooth a depth map without crossing discontinuities.

    Thesis section 3.3.1: "we first apply smoothing and interpolation
    operators to reduce noise and missing depth values".

    Parameters
    ----------
    depth : ndarray of float, shape (H, W)
        Metres, NaN where the sensor gave no reading.
    max_gap : int, default 8
        A missing pixel is interpolated along its row (column) only from the
        nearest measured pixels at most ``max_gap`` pixels away on both
        sides, so holes up to ``2 * max_gap - 1`` pixels across are filled.
    edge_threshold : float, default 0.02
        Metres. Two readings further apart than this are on different
        surfaces: a hole between them is not interpolated, and smoothing
        never averages them. 2 cm is above the Primesense noise at 1.4 m
        (about 1 cm) and below the step between a tool and the board.
    smooth_sigma : float, default 1.0
        Standard deviation (pixels) of the Gaussian smoothing, window
        ``2 ceil(2 sigma) + 1``; 0 disables smoothing.

    Returns
    -------
    filled : ndarray of float32, shape (H, W)
        Smoothed and interpolated depth; holes that cannot be filled (too
        wide, on a discontinuity, or touching the border on one side) stay
        NaN.
    measured : ndarray of bool, shape (H, W)
        True where the sensor gave a reading (``isfinite(depth)``).

    Raises
    ------
    FrameError
        If ``depth`` is not a float HxW array of positive metres / NaN.
    ConfigError
        If a parameter is out of range.

    Notes
    -----
    Interpolation first (rows and columns, averaged, see
    :func:`shmp._geometry_kernels.fill_holes_nb`), then a Gaussian whose
    neighbours are gated by ``edge_threshold`` from the centre's value.
    """
    d = _check_depth(depth)
    if not isinstance(max_gap, (int, np.integer)) or max_gap < 0:
        raise ConfigError(f"max_gap must be a non-negative integer, got {max_gap!r}")
    if not (edge_threshold > 0):
        raise ConfigError(f"edge_threshold must be positive metres, got {edge_threshold!r}")
    if not (smooth_sigma >= 0):
        raise ConfigError(f"smooth_sigma must be >= 0, got {smooth_sigma!r}")
    measured = np.isfinite(d)
    filled = _gk.fill_holes_nb(d, int(max_gap), float(edge_threshold)) if max_gap > 0 else d.copy()
    if smooth_sigma > 0:
        radius = int(np.ceil(2.0 * smooth_sigma))
        filled = _gk.smooth_depth_nb(filled, radius, float(smooth_sigma), float(edge_threshold))
    return filled.astype(np.float32, copy=False), measured


def backproject(depth, intrinsics):
    """3D points of a depth map in the camera frame.

    ``X = (u - cx) Z / fx``, ``Y = (v - cy) Z / fy``, ``Z = depth`` with
    0-based column ``u`` and row ``v`` (thesis section 3.3.2).

    Parameters
    ----------
    depth : ndarray of float, shape (H, W)
        Metres, NaN where missing.
    intrinsics : Intrinsics

    Returns
    -------
    points : ndarray of float32, shape (H, W, 3)
        Camera frame (x right, y down, z forward), metres; NaN where depth
        is missing.

    Raises
    ------
    FrameError
        If ``depth`` is not a float HxW array.
    ConfigError
        If ``intrinsics`` is not an :class:`~shmp.data.frame.Intrinsics`.
    """
    d = _check_depth(depth)
    if not isinstance(intrinsics, Intrinsics):
        raise ConfigError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    h, w = d.shape
    u = (np.arange(w, dtype=np.float32) - np.float32(intrinsics.cx)) / np.float32(intrinsics.fx)
    v = (np.arange(h, dtype=np.float32) - np.float32(intrinsics.cy)) / np.float32(intrinsics.fy)
    pts = np.empty((h, w, 3), dtype=np.float32)
    pts[..., 0] = u[None, :] * d
    pts[..., 1] = v[:, None] * d
    pts[..., 2] = d
    return pts


# --------------------------------------------------------------------------
# normals and curvature
# --------------------------------------------------------------------------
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
    p = _check_points(points)
    half = _check_window(window)
    if not (range_tol > 0):
        raise ConfigError(f"range_tol must be positive, got {range_tol!r}")
    if not isinstance(min_points, (int, np.integer)) or min_points < 3:
        raise ConfigError(f"min_points must be an integer >= 3, got {min_points!r}")
    if method == "pca":
        return _gk.normals_pca_nb(p, half, float(range_tol), int(min_points))
    if method == "box":
        return _normals_box(p, window, int(min_points))
    raise ConfigError(f"method must be 'pca' or 'box', got {method!r}")


def _normals_box(p, window, min_points, use_numba=True):
    """Normals from box-filtered moments (covariance filtering), no range gate.

    Moments are taken about the image's mean point for precision; the
    per-pixel eigenvectors come from the closed-form numba kernel, or from
    ``np.linalg.eigh`` with ``use_numba=False`` (the reference).
    """
    import cv2

    valid = np.isfinite(p[..., 0])
    ref = np.nanmean(p.reshape(-1, 3), axis=0) if valid.any() else np.zeros(3)
    q = np.where(valid[..., None], p - ref, 0.0).astype(np.float64)

    def box(a):
        return cv2.boxFilter(a, -1, (window, window), normalize=False, borderType=cv2.BORDER_CONSTANT)

    n = box(valid.astype(np.float64))
    s = np.stack([box(q[..., i]) for i in range(3)])
    pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    ss = np.stack([box(q[..., i] * q[..., j]) for i, j in pairs])
    if use_numba:
        return _gk.normals_from_moments_nb(n, s, ss, p, float(min_points))
    ok = valid & (n >= min_points)
    out = np.full(p.shape, np.nan, dtype=np.float32)
    if not ok.any():
        return out
    nn = n[ok]
    mu = s[:, ok].T / nn[:, None]
    cov = np.empty((len(nn), 3, 3))
    for (i, j), m in zip(pairs, ss):
        c = m[ok] / nn - mu[:, i] * mu[:, j]
        cov[:, i, j] = c
        cov[:, j, i] = c
    evals, evecs = np.linalg.eigh(cov)
    nrm = evecs[:, :, 0]
    nrm[np.sum(nrm * p[ok], axis=1) > 0] *= -1
    nrm[~(evals[:, -1] > 0)] = np.nan
    out[ok] = nrm
    return out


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
        :func:`shmp._geometry_kernels.curvatures_weingarten_nb` and
        :func:`shmp._geometry_kernels.curvatures_quadric_nb`).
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
    p = _check_points(points)
    n = _check_points(normals, "normals")
    if p.shape != n.shape:
        raise FrameError(None, f"points {p.shape} and normals {n.shape} differ in shape")
    half = _check_window(window)
    if not (range_tol > 0):
        raise ConfigError(f"range_tol must be positive, got {range_tol!r}")
    if not isinstance(min_points, (int, np.integer)) or min_points < 6:
        raise ConfigError(f"min_points must be an integer >= 6, got {min_points!r}")
    if method not in ("weingarten", "quadric"):
        raise ConfigError(f"method must be 'weingarten' or 'quadric', got {method!r}")
    if not isinstance(step, (int, np.integer)) or not 1 <= step <= half:
        raise ConfigError(f"step must be an integer in [1, window // 2], got {step!r}")
    if method == "weingarten":
        return _gk.curvatures_weingarten_nb(p, n, half, float(range_tol), int(min_points), int(step))
    return _gk.curvatures_quadric_nb(p, n, half, float(range_tol), int(min_points))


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


def hog_depth(depth, n_orientations=4, cell=8):
    """Dense histogram of depth-gradient orientations (HoG-Depth).

    Thesis section 3.3.1: "we compute gradients on the depth image and
    quantize them into four orientations". Central-difference gradients of
    the depth (metres per pixel) vote with their magnitude into
    ``n_orientations`` unsigned orientation bins over [0, pi) (bin ``b``
    centred at ``b pi / n``, hard assignment); the votes are summed over the
    ``cell x cell`` window centred at each pixel and the histogram is
    L2-normalised (``h / sqrt(|h|^2 + eps^2)``, ``eps = 1e-3`` m/px).

    Parameters
    ----------
    depth : ndarray of float, shape (H, W)
        Metres; NaN pixels contribute no gradient (clean the depth first).
    n_orientations : int, default 4
    cell : int, default 8
        Window side in pixels.

    Returns
    -------
    ndarray of float32, shape (H, W, n_orientations)
        Finite, each pixel's vector of norm < 1.

    Raises
    ------
    FrameError, ConfigError
    """
    import cv2

    d = _check_depth(depth).astype(np.float64)
    if not isinstance(n_orientations, (int, np.integer)) or n_orientations < 1:
        raise ConfigError(f"n_orientations must be a positive integer, got {n_orientations!r}")
    if not isinstance(cell, (int, np.integer)) or cell < 1:
        raise ConfigError(f"cell must be a positive integer, got {cell!r}")
    gy, gx = np.gradient(d)
    gx = np.nan_to_num(gx, nan=0.0)
    gy = np.nan_to_num(gy, nan=0.0)
    mag = np.hypot(gx, gy)
    ang = np.mod(np.arctan2(gy, gx), np.pi)
    b = np.floor(ang / (np.pi / n_orientations) + 0.5).astype(np.int64) % n_orientations
    out = np.empty(d.shape + (n_orientations,), dtype=np.float64)
    for k in range(n_orientations):
        out[..., k] = cv2.boxFilter(np.where(b == k, mag, 0.0), -1, (cell, cell), normalize=False,
                                    borderType=cv2.BORDER_CONSTANT)
    norm = np.sqrt(np.sum(out * out, axis=2, keepdims=True) + 1e-6)
    return (out / norm).astype(np.float32)


# --------------------------------------------------------------------------
# appearance
# --------------------------------------------------------------------------
_GRAY_WEIGHTS = np.array([0.2125, 0.7154, 0.0721], dtype=np.float32)


def rgb_to_gray(rgb):
    """Luminance in [0, 1]: ``0.2125 R + 0.7154 G + 0.0721 B`` (as skimage.color.rgb2gray).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3)
        uint8, or float in [0, 1].

    Returns
    -------
    ndarray of float32, shape (H, W)

    Raises
    ------
    FrameError
    """
    x = _check_rgb(rgb)
    return (x @ _GRAY_WEIGHTS).astype(np.float32)


_LIN_LUT = _gk.srgb_linear_np(np.arange(256) / 255.0)


def rgb_to_lab(rgb):
    """CIELAB (D65, 2-degree observer) of an sRGB image, as skimage.color.rgb2lab.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3)
        uint8, or float in [0, 1].

    Returns
    -------
    ndarray of float32, shape (H, W, 3)
        L in [0, 100], a and b roughly in [-128, 127].

    Raises
    ------
    FrameError
    """
    if isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3:
        return _gk.lab_from_linear_nb(_LIN_LUT, np.ascontiguousarray(rgb), _gk.LAB_MATRIX)
    return _gk.lab_from_linear_np(_gk.srgb_linear_np(_check_rgb(rgb)))


# --------------------------------------------------------------------------
# raw feature maps for HMP
# --------------------------------------------------------------------------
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
        iv, iu = _gk.nearest_valid_nb(~bad)  # exact Euclidean nearest, as scipy's EDT indices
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
    kinds : sequence of str, default :data:`RAW_FEATURE_KINDS`
        Any of ``"rgb", "gray", "depth", "normal", "curvature"``.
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

        A frame without any valid depth gets depth 0, normals (0, 0, -1)
        and curvature 0.

    Raises
    ------
    FrameError
        If ``frame`` is not a :class:`~shmp.data.frame.Frame`, or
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
    need_geo = any(k in ("depth", "normal", "curvature") for k in kinds)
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
        points = _check_points(points)
        if points.shape[:2] != frame.shape:
            raise FrameError(None, f"points {points.shape} do not match the frame {frame.shape}")
        filled = points[..., 2]  # backproject keeps Z = the cleaned depth
    if normals is not None:
        normals = _check_points(normals, "normals")
        if normals.shape != points.shape:
            raise FrameError(None, f"normals {normals.shape} do not match points {points.shape}")
    cache = []
    if "depth" in kinds:
        out["depth"] = _fill_nearest(filled[..., None], 0.0, cache)
    if ("normal" in kinds or "curvature" in kinds) and normals is None:
        normals = surface_normals(points, window=normal_window)
    if "normal" in kinds:
        out["normal"] = _fill_nearest(normals, (0.0, 0.0, -1.0), cache)
    if "curvature" in kinds:
        k1, k2 = principal_curvatures(points, normals, window=curvature_window)
        c = np.empty(k1.shape + (2,), dtype=np.float32)
        c[..., 0] = np.tanh(k1 * np.float32(curvature_scale))
        c[..., 1] = np.tanh(k2 * np.float32(curvature_scale))
        out["curvature"] = _fill_nearest(c, 0.0, cache)
    return {k: np.ascontiguousarray(out[k], dtype=np.float32) for k in kinds}
