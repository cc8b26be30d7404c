"""Numba kernels of :mod:`shmp.geometry.depth` and of the maps' nearest-pixel fill, with numpy twins.

The ``*_nb`` functions are the compiled kernels the public API calls; the
``*_np`` functions compute the same quantity with vectorised numpy (or
scipy) and are the references the tests compare against. Kernels receive
contiguous arrays of a known dtype; validation happens in the callers.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy import ndimage

from shmp.geometry._window_kernels import shifted

__all__ = [
    "fill_holes_nb",
    "fill_holes_np",
    "smooth_depth_nb",
    "smooth_depth_np",
    "nearest_valid_nb",
    "nearest_valid_np",
]


# --------------------------------------------------------------------------
# hole filling
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _bridge(line, i, max_gap, edge_threshold):
    """Linear interpolation at the NaN ``line[i]`` between its nearest readings.

    Returns ``(value, True)`` when the nearest measured pixels on both sides
    lie within ``max_gap`` pixels and differ by at most ``edge_threshold``,
    else ``(0.0, False)``. One row or one column of :func:`fill_holes_nb`.
    """
    n = line.shape[0]
    lo = i - 1
    while lo >= 0 and i - lo <= max_gap and np.isnan(line[lo]):
        lo -= 1
    hi = i + 1
    while hi < n and hi - i <= max_gap and np.isnan(line[hi]):
        hi += 1
    if lo >= 0 and hi < n and i - lo <= max_gap and hi - i <= max_gap:
        dl = line[lo]
        dh = line[hi]
        if abs(dl - dh) <= edge_threshold:
            t = (i - lo) / (hi - lo)
            return dl + t * (dh - dl), True
    return 0.0, False


@njit(cache=True, parallel=True)
def fill_holes_nb(depth, max_gap, edge_threshold):
    """Fill NaN runs by linear interpolation along rows and columns.

    A missing pixel takes the linear interpolation between the nearest
    measured pixels on its left and right (and above and below) when both
    lie within ``max_gap`` pixels and differ by at most ``edge_threshold``
    metres; the row and column estimates are averaged. Anything else stays
    NaN, so a hole on a depth discontinuity is never bridged.
    """
    h, w = depth.shape
    out = depth.copy()
    for v in prange(h):
        for u in range(w):
            if not np.isnan(depth[v, u]):
                continue
            acc = 0.0
            cnt = 0
            val, ok = _bridge(depth[v, :], u, max_gap, edge_threshold)  # row
            if ok:
                acc += val
                cnt += 1
            val, ok = _bridge(depth[:, u], v, max_gap, edge_threshold)  # column
            if ok:
                acc += val
                cnt += 1
            if cnt > 0:
                out[v, u] = acc / cnt
    return out


def _interp_rows_np(depth, max_gap, edge_threshold):
    """Row-wise half of :func:`fill_holes_np`: (sum, count) per pixel."""
    h, w = depth.shape
    valid = ~np.isnan(depth)
    idx = np.broadcast_to(np.arange(w), (h, w))
    left = np.where(valid, idx, -1)
    left = np.maximum.accumulate(left, axis=1)
    # shift: nearest valid strictly left of a missing pixel is left itself
    right = np.where(valid, idx, w)
    right = np.minimum.accumulate(right[:, ::-1], axis=1)[:, ::-1]
    ok = (~valid) & (left >= 0) & (right < w)
    ok &= ((idx - left) <= max_gap) & ((right - idx) <= max_gap)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    lc = np.clip(left, 0, w - 1)
    rc = np.clip(right, 0, w - 1)
    dl = depth[rows, lc]
    dr = depth[rows, rc]
    with np.errstate(invalid="ignore"):
        ok &= np.abs(dl - dr) <= edge_threshold
        t = (idx - left) / np.maximum(right - left, 1)
        val = dl + t * (dr - dl)
    return np.where(ok, val, 0.0), ok.astype(np.int64)


def fill_holes_np(depth, max_gap, edge_threshold):
    """Numpy twin of :func:`fill_holes_nb`."""
    d = np.asarray(depth, dtype=np.float64)
    s1, c1 = _interp_rows_np(d, max_gap, edge_threshold)
    s2, c2 = _interp_rows_np(d.T, max_gap, edge_threshold)
    s = s1 + s2.T
    c = c1 + c2.T
    out = d.copy()
    fill = np.isnan(d) & (c > 0)
    out[fill] = s[fill] / c[fill]
    return out.astype(depth.dtype)


# --------------------------------------------------------------------------
# discontinuity-preserving smoothing
# --------------------------------------------------------------------------
@njit(cache=True, parallel=True)
def smooth_depth_nb(depth, radius, sigma, edge_threshold):
    """Gaussian smoothing restricted to neighbours within ``edge_threshold``.

    Each finite pixel becomes the Gaussian-weighted mean (spatial ``sigma``
    in pixels, window ``2 radius + 1``) of the finite neighbours whose depth
    differs from its own by at most ``edge_threshold`` metres, so values on
    either side of a depth discontinuity never mix. NaN stays NaN.
    """
    h, w = depth.shape
    out = np.empty_like(depth)
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    wt_tab = np.empty((2 * radius + 1, 2 * radius + 1))
    for dv in range(-radius, radius + 1):
        for du in range(-radius, radius + 1):
            wt_tab[dv + radius, du + radius] = np.exp(-(du * du + dv * dv) * inv2s2)
    for v in prange(h):
        for u in range(w):
            dc = depth[v, u]
            if np.isnan(dc):
                out[v, u] = dc
                continue
            acc = 0.0
            wsum = 0.0
            for dv in range(-radius, radius + 1):
                vv = v + dv
                if vv < 0 or vv >= h:
                    continue
                for du in range(-radius, radius + 1):
                    uu = u + du
                    if uu < 0 or uu >= w:
                        continue
                    d = depth[vv, uu]
                    if np.isnan(d) or abs(d - dc) > edge_threshold:
                        continue
                    wt = wt_tab[dv + radius, du + radius]
                    acc += wt * d
                    wsum += wt
            out[v, u] = acc / wsum
    return out


def smooth_depth_np(depth, radius, sigma, edge_threshold):
    """Numpy twin of :func:`smooth_depth_nb`."""
    d = np.asarray(depth, dtype=np.float64)
    acc = np.zeros_like(d)
    wsum = np.zeros_like(d)
    for dv in range(-radius, radius + 1):
        for du in range(-radius, radius + 1):
            s = shifted(d, dv, du)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(s) & (np.abs(s - d) <= edge_threshold)
            wt = np.exp(-(du * du + dv * dv) / (2.0 * sigma * sigma))
            acc += np.where(ok, wt * np.nan_to_num(s), 0.0)
            wsum += np.where(ok, wt, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(np.isfinite(d), acc / wsum, np.nan)
    return out.astype(depth.dtype)


# --------------------------------------------------------------------------
# nearest valid pixel (exact Euclidean, for filling maps)
# --------------------------------------------------------------------------
@njit(cache=True, parallel=True)
def nearest_valid_nb(valid):
    """Row and column of the nearest ``valid`` pixel of every pixel (exact Euclidean).

    Felzenszwalb & Huttenlocher's separable squared distance transform
    with the arg-min carried along: per column the nearest valid row, then
    per row the lower envelope of the parabolas ``(u - q)^2 + g(q)^2``.
    Valid pixels map to themselves; ties go to the first parabola of the
    envelope (so the index may differ from scipy's on exact ties, not the
    distance). ``valid`` must hold at least one True.
    """
    h, w = valid.shape
    nr = np.full((h, w), -1, dtype=np.int32)
    for u in prange(w):
        last = -1
        for v in range(h):
            if valid[v, u]:
                last = v
            nr[v, u] = last
        nxt = -1
        for v in range(h - 1, -1, -1):
            if valid[v, u]:
                nxt = v
            if nxt >= 0 and (nr[v, u] < 0 or nxt - v < v - nr[v, u]):
                nr[v, u] = nxt
    iv = np.empty((h, w), dtype=np.int32)
    iu = np.empty((h, w), dtype=np.int32)
    for v in prange(h):
        f = np.empty(w)
        loc = np.empty(w, dtype=np.int64)
        z = np.empty(w + 1)
        k = -1
        for q in range(w):
            if nr[v, q] < 0:
                continue
            d = np.float64(v - nr[v, q])
            f[q] = d * d + q * q
            if k < 0:
                k = 0
                loc[0] = q
                z[0] = -np.inf
                z[1] = np.inf
                continue
            s = (f[q] - f[loc[k]]) / (2.0 * (q - loc[k]))
            while s <= z[k]:
                k -= 1
                s = (f[q] - f[loc[k]]) / (2.0 * (q - loc[k]))
            k += 1
            loc[k] = q
            z[k] = s
            z[k + 1] = np.inf
        k = 0
        for x in range(w):
            while z[k + 1] < x:
                k += 1
            q = loc[k]
            iv[v, x] = nr[v, q]
            iu[v, x] = q
    return iv, iu


def nearest_valid_np(valid):
    """Numpy / scipy twin of :func:`nearest_valid_nb` (``distance_transform_edt`` indices)."""
    idx = ndimage.distance_transform_edt(~np.asarray(valid, bool), return_distances=False, return_indices=True)
    return idx[0].astype(np.int32), idx[1].astype(np.int32)
