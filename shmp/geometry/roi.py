"""Region of interest from depth: the points off the dominant support plane.

A tool in a UMD frame lies on a table or turntable and covers 1-3 % of the
frame; everything else is background (thesis section 2.6). Coding only the
superpixels that touch the points above the support plane (and their
receptive fields, :func:`shmp.hmp.coding.roi_window`) is what lets the
thesis architecture run in real time; :func:`support_plane_roi` finds those
points, and the flat tools lying closer to the support than its height
threshold by their smoothed height and their colour. The plane is fitted and
every decision taken on a coarse grid of the points; the full frame is read
once by the kernels of :mod:`shmp.geometry._roi_kernels`.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError
from sklearn.utils import check_random_state

from shmp.core.errors import ConfigError, FrameError
from shmp.geometry._checks import check_points
from shmp.geometry._roi_kernels import (
    BOX,
    COLOUR,
    GEOMETRY,
    box_sum_nb,
    ransac_counts_nb,
    roi_pass_nb,
)

__all__ = ["ROI_MODES", "fit_support_plane", "grow_to_labels", "region_of_interest", "segments_in_roi",
           "support_plane_roi"]

#: The detectors' ``roi`` settings: None (the whole frame), ``"auto"`` and
#: ``"support-plane"`` (the modes of :func:`region_of_interest`).
ROI_MODES = (None, "auto", "support-plane")


def fit_support_plane(points, *, inlier_tol: float = 0.006, n_iter: int = 200, max_samples: int = 4000,
                      max_points: int = 20_000, random_state=0):
    """The dominant plane of a point cloud by RANSAC on a coarse grid, refined by least squares.

    Parameters
    ----------
    points : ndarray (H, W, 3) or (n, 3) float
        Metres, camera frame; NaN rows are ignored.
    inlier_tol : float
        Distance (m) within which a point supports a plane.
    n_iter : int
        RANSAC draws of three points.
    max_samples : int
        Points (drawn once, seeded) on which the draws are scored.
    max_points : int
        The fit reads at most about this many points: every ``s``-th row and
        column of an (H, W, 3) grid (every ``s``-th row of an (n, 3) array)
        with ``s`` the smallest step that leaves no more; the refinement and
        ``inlier_fraction`` are computed on them.
    random_state : int, RandomState or None

    Returns
    -------
    normal : ndarray (3,) float64
        Unit normal, oriented towards the camera (the origin).
    offset : float
        ``normal . p + offset`` is the signed distance of ``p`` to the plane,
        positive on the camera's side.
    inlier_fraction : float
        Fraction of the valid points read within ``inlier_tol`` of the plane.

    Raises
    ------
    ConfigError
        Fewer than three valid points, or bad parameters.

    Notes
    -----
    Every draw is scored at once (one product of the samples with the draws'
    normals); the best draw's plane is refitted twice by least squares (the
    smallest principal axis) on the points within ``inlier_tol`` of the
    current plane. Reading a coarse grid rather than every pixel is what
    makes the fit cost a few milliseconds at 640x480: the plane of a table
    is as well determined by 20,000 of its points as by 300,000.

    References
    ----------
    M. A. Fischler and R. C. Bolles, "Random sample consensus", Comm. ACM
    24(6), 1981.
    """
    if not inlier_tol > 0 or int(n_iter) < 1 or int(max_samples) < 3 or int(max_points) < 3:
        raise ConfigError(f"inlier_tol must be > 0, n_iter >= 1, max_samples and max_points >= 3; got "
                          f"{inlier_tol!r}, {n_iter!r}, {max_samples!r}, {max_points!r}")
    G = _grid_points(points, int(max_points))
    return _fit_plane(G, float(inlier_tol), int(n_iter), int(max_samples), check_random_state(random_state))


def _grid_step(shape, max_points):
    """The smallest step ``s`` such that a grid of every ``s``-th row and column of ``shape`` holds at most ``max_points``."""
    H, W = shape[:2]
    s = max(1, int(np.sqrt(H * W / max_points)))
    while -(-H // s) * -(-W // s) > max_points:
        s += 1
    return s


def _grid_points(points, max_points):
    """The valid points (m, 3) float64 of a coarse grid of ``points`` (see :func:`fit_support_plane`)."""
    P = np.asarray(points)
    if P.ndim == 3 and P.shape[2] == 3:
        s = _grid_step(P.shape, max_points)
        P = P[::s, ::s].reshape(-1, 3)
    else:
        P = P.reshape(-1, 3)
        P = P[::max(1, -(-len(P) // max_points))]
    P = P.astype(np.float64)
    return P[np.isfinite(P).all(axis=1)]


def _fit_plane(G, tol, n_iter, max_samples, rng):
    """:func:`fit_support_plane` on the valid grid points ``G`` (m, 3) float64."""
    if len(G) < 3:
        raise ConfigError("a support plane needs at least three valid points")
    S = G if len(G) <= max_samples else G[rng.choice(len(G), size=max_samples, replace=False)]
    tri = rng.randint(0, len(S), size=(n_iter, 3))
    N = np.cross(S[tri[:, 1]] - S[tri[:, 0]], S[tri[:, 2]] - S[tri[:, 0]])      # all draws at once
    nn = np.linalg.norm(N, axis=1)
    ok = nn > 1e-12
    if not ok.any():  # every draw degenerate (collinear points)
        return np.array([0.0, 0.0, -1.0]), float(np.median(G[:, 2])), 0.0
    N, A = N[ok] / nn[ok, None], S[tri[ok, 0]]
    counts = ransac_counts_nb(S, N, -np.einsum("ij,ij->i", A, N), tol)
    i = int(np.argmax(counts))  # the first of the best draws
    n, offset = N[i], -float(N[i] @ A[i])
    for _ in range(2):  # least-squares refinement: the smallest principal axis of the inliers
        inl = G[np.abs(G @ n + offset) < tol]
        if len(inl) < 3:
            break
        c = inl.mean(axis=0)
        n = np.linalg.svd(inl - c, full_matrices=False)[2][-1]
        offset = -float(n @ c)
    if offset < 0:  # the camera (origin) on the positive side
        n, offset = -n, -offset
    frac = float(np.mean(np.abs(G @ n + offset) < tol))
    return n, offset, frac


def support_plane_roi(points, rgb=None, *, height: float = 0.004, max_height: float = 0.4, dilate: int = 6,
                      min_plane: float = 0.2, board_ratio: float = 5.0, board_width: float = 0.12,
                      flat_height: float | None = 0.002,
                      colour_tol: float | None = 16.0, random_state=0, **plane):
    """Pixels above the dominant support plane, over it: the tool's region of interest.

    A point is in the region when it is between ``height`` and
    ``max_height`` above the plane (towards the camera) and its foot on the
    plane falls inside the convex hull of the plane's own points, so what
    rises behind or beside the support (a wall, the room) is left out. When
    most of that region is itself a plane parallel to the support (a board
    or a tray on the table) at least ``board_width`` wide, with more than
    ``board_ratio`` times as much on the plane as above it, that plane is
    the support instead (twice at most). Flat tools, lying closer than ``height`` to their support, are
    found by their smoothed height (``flat_height``) and, given ``rgb``, by
    their colour (``colour_tol``).

    Parameters
    ----------
    points : ndarray (H, W, 3) float32
        :func:`~shmp.geometry.backproject` of the cleaned depth (NaN where
        missing).
    rgb : ndarray (H, W, 3) uint8, optional
        The frame's colour: pixels over the support whose colour is an
        outlier of the support's, next to the region, are kept (see
        ``colour_tol``).
    height, max_height : float
        Metres above the plane (towards the camera) from which a point is
        off it, and up to which it may belong to an object standing on it.
    dilate : int
        Pixels the region grows by (a square of side ``2 * dilate + 1``), so
        the tool's dark or specular parts without depth, next to its
        measured parts, are kept.
    min_plane : float
        When fewer than this fraction of the valid points lie on the best
        plane there is no support plane to remove: every pixel is kept.
    board_ratio : float
        A plane above the support replaces it only when what the new
        support removes (the board itself) outnumbers what stays above it
        by this factor; a flat tool's own plane (a spatula's blade under its
        handle) does not.
    board_width : float
        Metres: a plane above the support replaces it only when its points
        are at least this wide across their narrower principal axis
        (``sqrt(12)`` standard deviations, a rectangle's width): a board or
        a tray is, a tool's flat part (a hammer's handle, a blade) is not.
    flat_height : float or None
        Metres: over the support's hull, pixels whose 5 x 5 neighbourhood's
        valid points lie on average higher than this are kept, though below
        ``height`` (None: off).
    colour_tol : float or None
        With ``rgb``: over the support's hull (from ``inlier_tol`` below it),
        pixels whose squared Mahalanobis distance to the support's colour
        (robust RGB mean and covariance of its inliers) exceeds this are
        kept when their blob touches the region found by height (16: the
        99.9 % point of chi-square with 3 degrees of freedom; None: off).
        The height and colour pixels are opened by a 5 x 5 square, so only
        blobs count.
    random_state : int, RandomState or None
    **plane
        Passed to :func:`fit_support_plane` (``inlier_tol``, ``n_iter``,
        ``max_samples``, ``max_points``).

    Returns
    -------
    roi : ndarray (H, W) bool

    Raises
    ------
    FrameError
        Points not (H, W, 3), or ``rgb`` not of their shape.
    ConfigError
        ``flat_height`` or ``colour_tol`` not None and not > 0.

    Notes
    -----
    Every decision (the plane, the boards, the colour model) is taken on a
    coarse grid of at most ``max_points`` points (:func:`fit_support_plane`);
    the full-resolution frame is read in one pass
    (:func:`~shmp.geometry._roi_kernels.roi_pass_nb`), then box sums
    (:func:`~shmp.geometry._roi_kernels.box_sum_nb`) smooth, open and dilate
    the region: about 20 ms of CPU time at 640x480
    (``bench/bench_inference.py``).
    """
    roi = _support_region(points, rgb, height=height, max_height=max_height, dilate=dilate, min_plane=min_plane,
                          board_ratio=board_ratio, board_width=board_width, flat_height=flat_height,
                          colour_tol=colour_tol, random_state=random_state, **plane)
    return np.ones(np.shape(points)[:2], dtype=bool) if roi is None else roi


def region_of_interest(points, rgb=None, mode: str = "auto", *, min_share: float = 5e-4, max_share: float = 0.6,
                       random_state=0):
    """The region a detector labels, and which one it is: the support plane's region or the whole frame.

    ``mode="support-plane"`` takes :func:`support_plane_roi`'s region
    whenever a support plane is found. ``mode="auto"`` takes it only where
    it serves: a plane is found and the region off it covers between
    ``min_share`` and ``max_share`` of the frame. Otherwise (a hand-held
    tool with nothing behind it, a frame that is all tool, a tool too close
    to tell from its support) the whole frame is labelled. Thesis section
    2.6 restricts labelling to the points off the support plane in the
    same way.

    Parameters
    ----------
    points : ndarray (H, W, 3) float32
        :func:`~shmp.geometry.backproject` of the cleaned depth (NaN where missing).
    rgb : ndarray (H, W, 3) uint8, optional
        The frame's colour (:func:`support_plane_roi`'s ``rgb``).
    mode : {"auto", "support-plane"}
    min_share, max_share : float
        ``"auto"``: the fractions of the frame's pixels between which the
        region is used (a region of 5e-4 of a 640x480 frame is 154 pixels;
        one over 60 % of it is no tool lying on a support).
    random_state : int, RandomState or None

    Returns
    -------
    roi : ndarray (H, W) bool or None
        None: the whole frame.
    choice : {"support-plane", "whole-frame"}

    Raises
    ------
    ConfigError
        ``mode`` not one of the two, or the shares not ``0 <= min_share < max_share <= 1``.
    FrameError
        As :func:`support_plane_roi`.
    """
    if mode not in ("auto", "support-plane"):
        raise ConfigError(f"region of interest mode must be 'auto' or 'support-plane', got {mode!r}")
    if not 0.0 <= min_share < max_share <= 1.0:
        raise ConfigError(f"need 0 <= min_share < max_share <= 1, got {min_share!r}, {max_share!r}")
    roi = _support_region(points, rgb, random_state=random_state)
    if roi is not None and mode == "auto" and not min_share <= roi.mean() <= max_share:
        roi = None
    return roi, ("whole-frame" if roi is None else "support-plane")


def grow_to_labels(roi, labels) -> np.ndarray:
    """``roi`` and every connected region of labelled pixels that touches it.

    A detector that labels every pixel and keeps only its region of
    interest would cut a thin flat part (a knife's blade, a spoon's handle)
    that lies too close to the support for the region, though joined to the
    part that rises from it; the labels' connected regions (``labels > 0``,
    8-connected) that overlap the region are kept whole, those that do not
    (markers, a board's sides, a wall socket) are not.

    Parameters
    ----------
    roi : ndarray (H, W) bool
    labels : ndarray (H, W) int
        0 background, > 0 an affordance.

    Returns
    -------
    ndarray (H, W) bool
    """
    roi = np.asarray(roi, dtype=bool)
    on = np.asarray(labels) > 0
    if roi.shape != on.shape:
        raise ConfigError(f"roi {roi.shape} and labels {on.shape} differ in shape")
    n, comp = cv2.connectedComponents(on.astype(np.uint8), connectivity=8)
    if n <= 1:
        return roi.copy()
    keep = np.zeros(n, dtype=bool)
    keep[np.unique(comp[roi & on])] = True
    keep[0] = False
    return roi | keep[comp]


def _support_region(points, rgb=None, *, height: float = 0.004, max_height: float = 0.4, dilate: int = 6,
                    min_plane: float = 0.2, board_ratio: float = 5.0, board_width: float = 0.12,
                    flat_height: float | None = 0.002, colour_tol: float | None = 16.0, random_state=0, **plane):
    """:func:`support_plane_roi`'s region, or None when the frame has no support plane."""
    pts = check_points(points)
    H, W = pts.shape[:2]
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != (H, W, 3):
            raise FrameError(None, f"rgb must be an HxWx3 array of the points' shape {pts.shape[:2]}, got {rgb.shape}")
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    for name, v in (("flat_height", flat_height), ("colour_tol", colour_tol)):
        if v is not None and not v > 0:
            raise ConfigError(f"{name} must be None or > 0, got {v!r}")
    tol = float(plane.get("inlier_tol", 0.006))
    n_iter, max_samples = int(plane.get("n_iter", 200)), int(plane.get("max_samples", 4000))
    step = _grid_step(pts.shape, int(plane.get("max_points", 20_000)))
    grid = pts[::step, ::step]
    gvalid = np.isfinite(grid).all(axis=2)
    G = grid[gvalid].astype(np.float64)
    if len(G) < 3:
        return None
    rng = check_random_state(random_state)
    n, offset, frac = fit_support_plane(G, random_state=rng, **plane)
    if frac < min_plane:
        return None
    # the decisions are taken on the grid; the region itself in one full-resolution pass
    gpts = np.ascontiguousarray(grid)
    groi = (_above(gpts, gpts, n, offset, tol, height, max_height)[1] & GEOMETRY) > 0
    for _ in range(2):
        # the tool may rest on a board, a plate or a tray on the table: a plane parallel to this
        # one and above it that holds most of what is above it is the support instead
        if groi.sum() * step * step < 100:
            break
        n2, off2, frac2 = _fit_plane(gpts[groi].astype(np.float64), tol, n_iter, max_samples, rng)
        if frac2 < 0.4 or float(n2 @ n) < np.cos(np.radians(10.0)):
            break
        groi2 = (_above(gpts, gpts, n2, off2, tol, height, max_height)[1] & GEOMETRY) > 0
        board = groi & ~groi2            # what the new support removes: the board itself
        if board.sum() < board_ratio * groi2.sum() or _width(gpts[board], n2) < board_width:
            # more on it than the plane itself, or too narrow: a flat tool (or a spoon's handle), not a board
            break
        n, offset, groi = n2, off2, groi2
    colour = None
    if rgb is not None and colour_tol is not None:
        C = rgb[::step, ::step][gvalid][np.abs(G @ n + offset) < tol].astype(np.float64)
        if len(C) >= 10:
            colour = _colour_model(C, float(colour_tol))
    if colour is None:
        dist, code = _above(pts, gpts, n, offset, tol, height, max_height)
    else:
        dist, code = _above(pts, gpts, n, offset, tol, height, max_height, rgb, *colour, float(colour_tol))
    roi = (code & GEOMETRY) > 0
    if colour is not None or flat_height is not None:
        roi = _flat(roi, dist, code, flat_height)
    # what the object encloses (a bowl's bottom, level with its support) is the object
    roi = _fill_holes(roi)
    if dilate > 0 and roi.any():
        roi = _dilate(roi, int(dilate))
    return roi


def _flat(roi, dist, code, flat_height):
    """``roi`` with what lies too low over the support for ``height``: smoothed-height and colour blobs.

    A flat tool (a knife, a spoon's handle) is within a few millimetres of
    the support, inside the RANSAC tolerance. Over the plane's hull, a pixel
    is added when the mean height of the valid pixels of its 5 x 5
    neighbourhood exceeds ``flat_height`` (the noise averaged down); a
    pixel whose colour is an outlier of the support's colour model
    (:data:`~shmp.geometry._roi_kernels.COLOUR` in ``code``) is added when
    its blob touches the region (a tool's flat part next to its raised or
    height-found part; a stain or a shadow on the table alone is left out).
    Each mask is opened by a 5 x 5 square first, so that isolated pixels
    (noise, texture) are dropped and only blobs count.
    """

    if flat_height is not None:
        box = (code & BOX) > 0
        num = box_sum_nb(np.where(box, dist, np.float32(0.0)), 2)
        den = box_sum_nb(box.astype(np.float32), 2)
        roi = roi | _open(box & (num > np.float32(flat_height) * np.maximum(den, np.float32(12.5))), 2)
    colour = _open((code & COLOUR) > 0, 2)
    if not colour.any() or not roi.any():
        return roi
    lab, n = ndimage.label(roi | colour, structure=np.ones((3, 3), bool))
    touched = np.zeros(n + 1, dtype=bool)
    touched[lab[roi]] = True
    touched[0] = False
    return touched[lab]


def _colour_model(C, colour_tol):
    """Robust mean and inverse covariance of colours ``C`` (n, 3): one trimmed re-estimate."""
    mu = np.median(C, axis=0)
    cov = np.cov((C - mu).T) + 9.0 * np.eye(3)       # at least 3 grey levels of noise per channel
    for _ in range(2):
        ci = np.linalg.inv(cov)
        m2 = np.einsum("ij,jk,ik->i", C - mu, ci, C - mu)
        inl = C[m2 <= colour_tol]
        if len(inl) < 10:
            break
        mu = inl.mean(axis=0)
        cov = np.cov((inl - mu).T) + 9.0 * np.eye(3)
    return mu, np.linalg.inv(cov)


def _open(mask, r):
    """``mask`` opened by a square of side ``2 r + 1`` (an erosion then a dilation, by box sums)."""
    k = np.float32((2 * r + 1) ** 2 - 0.5)
    return _dilate(box_sum_nb(mask.astype(np.float32), r) > k, r)


def _fill_holes(mask):
    """``mask`` with its holes (background not connected to the border) filled.

    The same as :func:`scipy.ndimage.binary_fill_holes` (4-connected
    background), by one labelling of the background instead of an iterated
    dilation from the border.
    """

    lab, n = ndimage.label(~mask)
    if n == 0:
        return mask
    outside = np.zeros(n + 1, dtype=bool)
    outside[lab[0]] = outside[lab[-1]] = outside[lab[:, 0]] = outside[lab[:, -1]] = True
    outside[0] = False
    return ~outside[lab]


def _dilate(mask, r):
    """``mask`` dilated by a square of side ``2 r + 1``."""
    return box_sum_nb(mask.astype(np.float32), r) > np.float32(0.5)


_NO_RGB = np.zeros((0, 0, 3), np.uint8)


def _above(pts, gpts, n, offset, tol, height, max_height, rgb=None, mu=None, ci=None, colour_tol=np.inf):
    """``(dist, code)`` of :func:`~shmp.geometry._roi_kernels.roi_pass_nb` for the plane ``(n, offset)``.

    The hull is that of the plane's inliers among the grid points ``gpts``
    (h, w, 3), feet on the plane; without a hull (too few or collinear
    inliers) every pixel counts as over it.
    :data:`~shmp.geometry._roi_kernels.BOX` marks the pixels over the hull
    from ``tol`` below the plane up to ``max_height``.
    """

    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    basis = np.ascontiguousarray(np.stack([u, v], axis=1))         # (3, 2) plane coordinates
    try:
        eq = np.ascontiguousarray(ConvexHull(_extremes(gpts, n, offset, tol) @ basis).equations,
                                  dtype=np.float64)                # a.x + b <= 0 inside
    except (QhullError, ValueError):
        eq = np.zeros((0, 3))
    if rgb is None:
        rgb, mu, ci = _NO_RGB, np.zeros(3), np.zeros((3, 3))
    return roi_pass_nb(pts, np.ascontiguousarray(n, dtype=np.float64), float(offset), float(height),
                       float(max_height), -float(tol), basis, eq, rgb,
                       np.asarray(mu, np.float64), np.ascontiguousarray(ci, dtype=np.float64), float(colour_tol))


def _extremes(gpts, n, offset, tol):
    """The support's inliers among the grid points that are first or last in their grid row or column.

    The inliers are those of the support's own blobs (:func:`_support_components`).

    They have the convex hull of all the inliers (the camera maps the plane
    to the image by a projective map, which keeps segments segments: an
    inlier between two others of its row is inside their hull), at a
    hundredth of the points.
    """
    with np.errstate(invalid="ignore"):
        on = np.abs(gpts @ n + offset) < tol                       # NaN: not an inlier
    on = _support_components(on)
    out = []
    for m in (on, on.T):
        pts = gpts if m is on else gpts.transpose(1, 0, 2)
        rows = np.flatnonzero(m.any(axis=1))
        first = np.argmax(m[rows], axis=1)
        last = m.shape[1] - 1 - np.argmax(m[rows, ::-1], axis=1)
        out += [pts[rows, first], pts[rows, last]]
    return np.concatenate(out).astype(np.float64)


def _width(P, n):
    """Width (m) of the points ``P`` (m, 3) across their narrower principal axis in the plane of normal ``n``:
    ``sqrt(12)`` times the standard deviation (a rectangle's side)."""
    P = P[np.isfinite(P).all(axis=1)].astype(np.float64)
    if len(P) < 3:
        return 0.0
    Q = P - P.mean(axis=0)
    Q -= np.outer(Q @ n, n)                                         # onto the plane
    ev = np.linalg.eigvalsh(Q.T @ Q / len(Q))                       # (0, minor, major)
    return float(np.sqrt(12.0 * max(ev[1], 0.0)))


def _support_components(on, min_share: float = 0.25):
    """The grid inliers ``on`` that belong to the support itself: its 8-connected blobs of at
    least ``min_share`` of the largest one's size.

    Surfaces behind the support (a wall, the floor) cross its plane along a
    line whose points are inliers too; left in, they would stretch the hull
    to wherever that line runs (a frame's corner). The support is one blob
    (or a few, where a tool lying across it cuts it), those lines are thin.
    """

    lab, k = ndimage.label(on, structure=np.ones((3, 3), bool))
    if k <= 1:
        return on
    size = np.bincount(lab.ravel(), minlength=k + 1)
    size[0] = 0
    return (size >= min_share * size.max())[lab] & on


def segments_in_roi(segments, roi, min_fraction: float = 0.05) -> np.ndarray:
    """Segments with at least ``min_fraction`` of their pixels in ``roi``: bool per label.

    Raises
    ------
    ConfigError
        ``segments`` and ``roi`` of different shapes.
    """
    seg = np.asarray(segments)
    roi = np.asarray(roi, dtype=bool)
    if seg.shape != roi.shape:
        raise ConfigError(f"roi {roi.shape} does not match the segments {seg.shape}")
    n = int(seg.max()) + 1
    total = np.bincount(seg.ravel(), minlength=n)
    inside = np.bincount(seg[roi], minlength=n)
    return (inside > 0) & (inside >= min_fraction * np.maximum(total, 1))
