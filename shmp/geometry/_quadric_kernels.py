"""Numba kernel of the quadric curvature fit (:mod:`shmp.geometry.curvature`), with its numpy twin.

``method="quadric"`` of :func:`shmp.geometry.principal_curvatures`, the
accurate reference: a least-squares quadric in the tangent frame of each
pixel. :func:`curvatures_quadric_np` (``np.linalg.lstsq`` per pixel) is the
reference the tests compare against.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from shmp.geometry._curvature_kernels import tangent_basis, tangent_basis_np

__all__ = ["curvatures_quadric_nb", "curvatures_quadric_np"]


# --------------------------------------------------------------------------
# principal curvatures by a local quadric fit
# --------------------------------------------------------------------------
@njit(cache=True)
def _principal_from_quadric(A, B, C, D, E):
    """(k1, k2) of ``h = A a^2 + B ab + C b^2 + D a + E b + F`` at the origin.

    ``h`` is the height along the camera-facing normal; curvatures are the
    eigenvalues of ``-I^{-1} II`` so that a surface bending away from the
    viewer (a sphere seen from outside) is positive.
    """
    g = 1.0 + D * D + E * E
    sg = np.sqrt(g)
    # first and second fundamental forms
    e1 = 1.0 + D * D
    f1 = D * E
    g1 = 1.0 + E * E
    e2 = 2.0 * A / sg
    f2 = B / sg
    g2 = 2.0 * C / sg
    det1 = e1 * g1 - f1 * f1
    # Weingarten map W = I^{-1} II
    w00 = (g1 * e2 - f1 * f2) / det1
    w01 = (g1 * f2 - f1 * g2) / det1
    w10 = (e1 * f2 - f1 * e2) / det1
    w11 = (e1 * g2 - f1 * f2) / det1
    hm = -(w00 + w11) / 2.0
    km = w00 * w11 - w01 * w10
    disc = hm * hm - km
    if disc < 0.0:
        disc = 0.0
    r = np.sqrt(disc)
    return hm + r, hm - r


@njit(cache=True)
def _solve_spd6(M, rhs):
    """Solve ``M x = rhs`` for a 6x6 symmetric positive definite ``M`` (Cholesky).

    Returns False when ``M`` is not positive definite (degenerate window).
    """
    L = np.zeros((6, 6))
    for i in range(6):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 1e-12 * (M[i, i] + 1e-300):
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(6):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * rhs[k]
        rhs[i] = s / L[i, i]
    for i in range(5, -1, -1):
        s = rhs[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * rhs[k]
        rhs[i] = s / L[i, i]
    return True


@njit(cache=True, parallel=True)
def curvatures_quadric_nb(points, normals, half, range_tol, min_points):
    """Principal curvatures by least squares of a quadric in the tangent frame.

    For each pixel with a point and a normal, the gated neighbours (as in
    :func:`shmp.geometry._normal_kernels.normals_pca_nb`) are expressed in
    the frame ``(t1, t2, n)`` of the centre,
    ``h = A a^2 + B ab + C b^2 + D a + E b + F`` is fitted, and
    :func:`_principal_from_quadric` gives ``(k1, k2)``, ``k1 >= k2``.
    """
    h, w = points.shape[:2]
    k1 = np.full((h, w), np.nan, dtype=np.float32)
    k2 = np.full((h, w), np.nan, dtype=np.float32)
    win = 2 * half + 1
    for v in prange(h):
        la = np.empty(win * win)
        lb = np.empty(win * win)
        lh = np.empty(win * win)
        M = np.empty((6, 6))
        rhs = np.empty(6)
        mono = np.empty(6)
        for u in range(w):
            px = points[v, u, 0]
            nx = normals[v, u, 0]
            if np.isnan(px) or np.isnan(nx):
                continue
            py = points[v, u, 1]
            pz = points[v, u, 2]
            ny = normals[v, u, 1]
            nz = normals[v, u, 2]
            t1x, t1y, t1z, t2x, t2y, t2z = tangent_basis(nx, ny, nz)
            rc = np.sqrt(px * px + py * py + pz * pz)
            tol = range_tol * rc
            lo2 = (rc - tol) * (rc - tol)
            hi2 = (rc + tol) * (rc + tol)
            n = 0
            sc = 0.0
            for vv in range(max(0, v - half), min(h, v + half + 1)):
                for uu in range(max(0, u - half), min(w, u + half + 1)):
                    qx = points[vv, uu, 0]
                    if np.isnan(qx):
                        continue
                    qy = points[vv, uu, 1]
                    qz = points[vv, uu, 2]
                    rq2 = qx * qx + qy * qy + qz * qz
                    if rq2 < lo2 or rq2 > hi2:  # |rq - rc| > tol without a sqrt
                        continue
                    dx = qx - px
                    dy = qy - py
                    dz = qz - pz
                    a = dx * t1x + dy * t1y + dz * t1z
                    b = dx * t2x + dy * t2y + dz * t2z
                    la[n] = a
                    lb[n] = b
                    lh[n] = dx * nx + dy * ny + dz * nz
                    sc += a * a + b * b
                    n += 1
            if n < min_points or sc <= 0.0:
                continue
            s = np.sqrt(sc / n)  # scale that conditions the normal equations
            M[:, :] = 0.0
            rhs[:] = 0.0
            for i in range(n):
                a = la[i] / s
                b = lb[i] / s
                mono[0] = a * a
                mono[1] = a * b
                mono[2] = b * b
                mono[3] = a
                mono[4] = b
                mono[5] = 1.0
                hh = lh[i] / s
                for r in range(6):
                    rhs[r] += mono[r] * hh
                    for c in range(r + 1):
                        M[r, c] += mono[r] * mono[c]
            for r in range(6):
                for c in range(r + 1, 6):
                    M[r, c] = M[c, r]
            if not _solve_spd6(M, rhs):
                continue
            # back to metric units: h/s = A' (a/s)^2 + ... -> A = A'/s
            c1, c2 = _principal_from_quadric(rhs[0] / s, rhs[1] / s, rhs[2] / s, rhs[3], rhs[4])
            k1[v, u] = c1
            k2[v, u] = c2
    return k1, k2


def curvatures_quadric_np(points, normals, half, range_tol, min_points):
    """Numpy twin of :func:`curvatures_quadric_nb` (``np.linalg.lstsq`` per pixel).

    Meant for small test images: it loops over pixels in Python.
    """
    p = np.asarray(points, dtype=np.float64)
    nr = np.asarray(normals, dtype=np.float64)
    h, w = p.shape[:2]
    k1 = np.full((h, w), np.nan, dtype=np.float32)
    k2 = np.full((h, w), np.nan, dtype=np.float32)
    rng = np.linalg.norm(p, axis=2)
    for v in range(h):
        for u in range(w):
            if not (np.isfinite(p[v, u, 0]) and np.isfinite(nr[v, u, 0])):
                continue
            n = nr[v, u]
            t1, t2 = tangent_basis_np(n[None])
            q = p[max(0, v - half):v + half + 1, max(0, u - half):u + half + 1].reshape(-1, 3)
            rq = rng[max(0, v - half):v + half + 1, max(0, u - half):u + half + 1].ravel()
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(rq) & (np.abs(rq - rng[v, u]) <= range_tol * rng[v, u])
            d = q[ok] - p[v, u]
            if len(d) < min_points:
                continue
            a = d @ t1[0]
            b = d @ t2[0]
            hh = d @ n
            X = np.stack([a * a, a * b, b * b, a, b, np.ones_like(a)], axis=1)
            if np.linalg.matrix_rank(X) < 6:
                continue
            coef = np.linalg.lstsq(X, hh, rcond=None)[0]
            A, B, C, D, E = coef[:5]
            I = np.array([[1 + D * D, D * E], [D * E, 1 + E * E]])
            II = np.array([[2 * A, B], [B, 2 * C]]) / np.sqrt(1 + D * D + E * E)
            ev = np.linalg.eigvals(-np.linalg.solve(I, II)).real
            k1[v, u], k2[v, u] = ev.max(), ev.min()
    return k1, k2
