"""Connectivity of RGB-D SLIC labels (the post-processing step of SLIC, thesis section 2.3).

:func:`enforce_connectivity_nb` relabels 4-connected components by a
union-find over horizontal runs and merges the small ones into a neighbour;
:func:`enforce_connectivity_np` is its plain-Python twin (small images only).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numba import njit

__all__ = ["enforce_connectivity_nb", "enforce_connectivity_np"]

@njit(cache=True, inline="always")
def _find(parent, i):
    """Root of run ``i`` with path halving."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def enforce_connectivity_nb(labels, min_size):
    """Relabel 4-connected components; merge those under ``min_size`` pixels into a neighbour.

    Components are visited in raster order of their first pixel and get
    consecutive new labels. A component smaller than ``min_size`` takes the
    new label of the pixel left of (else above) its first pixel, which was
    visited before; the first component of the image is never merged.
    Returns int32 labels ``0..n-1`` (those of :func:`enforce_connectivity_np`).

    Works on horizontal runs of one label: runs of consecutive rows that
    overlap and share the label are joined in a union-find whose root is the
    component's first run in raster order (the one holding its first pixel),
    so the pixels are read once and written once.
    """
    h, w = labels.shape
    n_max = h * w
    r_start = np.empty(n_max, dtype=np.int32)
    r_end = np.empty(n_max, dtype=np.int32)  # exclusive
    r_lab = np.empty(n_max, dtype=np.int32)
    row0 = np.empty(h + 1, dtype=np.int64)
    n = 0
    for v in range(h):
        row0[v] = n
        u = 0
        while u < w:
            lab = labels[v, u]
            u1 = u + 1
            while u1 < w and labels[v, u1] == lab:
                u1 += 1
            r_start[n] = u
            r_end[n] = u1
            r_lab[n] = lab
            n += 1
            u = u1
    row0[h] = n
    parent = np.arange(n).astype(np.int64)
    for v in range(1, h):
        i = row0[v - 1]
        i_end = row0[v]
        for j in range(row0[v], row0[v + 1]):
            # runs of the row above overlapping run j: start < r_end[j] and end > r_start[j]
            while i < i_end and r_end[i] <= r_start[j]:
                i += 1
            k = i
            while k < i_end and r_start[k] < r_end[j]:
                if r_lab[k] == r_lab[j]:
                    a = _find(parent, k)
                    b = _find(parent, j)
                    if a < b:
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
                k += 1
            # the last overlapping run may overlap run j + 1 as well
            if k > i:
                i = k - 1
    size = np.zeros(n, dtype=np.int64)
    for j in range(n):
        r = _find(parent, j)
        parent[j] = r
        size[r] += r_end[j] - r_start[j]
    final = np.empty(n, dtype=np.int32)
    nxt = 0
    v = 0
    for j in range(n):
        while row0[v + 1] <= j:
            v += 1
        r = parent[j]
        if r == j:
            if size[j] < min_size and (r_start[j] > 0 or v > 0):
                # left neighbour is run j - 1 of the same row, else the first run of the row above
                adj = j - 1 if r_start[j] > 0 else row0[v - 1]
                final[j] = final[parent[adj]]
            else:
                final[j] = nxt
                nxt += 1
        else:
            final[j] = final[r]
    out = np.empty((h, w), dtype=np.int32)
    v = 0
    for j in range(n):
        while row0[v + 1] <= j:
            v += 1
        f = final[j]
        for u in range(r_start[j], r_end[j]):
            out[v, u] = f
    return out


def enforce_connectivity_np(labels, min_size):
    """Plain-Python twin of :func:`enforce_connectivity_nb` (small images only)."""

    h, w = labels.shape
    out = np.full((h, w), -1, dtype=np.int32)
    nxt = 0
    for v0 in range(h):
        for u0 in range(w):
            if out[v0, u0] >= 0:
                continue
            lab = labels[v0, u0]
            adj = out[v0, u0 - 1] if u0 > 0 else (out[v0 - 1, u0] if v0 > 0 else -1)
            comp = [(v0, u0)]
            out[v0, u0] = nxt
            q = deque(comp)
            while q:
                v, u = q.popleft()
                for vv, uu in ((v, u + 1), (v + 1, u), (v, u - 1), (v - 1, u)):
                    if 0 <= vv < h and 0 <= uu < w and out[vv, uu] < 0 and labels[vv, uu] == lab:
                        out[vv, uu] = nxt
                        comp.append((vv, uu))
                        q.append((vv, uu))
            if len(comp) < min_size and adj >= 0:
                for v, u in comp:
                    out[v, u] = adj
            else:
                nxt += 1
    return out
