"""Numba kernels of :mod:`shmp.geometry.normals`, each with a numpy twin.

The ``*_nb`` functions are the compiled kernels :func:`shmp.geometry.surface_normals`
calls; the ``*_np`` functions compute the same quantity with vectorised
numpy (``np.linalg.eigh``) and are the references the tests compare
against. Kernels receive contiguous arrays of a known dtype; validation
happens in :mod:`shmp.geometry.normals`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from shmp.geometry._window_kernels import BLOCK, block_span, padded_planes, range_gate, shifted

__all__ = [
    "smallest_eigvec_sym3",
    "normals_pca_nb",
    "normals_pca_np",
    "MOMENT_PAIRS",
    "normals_from_moments_nb",
    "normals_from_moments_np",
]


# --------------------------------------------------------------------------
# normals by PCA with range gating
# --------------------------------------------------------------------------
@njit(cache=True)
def smallest_eigvec_sym3(c00, c01, c02, c11, c12, c22):
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix.

    Closed-form eigenvalues (trigonometric solution of the characteristic
    cubic), then the eigenvector as the largest cross product of two rows
    of ``C - lambda I``. Returns NaNs for a zero matrix.
    """
    p1 = c01 * c01 + c02 * c02 + c12 * c12
    q = (c00 + c11 + c22) / 3.0
    a00 = c00 - q
    a11 = c11 - q
    a22 = c22 - q
    p2 = a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * p1
    if p2 <= 0.0:
        return np.nan, np.nan, np.nan
    p = np.sqrt(p2 / 6.0)
    b00 = a00 / p
    b11 = a11 / p
    b22 = a22 / p
    b01 = c01 / p
    b02 = c02 / p
    b12 = c12 / p
    detb = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
            + b02 * (b01 * b12 - b11 * b02))
    r = detb / 2.0
    if r <= -1.0:
        phi = np.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = np.arccos(r) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)  # smallest
    # rows of M = C - lam I
    m00 = c00 - lam
    m11 = c11 - lam
    m22 = c22 - lam
    # cross products of row pairs
    x0 = c01 * c12 - c02 * m11
    y0 = c02 * c01 - m00 * c12
    z0 = m00 * m11 - c01 * c01
    x1 = c01 * m22 - c02 * c12
    y1 = c02 * c02 - m00 * m22
    z1 = m00 * c12 - c01 * c02
    x2 = m11 * m22 - c12 * c12
    y2 = c12 * c02 - c01 * m22
    z2 = c01 * c12 - m11 * c02
    n0 = x0 * x0 + y0 * y0 + z0 * z0
    n1 = x1 * x1 + y1 * y1 + z1 * z1
    n2 = x2 * x2 + y2 * y2 + z2 * z2
    if n0 >= n1 and n0 >= n2:
        x, y, z, nn = x0, y0, z0, n0
    elif n1 >= n2:
        x, y, z, nn = x1, y1, z1, n1
    else:
        x, y, z, nn = x2, y2, z2, n2
    if nn <= 0.0:
        return np.nan, np.nan, np.nan
    s = 1.0 / np.sqrt(nn)
    return x * s, y * s, z * s


@njit(cache=True, parallel=True)
def normals_pca_nb(points, half, range_tol, min_points):
    """PCA normals over a ``(2 half + 1)^2`` window with range gating.

    Only neighbours whose range ``|q|`` lies within ``range_tol`` times the
    centre's range of it are used, and at least ``min_points`` of them
    (the centre included). The normal is the eigenvector of the smallest
    eigenvalue of their covariance (:func:`smallest_eigvec_sym3`), flipped
    to face the camera (``n . p < 0``). Pixels without a point or with too
    few neighbours get NaN.

    The gated sums of ``q - p`` and of their products are accumulated
    offset by offset over blocks of a row (float32, branch-free: LLVM
    vectorises the loop over the block's centre pixels), rows in parallel;
    the covariance and its eigenvector are then formed in float64.
    """
    h, w = points.shape[:2]
    out = np.full((h, w, 3), np.nan, dtype=np.float32)
    planes = padded_planes(points, points, half, False)
    PX = planes[0]
    PY = planes[1]
    PZ = planes[2]
    PR = planes[3]
    nb = (w + BLOCK - 1) // BLOCK
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for job in prange(h * nb):
        v, u0, u1 = block_span(job, nb, w)
        m = u1 - u0
        acc = np.zeros((10, BLOCK), dtype=np.float32)
        lo2, hi2 = range_gate(PR[v + half, u0 + half:u1 + half], range_tol)
        cx = PX[v + half, u0 + half:u1 + half]
        cy = PY[v + half, u0 + half:u1 + half]
        cz = PZ[v + half, u0 + half:u1 + half]
        a_n = acc[0]
        a_x = acc[1]
        a_y = acc[2]
        a_z = acc[3]
        a_xx = acc[4]
        a_xy = acc[5]
        a_xz = acc[6]
        a_yy = acc[7]
        a_yz = acc[8]
        a_zz = acc[9]
        win = 2 * half + 1
        for dv in range(0, win, 2):
            two = dv + 1 < win  # rows dv and dv + 1 in one pass: half the accumulator traffic
            dv2 = dv + 1 if two else dv
            g2s = one if two else zero
            for du in range(win):
                qx = PX[v + dv, u0 + du:u1 + du]
                qy = PY[v + dv, u0 + du:u1 + du]
                qz = PZ[v + dv, u0 + du:u1 + du]
                qr = PR[v + dv, u0 + du:u1 + du]
                sx = PX[v + dv2, u0 + du:u1 + du]
                sy = PY[v + dv2, u0 + du:u1 + du]
                sz = PZ[v + dv2, u0 + du:u1 + du]
                sr = PR[v + dv2, u0 + du:u1 + du]
                for i in range(m):
                    lo = lo2[i]
                    hi = hi2[i]
                    r2 = qr[i]
                    g = one if (r2 >= lo) & (r2 <= hi) else zero
                    r2 = sr[i]
                    g2 = g2s if (r2 >= lo) & (r2 <= hi) else zero
                    dx = (qx[i] - cx[i]) * g
                    dy = (qy[i] - cy[i]) * g
                    dz = (qz[i] - cz[i]) * g
                    ex = (sx[i] - cx[i]) * g2
                    ey = (sy[i] - cy[i]) * g2
                    ez = (sz[i] - cz[i]) * g2
                    a_n[i] += g + g2
                    a_x[i] += dx + ex
                    a_y[i] += dy + ey
                    a_z[i] += dz + ez
                    a_xx[i] += dx * dx + ex * ex
                    a_xy[i] += dx * dy + ex * ey
                    a_xz[i] += dx * dz + ex * ez
                    a_yy[i] += dy * dy + ey * ey
                    a_yz[i] += dy * dz + ey * ez
                    a_zz[i] += dz * dz + ez * ez
        for i in range(m):
            n = a_n[i]
            if n < min_points:
                continue
            fn = np.float64(n)
            mx = np.float64(a_x[i]) / fn
            my = np.float64(a_y[i]) / fn
            mz = np.float64(a_z[i]) / fn
            nx, ny, nz = smallest_eigvec_sym3(
                np.float64(a_xx[i]) / fn - mx * mx, np.float64(a_xy[i]) / fn - mx * my,
                np.float64(a_xz[i]) / fn - mx * mz, np.float64(a_yy[i]) / fn - my * my,
                np.float64(a_yz[i]) / fn - my * mz, np.float64(a_zz[i]) / fn - mz * mz)
            if np.isnan(nx):
                continue
            px = cx[i]
            py = cy[i]
            pz = cz[i]
            if nx * px + ny * py + nz * pz > 0.0:
                nx, ny, nz = -nx, -ny, -nz
            out[v, u0 + i, 0] = nx
            out[v, u0 + i, 1] = ny
            out[v, u0 + i, 2] = nz
    return out


def _window_moments_np(points, half, range_tol):
    """Per-pixel count and first/second moments of the gated neighbours.

    Returns ``n`` (H, W), ``s`` (H, W, 3) sums of ``q - p`` and ``ss``
    (H, W, 3, 3) sums of their outer products (float64).
    """
    p = np.asarray(points, dtype=np.float64)
    h, w = p.shape[:2]
    rc = np.linalg.norm(p, axis=2)
    n = np.zeros((h, w))
    s = np.zeros((h, w, 3))
    ss = np.zeros((h, w, 3, 3))
    for dv in range(-half, half + 1):
        for du in range(-half, half + 1):
            q = shifted(p, dv, du)
            rq = np.linalg.norm(q, axis=2)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(rq) & np.isfinite(rc) & (np.abs(rq - rc) <= range_tol * rc)
            d = np.where(ok[..., None], q - p, 0.0)
            n += ok
            s += d
            ss += d[..., :, None] * d[..., None, :]
    return n, s, ss


def normals_pca_np(points, half, range_tol, min_points):
    """Numpy twin of :func:`normals_pca_nb` (eigenvectors by ``np.linalg.eigh``)."""
    p = np.asarray(points, dtype=np.float64)
    n, s, ss = _window_moments_np(p, half, range_tol)
    ok = np.isfinite(p[..., 0]) & (n >= min_points)
    out = np.full(p.shape, np.nan, dtype=np.float32)
    if not ok.any():
        return out
    nn = n[ok][:, None]
    m = s[ok] / nn
    cov = ss[ok] / nn[..., None] - m[:, :, None] * m[:, None, :]
    evals, evecs = np.linalg.eigh(cov)
    nrm = evecs[:, :, 0]
    flip = np.sum(nrm * p[ok], axis=1) > 0
    nrm[flip] *= -1
    good = evals[:, -1] > 0  # a zero covariance has no normal
    nrm[~good] = np.nan
    out[ok] = nrm
    return out


# --------------------------------------------------------------------------
# normals from window moments (box filters, no range gate)
# --------------------------------------------------------------------------
#: Index pairs of the six second moments ``ss`` (xx, xy, xz, yy, yz, zz).
MOMENT_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@njit(cache=True, parallel=True)
def normals_from_moments_nb(n, s, ss, points, min_points):
    """Normals from window moments (count ``n``, sums ``s`` (3, H, W), products ``ss`` (6, H, W)).

    ``ss`` holds the sums of xx, xy, xz, yy, yz, zz. Same orientation and
    NaN rules as :func:`normals_pca_nb`; reference: ``np.linalg.eigh`` in
    :func:`normals_from_moments_np`.
    """
    h, w = n.shape
    out = np.full((h, w, 3), np.nan, dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            c = n[v, u]
            if np.isnan(points[v, u, 0]) or c < min_points:
                continue
            mx = s[0, v, u] / c
            my = s[1, v, u] / c
            mz = s[2, v, u] / c
            nx, ny, nz = smallest_eigvec_sym3(
                ss[0, v, u] / c - mx * mx, ss[1, v, u] / c - mx * my, ss[2, v, u] / c - mx * mz,
                ss[3, v, u] / c - my * my, ss[4, v, u] / c - my * mz, ss[5, v, u] / c - mz * mz)
            if np.isnan(nx):
                continue
            if nx * points[v, u, 0] + ny * points[v, u, 1] + nz * points[v, u, 2] > 0.0:
                nx, ny, nz = -nx, -ny, -nz
            out[v, u, 0] = nx
            out[v, u, 1] = ny
            out[v, u, 2] = nz
    return out


def normals_from_moments_np(n, s, ss, points, min_points):
    """Numpy twin of :func:`normals_from_moments_nb` (eigenvectors by ``np.linalg.eigh``)."""
    p = points
    valid = np.isfinite(p[..., 0])
    ok = valid & (n >= min_points)
    out = np.full(p.shape, np.nan, dtype=np.float32)
    if not ok.any():
        return out
    nn = n[ok]
    mu = s[:, ok].T / nn[:, None]
    cov = np.empty((len(nn), 3, 3))
    for (i, j), m in zip(MOMENT_PAIRS, ss):
        c = m[ok] / nn - mu[:, i] * mu[:, j]
        cov[:, i, j] = c
        cov[:, j, i] = c
    evals, evecs = np.linalg.eigh(cov)
    nrm = evecs[:, :, 0]
    nrm[np.sum(nrm * p[ok], axis=1) > 0] *= -1
    nrm[~(evals[:, -1] > 0)] = np.nan
    out[ok] = nrm
    return out
