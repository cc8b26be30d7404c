"""The region adjacency graph of a segmentation: the terms of eq. 2.4 (thesis section 2.5).

:func:`region_adjacency` gives the graph the CRF works on, with the shared
boundary lengths ``B(s_i, s_j)`` and the segment means (centroid, colour,
normal) of eq. 2.4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shmp.core.errors import FrameError
from shmp.superpixels import _kernels as _sk
from shmp.superpixels.slic import _desc

__all__ = ["RegionGraph", "region_adjacency"]


@dataclass(frozen=True)
class RegionGraph:
    """The region adjacency graph of a segmentation (terms of eq. 2.4).

    Attributes
    ----------
    n_segments : int
    edges : ndarray of int32, shape (E, 2)
        Pairs ``(i, j)``, ``i < j``, of 4-adjacent segments, sorted.
    boundary_length : ndarray of float64, shape (E,)
        ``B(s_i, s_j)`` of eq. 2.4: the number of 4-connected pixel pairs
        with one pixel in each segment.
    n_pixels : ndarray of int64, shape (n,)
    centroid : ndarray of float64, shape (n, 3), or None
        Mean 3D position of the segment's pixels with a finite point (NaN
        for a segment without any); None when no points were given.
    mean_lab : ndarray of float64, shape (n, 3), or None
    mean_normal : ndarray of float64, shape (n, 3), or None
        Mean of the finite normals, renormalised (NaN where none).
    """

    n_segments: int
    edges: np.ndarray
    boundary_length: np.ndarray
    n_pixels: np.ndarray
    centroid: np.ndarray | None = None
    mean_lab: np.ndarray | None = None
    mean_normal: np.ndarray | None = None


def _segment_mean(lab_flat, n, values):
    v = np.asarray(values)
    v = np.ascontiguousarray(v.reshape(len(lab_flat), -1), dtype=v.dtype if v.dtype == np.float32 else np.float64)
    cnt, out = _sk.segment_sums_nb(lab_flat, v, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = out / cnt[:, None]
    out[cnt == 0] = np.nan
    return out


def region_adjacency(labels, points=None, lab=None, normals=None):
    """Region adjacency graph with shared boundary lengths and segment means.

    Parameters
    ----------
    labels : ndarray of int, shape (H, W)
        Segment ids ``0..n-1`` (e.g. from :func:`rgbd_slic`).
    points : ndarray of float, shape (H, W, 3), optional
        For :attr:`RegionGraph.centroid` (NaN-safe).
    lab : ndarray of float, shape (H, W, 3), optional
        CIELAB colour, for :attr:`RegionGraph.mean_lab`.
    normals : ndarray of float, shape (H, W, 3), optional
        For :attr:`RegionGraph.mean_normal`.

    Returns
    -------
    RegionGraph

    Raises
    ------
    FrameError
        If ``labels`` is not a 2-D integer array of ids ``>= 0`` or an
        optional map has another shape.

    Notes
    -----
    ``B(s_i, s_j)`` and ``||s_i - s_j||`` (from the centroids) are the terms
    of the pairwise potential, eq. 2.4 of the thesis.
    """
    if not isinstance(labels, np.ndarray) or labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise FrameError(None, f"labels must be a 2-D integer array, got {_desc(labels)}")
    if labels.size and labels.min() < 0:
        raise FrameError(None, "labels must be >= 0")
    h, w = labels.shape
    for name, a in (("points", points), ("lab", lab), ("normals", normals)):
        if a is not None and (not isinstance(a, np.ndarray) or a.shape != (h, w, 3)):
            raise FrameError(None, f"{name} must have shape {(h, w, 3)}, got {_desc(a)}")
    lb = labels.astype(np.int64)
    n = int(lb.max()) + 1 if lb.size else 0
    a = np.concatenate([lb[:, :-1].ravel(), lb[:-1, :].ravel()])
    b = np.concatenate([lb[:, 1:].ravel(), lb[1:, :].ravel()])
    diff = a != b
    i = np.minimum(a[diff], b[diff])
    j = np.maximum(a[diff], b[diff])
    key = i * n + j
    if n * n <= 4 * key.size + 4096:  # a dense count is O(N); sorting is O(N log N)
        dense = np.bincount(key, minlength=n * n)
        key = np.flatnonzero(dense)
        counts = dense[key]
    else:
        key, counts = np.unique(key, return_counts=True)
    edges = np.stack([key // n, key % n], axis=1).astype(np.int32) if n else np.zeros((0, 2), np.int32)
    flat = lb.ravel()
    n_pixels = np.bincount(flat, minlength=n).astype(np.int64)
    centroid = _segment_mean(flat, n, points) if points is not None else None
    mean_lab = _segment_mean(flat, n, lab) if lab is not None else None
    mean_normal = None
    if normals is not None:
        m = _segment_mean(flat, n, normals)
        nn = np.linalg.norm(m, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_normal = np.where(nn > 0, m / nn, np.nan)
    return RegionGraph(n, edges.reshape(-1, 2), counts.astype(np.float64), n_pixels,
                       centroid, mean_lab, mean_normal)
