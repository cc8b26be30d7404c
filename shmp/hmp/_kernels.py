"""Numba kernels of the HMP encoder, with numpy twins.

Patches are cut, preprocessed, correlated (one BLAS product per block) and
coded block by block straight from a layer's input map, without storing them
(:func:`code_patches`, a fused Batch-OMP kernel built on
:mod:`shmp.sparse.fused`; :func:`extract_patches_np` is the numpy twin of
its patch cutting). Codes arrive in the compact form of :mod:`shmp.sparse`
(``idx``, ``coef`` of shape (m, T), ``-1`` padding) for a band of
``m = nb * pw`` positions (rows ``row0 .. row0 + nb - 1`` of a position grid
``pw`` wide) and are max-pooled into cells and superpixels by
:func:`pool_band`. HMP pools absolute codes, so every maximum starts from 0.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from shmp.core.runtime import blas_single_thread
from shmp.sparse import fused

__all__ = [
    "pool_band",
    "pool_band_np",
    "extract_patches_np",
    "code_patches",
    "code_positions",
    "centroids",
    "centroids_np",
]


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


def pool_band_np(idx, coef, row0, pw, q, pooled, seg, seg_out):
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


# ------------------------------------------------------------ patch extraction
@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _patch(inp, y0, x0, s, mode, min_norm, x):
    """Patch of side ``s`` at (y0, x0) into ``x`` in (channel, row, col) order, preprocessed.

    ``mode`` (see :data:`shmp.hmp.coding.PATCH_MODES`): 0, an upper layer:
    contrast normalisation ``x / max(||x||, min_norm)``; 1, layer 1 with each
    channel's patch mean removed; 2, layer 1 with one mean over the whole
    ``C * s * s`` vector removed (Bo et al.'s ``remove_dc``).
    """
    C = inp.shape[2]
    ss = s * s
    for dy in range(s):
        for dx in range(s):
            px = inp[y0 + dy, x0 + dx]
            o = dy * s + dx
            for c in range(C):
                x[c * ss + o] = px[c]
    if mode == 1:
        for c in range(C):
            acc = 0.0
            for j in range(c * ss, (c + 1) * ss):
                acc += x[j]
            m = acc / ss
            for j in range(c * ss, (c + 1) * ss):
                x[j] = x[j] - m
    elif mode == 2:
        acc = 0.0
        for j in range(x.shape[0]):
            acc += x[j]
        m = acc / x.shape[0]
        for j in range(x.shape[0]):
            x[j] = x[j] - m
    else:
        n2 = 0.0
        for j in range(x.shape[0]):
            n2 += float(x[j]) * float(x[j])
        sc = 1.0 / max(np.sqrt(n2), min_norm)
        for j in range(x.shape[0]):
            x[j] = x[j] * sc


def extract_patches_np(inp, s, st, r0, r1, pw, mode, min_norm):
    """Preprocessed patches of position rows ``r0 .. r1 - 1`` as rows (float32).

    The numpy twin of the patch cutting of :func:`code_patches` (a strided
    window view): ``batch_omp_compact(extract_patches_np(...), D, T)``
    gives :func:`code_patches`'s codes to rounding.

    Parameters
    ----------
    inp : ndarray (h, w, C) float32
    s, st : int
        Patch side and stride; position (r, c) is the patch whose top-left
        pixel is (r * st, c * st).
    r0, r1, pw : int
        Position rows and the width of the position grid.
    mode : int
        0: upper layer (contrast-normalise); 1: layer 1, channel means
        removed; 2: layer 1, one mean over the whole patch removed (a bool
        ``True`` is mode 1).
    min_norm : float

    Returns
    -------
    X : ndarray ((r1 - r0) * pw, C * s * s) float32, rows in row-major
        position order, features in (channel, row, col) order.
    """
    win = np.lib.stride_tricks.sliding_window_view(inp, (s, s), axis=(0, 1))[::st, ::st]
    p = np.asarray(win[r0:r1, :pw], dtype=np.float64)  # (rows, pw, C, s, s)
    p = p.reshape((-1,) + p.shape[2:])
    if int(mode) == 1:
        p = p - p.mean(axis=(2, 3), keepdims=True)
        return p.reshape(p.shape[0], -1).astype(np.float32)
    X = p.reshape(p.shape[0], -1)
    if int(mode) == 2:
        return (X - X.mean(axis=1, keepdims=True)).astype(np.float32)
    X = X / np.maximum(np.linalg.norm(X, axis=1), min_norm)[:, None]
    return X.astype(np.float32)


def code_patches(inp, s, st, r0, r1, pw, mode, min_norm, DT, G, T):
    """Batch-OMP codes of the patches of position rows ``r0 .. r1 - 1``, never storing them all.

    Same result as ``batch_omp_compact(extract_patches_np(...), D, T)``
    to rounding: blocks of patches are cut and preprocessed into a block buffer,
    correlated with the atoms by one BLAS product (``DT`` = ``D.T``,
    C-contiguous float32) and coded, each block on one numba thread with BLAS
    held to one thread, so no thread pool waits on another
    (:func:`code_positions` of every position of the rows).

    Returns
    -------
    idx : ndarray ((r1 - r0) * pw, T) int32
    coef : ndarray ((r1 - r0) * pw, T) float32
    """
    return code_positions(inp, s, st, np.arange(r0 * pw, r1 * pw, dtype=np.int64), pw, mode, min_norm, DT, G, T)


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _code_positions_nb(inp, s, st, pos, pw, mode, min_norm, DT, G, T, eps, piv_tol, B, idx, coef):
    m = idx.shape[0]
    p = DT.shape[0]
    for b in prange((m + B - 1) // B):
        lo = b * B
        hi = min(m, lo + B)
        Xb = np.empty((hi - lo, p), dtype=np.float32)
        xn = np.empty(hi - lo, dtype=np.float64)
        for i in range(lo, hi):
            r = pos[i] // pw
            _patch(inp, r * st, (pos[i] - r * pw) * st, s, mode, min_norm, Xb[i - lo])
            xn[i - lo] = fused.sq_norm(Xb[i - lo])
        fused.omp_block(Xb, xn, DT, G, lo, hi, T, -1.0, eps, piv_tol, idx, coef)


def code_positions(inp, s, st, pos, pw, mode, min_norm, DT, G, T):
    """:func:`code_patches` at the grid positions ``pos`` only (flat, row-major, in a grid ``pw`` wide).

    Row ``i`` of the codes is position ``pos[i]``'s; the numpy twin is
    ``batch_omp_compact`` on ``extract_patches_np``'s rows ``pos``.

    Returns
    -------
    idx : ndarray (len(pos), T) int32
    coef : ndarray (len(pos), T) float32
    """
    pos = np.ascontiguousarray(pos, dtype=np.int64)
    m = len(pos)
    T, eps, piv_tol, idx, coef = fused.compact_setup(m, T, np.float32, None)
    if m == 0 or T == 0:
        return idx, coef
    K = G.shape[0]
    with blas_single_thread():
        fused.run_kernel(_code_positions_nb, fused.omp_work(m, DT.shape[0], K, T), inp, int(s),
                         int(st), pos, int(pw), int(mode), float(min_norm), DT, G, T, eps,
                         piv_tol, fused.block_rows(m, max(K, DT.shape[0])), idx, coef)
    return idx, coef


# ------------------------------------------------------------------ centroids
@njit(cache=True, nogil=True)
def _centroids_nb(labels, n_seg, cy, cx, cnt):
    H, W = labels.shape
    for y in range(H):
        for x in range(W):
            s = labels[y, x]
            cy[s] += y
            cx[s] += x
            cnt[s] += 1.0


def centroids(labels, n_seg):
    """Per-label (mean row, mean col, present) of a label image (labels < n_seg)."""
    cy = np.zeros(n_seg)
    cx = np.zeros(n_seg)
    cnt = np.zeros(n_seg)
    _centroids_nb(np.ascontiguousarray(labels), int(n_seg), cy, cx, cnt)
    present = cnt > 0
    cnt[~present] = 1.0
    return cy / cnt, cx / cnt, present


def centroids_np(labels, n_seg):
    """Numpy twin of :func:`centroids` (``np.bincount`` with weights)."""
    H, W = labels.shape
    flat = labels.ravel()
    cnt = np.bincount(flat, minlength=n_seg).astype(np.float64)
    yy, xx = np.divmod(np.arange(H * W, dtype=np.float64), W)
    with np.errstate(invalid="ignore", divide="ignore"):
        cy = np.bincount(flat, weights=yy, minlength=n_seg) / cnt
        cx = np.bincount(flat, weights=xx, minlength=n_seg) / cnt
    return np.nan_to_num(cy), np.nan_to_num(cx), cnt > 0
