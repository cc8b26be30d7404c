"""Numba kernels of the HMP encoder (max-pooling of compact sparse codes), with numpy twins.

Codes arrive in the compact form of :mod:`shmp.sparse._kernels` (``idx``,
``coef`` of shape (m, T), ``-1`` padding) for a band of ``m = nb * pw``
positions (rows ``row0 .. row0 + nb - 1`` of a position grid ``pw`` wide).
HMP pools absolute codes, so every maximum starts from 0.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["pool_band", "pool_band_numpy"]


@njit(cache=True, nogil=True)
def _pool_band_nb(idx, coef, row0, pw, q, pooled, seg, seg_out):
    m, T = idx.shape
    hp = pooled.shape[0]
    wp = pooled.shape[1]
    do_cells = q > 0
    do_seg = seg.shape[0] > 0
    for i in range(m):
        r = row0 + i // pw
        c = i % pw
        a = -1
        b = -1
        if do_cells:
            a = r // q
            b = c // q
            if a >= hp or b >= wp:
                a = -1
        s = -1
        if do_seg:
            s = seg[i]
        for t in range(T):
            k = idx[i, t]
            if k < 0:
                break
            v = abs(coef[i, t])
            if a >= 0 and v > pooled[a, b, k]:
                pooled[a, b, k] = v
            if s >= 0 and v > seg_out[s, k]:
                seg_out[s, k] = v


def pool_band(idx, coef, row0, pw, q, pooled, seg, seg_out):
    """Max-pool |codes| of a band into grid cells and into segments, in place.

    Parameters
    ----------
    idx, coef : ndarray (m, T)
        Compact codes of positions ``row0*pw .. row0*pw + m - 1`` (row-major).
    row0, pw : int
        First position row of the band and width of the position grid.
    q : int
        Pooling cell size (non-overlapping, stride q); 0 skips cell pooling.
    pooled : ndarray (hp, wp, K)
        Cell maxima (cells beyond the grid's floor(ph/q) x floor(pw/q) are
        dropped). When q == 0 pass an empty (0, 0, K) array.
    seg : ndarray (m,) int32
        Segment of each position, -1 for none; an empty array skips it.
    seg_out : ndarray (n_segments, K)
        Segment maxima ((0, K) when ``seg`` is empty).
    """
    _pool_band_nb(idx, coef, int(row0), int(pw), int(q), pooled, seg, seg_out)


def pool_band_numpy(idx, coef, row0, pw, q, pooled, seg, seg_out):
    """Numpy twin of :func:`pool_band` (dense codes and ``np.maximum.at``)."""
    m, T = idx.shape
    K = pooled.shape[2]
    dense = np.zeros((m, K), dtype=coef.dtype)
    rows = np.repeat(np.arange(m), T)
    ok = idx.ravel() >= 0
    np.maximum.at(dense, (rows[ok], idx.ravel()[ok]), np.abs(coef.ravel()[ok]))
    pos = np.arange(m)
    r = row0 + pos // pw
    c = pos % pw
    if q > 0:
        a, b = r // q, c // q
        inside = (a < pooled.shape[0]) & (b < pooled.shape[1])
        np.maximum.at(pooled, (a[inside], b[inside]), dense[inside])
    if len(seg):
        has = seg >= 0
        np.maximum.at(seg_out, seg[has], dense[has])
