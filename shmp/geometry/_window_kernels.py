"""Window plumbing shared by the normal and curvature kernels of :mod:`shmp.geometry`.

The block kernels (:func:`shmp.geometry._normal_kernels.normals_pca_nb`,
:func:`shmp.geometry._curvature_kernels.curvatures_weingarten_nb`) read
coordinate planes padded by the window's half side (:func:`padded_planes`)
and gate neighbours by range without a square root (:func:`range_gate`);
their numpy twins read shifted copies of the maps (:func:`shifted`).

The two block kernels share this plumbing and :func:`block_span`, but each
writes out its own accumulators (10 window sums for the normals, 22 for the
curvatures) as named unit-stride row views: that explicit form is what lets
LLVM vectorise the inner loop over a block's centre pixels, so the two
loops look alike line by line without being one loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = ["BLOCK", "block_span", "padded_planes", "range_gate", "shifted"]


BLOCK = 128  # centre pixels per block: the block's accumulators stay in L1


@njit(cache=True, inline="always")
def block_span(job, n_blocks, w):
    """Row ``v`` and columns ``u0:u1`` of block ``job`` of an image ``w`` pixels wide.

    The block kernels split every row into ``n_blocks = ceil(w / BLOCK)``
    blocks of :data:`BLOCK` centre pixels (the last one shorter) and run
    the ``h * n_blocks`` blocks in parallel.
    """
    v = job // n_blocks
    u0 = (job % n_blocks) * BLOCK
    return v, u0, min(w, u0 + BLOCK)


@njit(cache=True, parallel=True)
def padded_planes(points, normals, half, with_normals):
    """Coordinate planes padded by ``half``, squared range last (-1: no point).

    Planes are x, y, z (and the normal's three components when
    ``with_normals``) followed by ``|p|^2``; a pixel missing any of them
    keeps zeros and range -1, so the range gate of :func:`range_gate`
    rejects it without a branch in the kernels' inner loops.
    """
    h, w = points.shape[:2]
    hp = h + 2 * half
    wp = w + 2 * half
    last = 6 if with_normals else 3
    planes = np.zeros((last + 1, hp, wp), dtype=np.float32)
    for v in prange(hp):
        for u in range(wp):
            planes[last, v, u] = -1.0
    for v in prange(h):
        for u in range(w):
            x = points[v, u, 0]
            y = points[v, u, 1]
            z = points[v, u, 2]
            ok = np.isfinite(x) and np.isfinite(y) and np.isfinite(z)
            if with_normals:
                ok = (ok and np.isfinite(normals[v, u, 0]) and np.isfinite(normals[v, u, 1])
                      and np.isfinite(normals[v, u, 2]))
            if not ok:
                continue
            planes[0, v + half, u + half] = x
            planes[1, v + half, u + half] = y
            planes[2, v + half, u + half] = z
            if with_normals:
                planes[3, v + half, u + half] = normals[v, u, 0]
                planes[4, v + half, u + half] = normals[v, u, 1]
                planes[5, v + half, u + half] = normals[v, u, 2]
            planes[last, v + half, u + half] = x * x + y * y + z * z
    return planes


@njit(cache=True)
def range_gate(centre_r2, range_tol):
    """Squared-range bounds ``[(r - tol r)^2, (r + tol r)^2]`` of a block's centres.

    ``centre_r2`` are the centres' squared ranges (-1: no point, which gets
    the empty gate ``lo > hi``). A neighbour ``q`` passes when
    ``lo <= |q|^2 <= hi``, i.e. ``| |q| - |p| | <= range_tol |p|`` without
    a square root in the inner loop. Returns ``(lo2, hi2)``, float32 arrays
    of :data:`BLOCK` entries (those past ``len(centre_r2)`` unset).
    """
    lo2 = np.empty(BLOCK, dtype=np.float32)
    hi2 = np.empty(BLOCK, dtype=np.float32)
    for i in range(centre_r2.shape[0]):
        r2 = centre_r2[i]
        if r2 < 0:
            lo2[i] = np.float32(1.0)
            hi2[i] = np.float32(0.0)
        else:
            rc = np.sqrt(r2)
            tol = range_tol * rc
            lo2[i] = (rc - tol) * (rc - tol)
            hi2[i] = (rc + tol) * (rc + tol)
    return lo2, hi2


def shifted(a, dv, du, fill=np.nan):
    """``a`` shifted so that ``out[v, u] = a[v + dv, u + du]`` (``fill`` outside)."""
    h, w = a.shape[:2]
    out = np.full_like(a, fill)
    v0, v1 = max(0, -dv), min(h, h - dv)
    u0, u1 = max(0, -du), min(w, w - du)
    if v0 < v1 and u0 < u1:
        out[v0:v1, u0:u1] = a[v0 + dv:v1 + dv, u0 + du:u1 + du]
    return out
