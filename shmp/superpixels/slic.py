"""RGB-D SLIC superpixels (eq. 2.1 of the thesis, section 2.3).

:func:`rgbd_slic` over-segments an RGB-D frame into about ``n_segments``
compact segments that follow colour, depth and normal boundaries;
:func:`slic_features` builds the per-pixel channel planes its kernels read.
"""

from __future__ import annotations

import numba
import numpy as np

from shmp.core.errors import ConfigError, FrameError
from shmp.core.lifetime import check_n_jobs
from shmp.core.runtime import numba_threads
from shmp.geometry.color import LAB_MATRIX, SRGB_LINEAR_LUT, rgb_to_lab
from shmp.io.frame import Intrinsics
from shmp.superpixels import _kernels as _sk

__all__ = ["REFERENCE_SHAPE", "rgbd_slic", "segments_for_shape", "slic_features"]

#: The frame size (H, W) of the UMD frames, at which the thesis's "about 300
#: segments" holds.
REFERENCE_SHAPE = (480, 640)


def segments_for_shape(shape, n_segments: int = 300, reference_shape=REFERENCE_SHAPE) -> int:
    """Segment count that gives a frame of ``shape`` the superpixel size of the reference frame.

    The thesis segments 640x480 frames into about 300 superpixels (section
    2.7.1), cells of about ``S = sqrt(640 * 480 / 300) = 32`` pixels. HMP's
    patches and pooling grids are in pixels, so a superpixel's pooled codes
    mean the same thing only at the same superpixel size in pixels: a
    120x160 crop of a frame must get about ``300 * 120 * 160 / (640 * 480)``
    = 19 segments, not 300. This returns
    ``round(n_segments * H * W / (H_ref * W_ref))``, at least 1.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)`` (or ``(H, W, C)``) of the frame.
    n_segments : int, default 300
        Segments of a frame of ``reference_shape``.
    reference_shape : tuple of int or None, default (480, 640)
        None returns ``n_segments`` unchanged (one count for every size).

    Returns
    -------
    int

    Raises
    ------
    ConfigError
        For a non-positive ``n_segments`` or a malformed ``reference_shape``.

    Examples
    --------
    >>> segments_for_shape((480, 640))
    300
    >>> segments_for_shape((120, 160))
    19
    """
    if not isinstance(n_segments, (int, np.integer)) or isinstance(n_segments, bool) or n_segments < 1:
        raise ConfigError(f"n_segments must be a positive integer, got {n_segments!r}")
    if reference_shape is None:
        return int(n_segments)
    try:
        rh, rw = (int(v) for v in reference_shape)
    except (TypeError, ValueError):
        raise ConfigError(f"reference_shape must be (H, W) or None, got {reference_shape!r}") from None
    if rh < 1 or rw < 1:
        raise ConfigError(f"reference_shape must be positive, got {reference_shape!r}")
    h, w = int(shape[0]), int(shape[1])
    return max(1, round(int(n_segments) * h * w / (rh * rw)))

_PRIMESENSE_F = Intrinsics.primesense().fx  # 570.3 px, when the points give none


def _desc(a):
    """``"float32 array of shape (4, 4, 3)"`` or the type name, for error messages."""
    if isinstance(a, np.ndarray):
        return f"{a.dtype} array of shape {a.shape}"
    return type(a).__name__


def _pixel_focal(points, intrinsics):
    """(fx, fy) in pixels: from ``intrinsics``, else read off the points themselves.

    ``X / Z = (u - cx) / fx`` is linear in ``u`` with slope ``1 / fx`` on
    every surface, so the median difference of ``X / Z`` between horizontal
    neighbours recovers ``fx`` exactly (likewise ``fy``). Without any
    neighbouring pair, the Primesense 570.3 px.
    """
    if intrinsics is not None:
        return float(intrinsics.fx), float(intrinsics.fy)
    step = max(1, min(points.shape[:2]) // 16)  # a subsample of rows / columns suffices
    with np.errstate(invalid="ignore", divide="ignore"):
        r = points[::step, :, 0] / points[::step, :, 2]
        s = points[:, ::step, 1] / points[:, ::step, 2]
        dx = np.diff(r, axis=1)
        dy = np.diff(s, axis=0)
    dx = dx[np.isfinite(dx)]
    dy = dy[np.isfinite(dy)]
    fx = 1.0 / np.median(dx) if dx.size and np.median(dx) > 0 else _PRIMESENSE_F
    fy = 1.0 / np.median(dy) if dy.size and np.median(dy) > 0 else _PRIMESENSE_F
    return float(fx), float(fy)


def slic_features(rgb, points, normals, alpha=1.0, beta=0.05, lab=None):
    """Per-pixel channel planes of eq. 2.1, float32 (11, H, W).

    ``[L, a, b] / alpha, [x, y, z] / beta, [nx, ny, nz], has_point,
    has_normal``: the point (normal) channels are 0 and the flag 0.0 where
    ``points`` (``normals`` or ``points``) is not finite. ``lab`` may pass
    a precomputed :func:`shmp.geometry.color.rgb_to_lab` of ``rgb``; without it a
    uint8 ``rgb`` is converted inside the feature kernel (the same Lab
    values, bit for bit).
    """
    inv_a, inv_b = np.float32(1.0 / alpha), np.float32(1.0 / beta)
    if lab is None and isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8:
        return _sk.features_rgb_nb(np.ascontiguousarray(rgb), SRGB_LINEAR_LUT, LAB_MATRIX,
                                   np.ascontiguousarray(points, dtype=np.float32),
                                   np.ascontiguousarray(normals, dtype=np.float32), inv_a, inv_b)
    if lab is None:
        lab = rgb_to_lab(rgb)
    return _sk.features_nb(np.ascontiguousarray(lab, dtype=np.float32),
                           np.ascontiguousarray(points, dtype=np.float32),
                           np.ascontiguousarray(normals, dtype=np.float32),
                           inv_a, inv_b)


def _grid_centres(feat, n_segments, gamma):
    """Regular grid seeds moved to the lowest-gradient pixel of their 3x3 neighbourhood.

    The gradient is ``|f(u+1) - f(u-1)|^2 + |f(v+1) - f(v-1)|^2`` of the
    scaled vector ``(c / alpha, x / beta, n / gamma)``, parts missing on
    either side left out. Returns seed rows, columns, the grid step ``S``
    and the initial labels (the grid cell of each pixel).
    """
    h, w = feat.shape[1:]
    step0 = np.sqrt(h * w / n_segments)
    ny = max(1, round(h / step0))
    nx = max(1, round(w / step0))
    sy, sx = h / ny, w / nx
    vs = np.minimum((np.arange(ny) + 0.5) * sy, h - 1).astype(np.int64)
    us = np.minimum((np.arange(nx) + 0.5) * sx, w - 1).astype(np.int64)
    V, U = np.meshgrid(vs, us, indexing="ij")
    V = V.ravel()
    U = U.ravel()
    best_v, best_u = _sk.move_seeds_nb(feat, V, U, float(1.0 / gamma))
    step = float(max(sy, sx))
    init_labels = (np.minimum((np.arange(h) / sy).astype(np.int64), ny - 1)[:, None] * nx
                   + np.minimum((np.arange(w) / sx).astype(np.int64), nx - 1)[None, :]).astype(np.int32)
    return best_v, best_u, step, init_labels


def _set_pixel_size(cen, mpp):
    """Columns 13, 14: ``z_k / (f beta)``, the median depth standing in for a centre without points."""
    zz = np.where(cen[:, 11] > 0, cen[:, 5], mpp[2])
    cen[:, 13] = zz * mpp[0]
    cen[:, 14] = zz * mpp[1]


def _centres_from_pixels(feat, vs, us, mpp):
    cen = np.zeros((len(vs), _sk.N_CEN), dtype=np.float32)
    f = feat[:, vs, us].T
    cen[:, 0:9] = f[:, 0:9]
    cen[:, 9] = us
    cen[:, 10] = vs
    cen[:, 11] = f[:, 9]
    cen[:, 12] = f[:, 10]
    _set_pixel_size(cen, mpp)
    return cen


def _centres_from_sums(acc, cen_old, mpp):
    """Update step: each centre becomes the mean of its pixels (:func:`_kernels.update_centres_nb`)."""
    return _sk.update_centres_nb(acc, cen_old, np.asarray(mpp, dtype=np.float32))


def rgbd_slic(rgb, points, normals, n_segments=300, alpha=1.0, beta=0.05, gamma=0.125,
              n_iter=10, enforce_connectivity=True, min_size_factor=0.25, *,
              sigma=2.0, intrinsics=None, lab=None, n_threads=None):
    """RGB-D SLIC superpixels: SLIC on 3D position, CIELAB colour and normal (eq. 2.1).

    Each pixel is ``f = (x, c, n)`` (3D position in metres, CIELAB colour,
    unit normal) and clusters are formed with the distance of eq. 2.1 of
    the thesis,

    ``D = sqrt((d_c / alpha)^2 + (d_s / beta)^2 + (d_n / gamma)^2)``,

    ``d_c`` the Euclidean colour distance, ``d_s`` the Euclidean 3D
    distance and ``d_n`` the angle between normals (thesis section 2.3,
    after Achanta et al.'s SLIC).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3)
        uint8, or float in [0, 1]; converted to CIELAB (L in 0..100).
    points : ndarray of float, shape (H, W, 3)
        Camera-frame points in metres (:func:`shmp.geometry.backproject`),
        NaN where depth is missing.
    normals : ndarray of float, shape (H, W, 3)
        Unit normals (:func:`shmp.geometry.surface_normals`), NaN where
        unknown.
    n_segments : int, default 300
        Approximate number of segments (the seed grid is the closest to
        ``n_segments`` square cells of side ``S = sqrt(H W / n_segments)``).
    alpha : float, default 1.0
        Colour scale in CIELAB units (L 0..100, a and b about -128..127):
        a colour difference of ``alpha`` costs as much as ``beta`` metres or
        ``gamma`` radians.
    beta : float, default 0.05
        Spatial scale in metres (5 cm).
    gamma : float, default 0.125
        Normal-angle scale in radians (0.125 rad = 7.2 degrees).
    n_iter : int, default 10
        Fixed number of assignment / update iterations.
    enforce_connectivity : bool, default True
        Relabel 4-connected components and merge those smaller than
        ``min_size_factor * H W / K`` pixels into a neighbouring segment.
    min_size_factor : float, default 0.25
    sigma : float, default 2.0
        Standard deviation in pixels of the Gaussian that smooths the
        CIELAB planes before clustering (skimage's ``slic(sigma=...)``;
        radius ``int(3 sigma + 0.5)``, edges replicated). 0 clusters the
        raw colour, for which sensor colour noise fragments the segments
        (Notes).
    intrinsics : Intrinsics, optional
        Only used for the pixel size in metres of pixels without depth
        (below); read off ``points`` when omitted.
    lab : ndarray of float32, shape (H, W, 3), optional
        Precomputed CIELAB of ``rgb``.
    n_threads : int, optional
        Numba threads for the kernels during the call (None or -1: all
        numba threads; more than ``NUMBA_NUM_THREADS`` is capped there);
        the previous setting is restored afterwards.

    Returns
    -------
    labels : ndarray of int32, shape (H, W)
        Segment ids ``0..n-1``, contiguous; every segment 4-connected when
        ``enforce_connectivity``. Deterministic.

    Raises
    ------
    FrameError
        If the arrays have the wrong shapes or dtypes.
    ConfigError
        If a parameter is out of range (``n_threads`` included).

    Notes
    -----
    Algorithm (Achanta et al. 2012, adapted as in section 2.3):

    0. The CIELAB planes are smoothed with a Gaussian of ``sigma`` pixels
       (``sigma = 0``: not at all); points and normals are used as given.
    1. Seeds on a regular grid of step ``S``, each moved to the pixel of its
       3x3 neighbourhood with the lowest gradient of the scaled feature
       vector ``(c / alpha, x / beta, n / gamma)``.
    2. ``n_iter`` times: every pixel joins the centre minimising ``D`` among
       the centres whose ``2S x 2S`` window (``|u - u_k| <= S``,
       ``|v - v_k| <= S``) holds it, then each centre becomes the mean of
       its pixels (colour, 3D position over pixels with depth, normal
       renormalised, image position). The numba kernel is parallel over
       rows: each row scans the centres whose window covers it, with a
       vectorised loop over the window's columns. The per-centre sums of
       the update are kept up to date: added up over all pixels in the
       first iteration, then each iteration moves only the pixels whose
       label changed (a few per cent after the first iterations) from
       their old centre's sums to the new one's.
    3. Connectivity enforcement.

    Pixels without depth are still segmented: when the pixel or the centre
    has no 3D point, ``d_s`` is the image-plane distance to the centre's
    mean pixel position converted to metres at the centre's depth
    (``sqrt(((u - u_k) z_k / fx)^2 + ((v - v_k) z_k / fy)^2)``; a centre
    with no depth at all uses the median depth of every 4th row and column
    of the frame), and when
    either lacks a normal the normal term is dropped. ``d_n`` uses a
    polynomial arccos (error < 1e-4 rad).

    Units: colour in CIELAB units (L 0..100), position in metres, angle in
    radians. ``alpha = 1`` makes one Lab unit (about a just-noticeable
    difference) weigh as much as 5 cm of 3D distance or 7.2 degrees of
    normal angle. At 1 m a 640x480 frame with 300 segments has ``S`` = 32
    px = 5.6 cm, so inside a window the spatial term is at most about 1.3,
    while colour contrasts of tens of Lab units and normal changes of tens
    of degrees dominate: segments snap to colour and crease edges.

    Colour noise. The same weights make a sensor's per-pixel colour noise
    dominate: uint8 noise of sigma 2 / 8 on a mid grey is a standard
    deviation of 0.6 / 2.4 in L and 1.4 / 5.7 in a and b, as much as or
    more than the whole spatial term, so on the raw
    colour (``sigma = 0``) each cluster becomes salt and pepper, the
    connectivity step merges its fragments into their left neighbours and
    a 640x480 plane-and-sphere scene with noise of sigma 2 / 4 / 8 ends
    with 96 / 40 / 26 of 300 segments (and segments that leak across the
    sphere's outline); real Kinect colour has such noise (JPEG included).
    Smoothing the colour first, as skimage's ``slic(sigma=...)`` does,
    divides white noise by about ``2 sqrt(pi) sigma`` (7 at ``sigma = 2``)
    and keeps colour edges in place (only blurred over about ``sigma``
    px): the same scene keeps 300 / 299 / 309 segments, purity against the
    sphere 0.999 or more, and segments still split at a depth step or a
    crease under noise of sigma 8. On the 47 labelled real frames of
    ``shmp/resources/real_sample`` it also raises the boundary recall of the
    label edges (2 px) from 0.904 to 0.934 and lowers the
    under-segmentation error from 0.053 to 0.049; ``sigma`` = 1, 1.5, 2.5
    and 3 gave 0.925, 0.921, 0.920 and 0.916 (``bench/bench_slic.py``).
    Weighing colour less instead (``alpha = 10`` on the raw colour) also
    keeps the count but loses the colour boundaries (recall 0.826). The
    thesis's weights are kept; the thesis is silent on smoothing, and
    reports about 300 regular segments per frame (section 2.7.1), which
    the smoothed default gives.

    References
    ----------
    .. [1] A. Myers, C. L. Teo, C. Fermuller, Y. Aloimonos, "Affordance
       detection of tool parts from geometric features", ICRA 2015; thesis
       section 2.3, eq. 2.1 and section 2.7.1 (alpha = 1, beta = 0.05,
       gamma = 0.125, about 300 segments).
    .. [2] R. Achanta et al., "SLIC superpixels compared to state-of-the-art
       superpixel methods", TPAMI 34(11), 2012.
    """
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise FrameError(None, f"rgb must be an HxWx3 array, got {_desc(rgb)}")
    h, w = rgb.shape[:2]
    for name, a in (("points", points), ("normals", normals)):
        if not isinstance(a, np.ndarray) or a.shape != (h, w, 3) or not np.issubdtype(a.dtype, np.floating):
            raise FrameError(None, f"{name} must be a float array of shape {(h, w, 3)}, got {_desc(a)}")
    if lab is not None and (not isinstance(lab, np.ndarray) or lab.shape != (h, w, 3)):
        raise FrameError(None, f"lab must be an array of shape {(h, w, 3)}, got {_desc(lab)}")
    if not isinstance(n_segments, (int, np.integer)) or n_segments < 1:
        raise ConfigError(f"n_segments must be a positive integer, got {n_segments!r}")
    for name, val in (("alpha", alpha), ("beta", beta), ("gamma", gamma)):
        if not (np.isfinite(val) and val > 0):
            raise ConfigError(f"{name} must be a positive number, got {val!r}")
    if not isinstance(n_iter, (int, np.integer)) or n_iter < 0:
        raise ConfigError(f"n_iter must be a non-negative integer, got {n_iter!r}")
    if not (0 <= min_size_factor < 1):
        raise ConfigError(f"min_size_factor must lie in [0, 1), got {min_size_factor!r}")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"sigma must be a non-negative number of pixels, got {sigma!r}")
    if intrinsics is not None and not isinstance(intrinsics, Intrinsics):
        raise ConfigError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    n_threads = check_n_jobs(n_threads, "n_threads")
    if h * w == 0:
        raise FrameError(None, "empty image")
    n_segments = int(min(n_segments, h * w))

    pts = np.asarray(points, dtype=np.float32)
    nrm = np.asarray(normals, dtype=np.float32)
    feat = slic_features(rgb, pts, nrm, alpha, beta, lab=None if lab is None else np.asarray(lab, np.float32))
    if sigma > 0:
        with numba_threads(n_threads):
            _sk.smooth_colour_nb(feat, _sk.gaussian_weights(sigma))
    fx, fy = _pixel_focal(pts, intrinsics)
    z = pts[::4, ::4, 2]  # the stand-in depth of centres without points: a subsample suffices
    zfin = z[np.isfinite(z)]
    if not zfin.size:
        zfin = pts[..., 2][np.isfinite(pts[..., 2])]
    zmed = float(np.median(zfin)) if zfin.size else 1.0
    # centre z is stored / beta, so z_k / (f beta) = (z_k / beta) / f
    mpp = (np.float32(1.0 / fx), np.float32(1.0 / fy), np.float32(zmed / beta))

    vs, us, S, labels = _grid_centres(feat, n_segments, gamma)
    cen = _centres_from_pixels(feat, vs, us, mpp)
    k = len(cen)
    inv_g2 = np.float32(1.0 / (gamma * gamma))

    with numba_threads(n_threads):
        acc = np.zeros((numba.get_num_threads(), k, _sk.N_ACC))
        sums = np.zeros((k, _sk.N_ACC))
        for it in range(n_iter):
            acc[...] = 0.0
            # the first iteration sums every pixel; later ones move the pixels that changed label
            _sk.assign_nb(feat, cen, np.float32(S), inv_g2, labels, acc, it == 0)
            sums += acc.sum(axis=0)
            cen = _centres_from_sums(sums, cen, mpp)
        if enforce_connectivity:
            min_size = int(min_size_factor * h * w / k)
            labels = _sk.enforce_connectivity_nb(labels, max(min_size, 1))
        else:
            labels = _relabel(labels)
    return labels.astype(np.int32, copy=False)


def _relabel(labels):
    """Map the used ids of ``labels`` to ``0..n-1`` keeping their order."""
    _, inv = np.unique(labels, return_inverse=True)
    return inv.reshape(labels.shape).astype(np.int32)
