"""Depth: clean-up, back-projection to 3D points, HoG-Depth (thesis sections 3.3.1, 3.3.2).

Depth in metres with NaN for missing; points in the camera frame (x right,
y down, z forward), metres.
"""

from __future__ import annotations

import cv2
import numpy as np

from shmp.core.errors import ConfigError
from shmp.geometry import _depth_kernels as _dk
from shmp.geometry._checks import check_depth
from shmp.io.frame import Intrinsics

__all__ = ["clean_depth", "backproject", "hog_depth"]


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
    :func:`shmp.geometry._depth_kernels.fill_holes_nb`), then a Gaussian whose
    neighbours are gated by ``edge_threshold`` from the centre's value.
    """
    d = check_depth(depth)
    if not isinstance(max_gap, (int, np.integer)) or max_gap < 0:
        raise ConfigError(f"max_gap must be a non-negative integer, got {max_gap!r}")
    if not (edge_threshold > 0):
        raise ConfigError(f"edge_threshold must be positive metres, got {edge_threshold!r}")
    if not (smooth_sigma >= 0):
        raise ConfigError(f"smooth_sigma must be >= 0, got {smooth_sigma!r}")
    measured = np.isfinite(d)
    filled = _dk.fill_holes_nb(d, int(max_gap), float(edge_threshold)) if max_gap > 0 else d.copy()
    if smooth_sigma > 0:
        radius = int(np.ceil(2.0 * smooth_sigma))
        filled = _dk.smooth_depth_nb(filled, radius, float(smooth_sigma), float(edge_threshold))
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
        If ``intrinsics`` is not an :class:`~shmp.io.frame.Intrinsics`.
    """
    d = check_depth(depth)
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

    d = check_depth(depth).astype(np.float64)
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
