"""Numba kernels of :mod:`shmp.geometry`, each with a pure-numpy twin.

The ``*_nb`` functions are the compiled kernels the public API calls; the
``*_np`` functions compute the same quantity with vectorised numpy and are
the references the tests compare against. Kernels receive contiguous arrays
of a known dtype; validation happens in :mod:`shmp.geometry`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "fill_holes_nb",
    "fill_holes_np",
    "smooth_depth_nb",
    "smooth_depth_np",
    "normals_pca_nb",
    "normals_pca_np",
    "smallest_eigvec_sym3",
    "curvatures_quadric_nb",
    "curvatures_quadric_np",
    "normals_from_moments_nb",
    "srgb_linear_np",
    "lab_from_linear_nb",
    "lab_from_linear_np",
    "LAB_MATRIX",
]


# --------------------------------------------------------------------------
# hole filling
# --------------------------------------------------------------------------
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
            # row
            l = u - 1
            while l >= 0 and u - l <= max_gap and np.isnan(depth[v, l]):
                l -= 1
            r = u + 1
            while r < w and r - u <= max_gap and np.isnan(depth[v, r]):
                r += 1
            if l >= 0 and r < w and u - l <= max_gap and r - u <= max_gap:
                dl = depth[v, l]
                dr = depth[v, r]
                if abs(dl - dr) <= edge_threshold:
                    t = (u - l) / (r - l)
                    acc += dl + t * (dr - dl)
                    cnt += 1
            # column
            a = v - 1
            while a >= 0 and v - a <= max_gap and np.isnan(depth[a, u]):
                a -= 1
            b = v + 1
            while b < h and b - v <= max_gap and np.isnan(depth[b, u]):
                b += 1
            if a >= 0 and b < h and v - a <= max_gap and b - v <= max_gap:
                da = depth[a, u]
                db = depth[b, u]
                if abs(da - db) <= edge_threshold:
                    t = (v - a) / (b - a)
                    acc += da + t * (db - da)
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


def _shifted(a, dv, du, fill=np.nan):
    """``a`` shifted so that ``out[v, u] = a[v + dv, u + du]`` (``fill`` outside)."""
    h, w = a.shape[:2]
    out = np.full_like(a, fill)
    v0, v1 = max(0, -dv), min(h, h - dv)
    u0, u1 = max(0, -du), min(w, w - du)
    if v0 < v1 and u0 < u1:
        out[v0:v1, u0:u1] = a[v0 + dv:v1 + dv, u0 + du:u1 + du]
    return out


def smooth_depth_np(depth, radius, sigma, edge_threshold):
    """Numpy twin of :func:`smooth_depth_nb`."""
    d = np.asarray(depth, dtype=np.float64)
    acc = np.zeros_like(d)
    wsum = np.zeros_like(d)
    for dv in range(-radius, radius + 1):
        for du in range(-radius, radius + 1):
            s = _shifted(d, dv, du)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(s) & (np.abs(s - d) <= edge_threshold)
            wt = np.exp(-(du * du + dv * dv) / (2.0 * sigma * sigma))
            acc += np.where(ok, wt * np.nan_to_num(s), 0.0)
            wsum += np.where(ok, wt, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(np.isfinite(d), acc / wsum, np.nan)
    return out.astype(depth.dtype)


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
    eigenvalue of their covariance, flipped to face the camera
    (``n . p < 0``). Pixels without a point or with too few neighbours get
    NaN.
    """
    h, w = points.shape[:2]
    out = np.full((h, w, 3), np.nan, dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            px = points[v, u, 0]
            if np.isnan(px):
                continue
            py = points[v, u, 1]
            pz = points[v, u, 2]
            rc = np.sqrt(px * px + py * py + pz * pz)
            tol = range_tol * rc
            lo2 = (rc - tol) * (rc - tol)
            hi2 = (rc + tol) * (rc + tol)
            n = 0
            sx = sy = sz = 0.0
            sxx = sxy = sxz = syy = syz = szz = 0.0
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
                    n += 1
                    sx += dx
                    sy += dy
                    sz += dz
                    sxx += dx * dx
                    sxy += dx * dy
                    sxz += dx * dz
                    syy += dy * dy
                    syz += dy * dz
                    szz += dz * dz
            if n < min_points:
                continue
            mx = sx / n
            my = sy / n
            mz = sz / n
            nx, ny, nz = smallest_eigvec_sym3(
                sxx / n - mx * mx, sxy / n - mx * my, sxz / n - mx * mz,
                syy / n - my * my, syz / n - my * mz, szz / n - mz * mz)
            if np.isnan(nx):
                continue
            if nx * px + ny * py + nz * pz > 0.0:
                nx, ny, nz = -nx, -ny, -nz
            out[v, u, 0] = nx
            out[v, u, 1] = ny
            out[v, u, 2] = nz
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
            q = _shifted(p, dv, du)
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
# principal curvatures by a local quadric fit
# --------------------------------------------------------------------------
@njit(cache=True)
def _tangent_basis(nx, ny, nz):
    """Two unit tangents ``t1, t2`` with ``(t1, t2, n)`` right-handed."""
    ax = abs(nx)
    ay = abs(ny)
    az = abs(nz)
    # cross n with the axis least aligned with it
    if ax <= ay and ax <= az:
        ex, ey, ez = 1.0, 0.0, 0.0
    elif ay <= az:
        ex, ey, ez = 0.0, 1.0, 0.0
    else:
        ex, ey, ez = 0.0, 0.0, 1.0
    t1x = ny * ez - nz * ey
    t1y = nz * ex - nx * ez
    t1z = nx * ey - ny * ex
    s = 1.0 / np.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
    t1x *= s
    t1y *= s
    t1z *= s
    t2x = ny * t1z - nz * t1y
    t2y = nz * t1x - nx * t1z
    t2z = nx * t1y - ny * t1x
    return t1x, t1y, t1z, t2x, t2y, t2z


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
    :func:`normals_pca_nb`) are expressed in the frame ``(t1, t2, n)`` of
    the centre, ``h = A a^2 + B ab + C b^2 + D a + E b + F`` is fitted, and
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
            t1x, t1y, t1z, t2x, t2y, t2z = _tangent_basis(nx, ny, nz)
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


def _tangent_basis_np(n):
    """Vectorised :func:`_tangent_basis` for an (N, 3) array of unit normals."""
    an = np.abs(n)
    e = np.zeros_like(n)
    i0 = (an[:, 0] <= an[:, 1]) & (an[:, 0] <= an[:, 2])
    i1 = ~i0 & (an[:, 1] <= an[:, 2])
    i2 = ~i0 & ~i1
    e[i0, 0] = 1.0
    e[i1, 1] = 1.0
    e[i2, 2] = 1.0
    t1 = np.cross(n, e)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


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
            t1, t2 = _tangent_basis_np(n[None])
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


# --------------------------------------------------------------------------
# sRGB -> CIELAB (D65), constants of skimage.color
# --------------------------------------------------------------------------
_XYZ_FROM_RGB = np.array([[0.412453, 0.357580, 0.180423],
                          [0.212671, 0.715160, 0.072169],
                          [0.019334, 0.119193, 0.950227]])
_WHITE_D65 = np.array([0.95047, 1.0, 1.08883])
#: rows: X/Xn, Y/Yn, Z/Zn from linear RGB
LAB_MATRIX = _XYZ_FROM_RGB / _WHITE_D65[:, None]


def srgb_linear_np(c):
    """sRGB companding inverse of values in [0, 1] (float64)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c > 0.04045, ((c + 0.055) / 1.055) ** 2.4, c / 12.92)


@njit(cache=True, inline="always")
def _cbrt_pos(t):
    """Cube root of ``t > 0``: range reduction to [1/8, 1], a quadratic guess
    and two Halley steps (relative error ~1e-13; faster than libm cbrt)."""
    s = 1.0
    while t < 0.125:
        t *= 8.0
        s *= 0.5
    while t > 1.0:
        t *= 0.125
        s *= 2.0
    y = 0.41034846 + t * (0.94989531 - 0.3711107 * t)
    y3 = y * y * y
    y = y * (y3 + 2.0 * t) / (2.0 * y3 + t)
    y3 = y * y * y
    y = y * (y3 + 2.0 * t) / (2.0 * y3 + t)
    return s * y


@njit(cache=True, inline="always")
def _lab_f(t):
    if t > 0.008856:
        return _cbrt_pos(t)
    return 7.787 * t + 16.0 / 116.0


@njit(cache=True, parallel=True)
def lab_from_linear_nb(lin_u8_lut, rgb_u8, M):
    """CIELAB of a uint8 sRGB image through a 256-entry linearisation table."""
    h, w = rgb_u8.shape[:2]
    out = np.empty((h, w, 3), dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            r = lin_u8_lut[rgb_u8[v, u, 0]]
            g = lin_u8_lut[rgb_u8[v, u, 1]]
            b = lin_u8_lut[rgb_u8[v, u, 2]]
            fx = _lab_f(M[0, 0] * r + M[0, 1] * g + M[0, 2] * b)
            fy = _lab_f(M[1, 0] * r + M[1, 1] * g + M[1, 2] * b)
            fz = _lab_f(M[2, 0] * r + M[2, 1] * g + M[2, 2] * b)
            out[v, u, 0] = 116.0 * fy - 16.0
            out[v, u, 1] = 500.0 * (fx - fy)
            out[v, u, 2] = 200.0 * (fy - fz)
    return out


def lab_from_linear_np(lin):
    """Numpy twin: CIELAB of linear RGB (H, W, 3) in [0, 1]."""
    xyz = np.asarray(lin, dtype=np.float64) @ LAB_MATRIX.T
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16.0 / 116.0)
    lab = np.empty(xyz.shape, dtype=np.float32)
    lab[..., 0] = 116.0 * f[..., 1] - 16.0
    lab[..., 1] = 500.0 * (f[..., 0] - f[..., 1])
    lab[..., 2] = 200.0 * (f[..., 1] - f[..., 2])
    return lab


@njit(cache=True, parallel=True)
def normals_from_moments_nb(n, s, ss, points, min_points):
    """Normals from window moments (count ``n``, sums ``s`` (3, H, W), products ``ss`` (6, H, W)).

    ``ss`` holds the sums of xx, xy, xz, yy, yz, zz. Same orientation and
    NaN rules as :func:`normals_pca_nb`; reference: ``np.linalg.eigh`` in
    :func:`shmp.geometry._normals_box` with ``use_numba=False``.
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
