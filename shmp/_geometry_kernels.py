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
    "curvatures_weingarten_nb",
    "curvatures_weingarten_np",
    "nearest_valid_nb",
    "nearest_valid_np",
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


# --------------------------------------------------------------------------
# windowed sums by shift-and-accumulate (vectorised over a row)
# --------------------------------------------------------------------------
_BLOCK = 128  # centre pixels per block: the block's accumulators stay in L1


@njit(cache=True, parallel=True)
def _padded_planes(points, normals, half, with_normals):
    """Coordinate planes padded by ``half``, squared range last (-1: no point).

    Planes are x, y, z (and the normal's three components when
    ``with_normals``) followed by ``|p|^2``; a pixel missing any of them
    keeps zeros and range -1, so the range gate of :func:`_range_gate`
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
def _range_gate(centre_r2, range_tol, lo2, hi2):
    """Squared-range bounds ``[(r - tol r)^2, (r + tol r)^2]`` of a block's centres.

    ``centre_r2`` are the centres' squared ranges (-1: no point, which gets
    the empty gate ``lo > hi``). A neighbour ``q`` passes when
    ``lo <= |q|^2 <= hi``, i.e. ``| |q| - |p| | <= range_tol |p|`` without
    a square root in the inner loop.
    """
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
    planes = _padded_planes(points, points, half, False)
    PX = planes[0]
    PY = planes[1]
    PZ = planes[2]
    PR = planes[3]
    nb = (w + _BLOCK - 1) // _BLOCK
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for job in prange(h * nb):
        v = job // nb
        u0 = (job % nb) * _BLOCK
        u1 = min(w, u0 + _BLOCK)
        m = u1 - u0
        acc = np.zeros((10, _BLOCK), dtype=np.float32)
        cx = PX[v + half, u0 + half:u1 + half]
        cy = PY[v + half, u0 + half:u1 + half]
        cz = PZ[v + half, u0 + half:u1 + half]
        lo2 = np.empty(_BLOCK, dtype=np.float32)
        hi2 = np.empty(_BLOCK, dtype=np.float32)
        _range_gate(PR[v + half, u0 + half:u1 + half], range_tol, lo2, hi2)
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
# principal curvatures from the normal field (fast default)
# --------------------------------------------------------------------------
@njit(cache=True)
def _principal_from_sums(n, sp, sn, spp, spn, nx, ny, nz):
    """(k1, k2) from the gated window sums of :func:`curvatures_weingarten_nb`.

    ``sp``, ``sn`` (3,) are the sums of ``dp = q - p`` and ``dn = n_q - n_p``,
    ``spp`` (6,) of ``dp dp^T`` (xx, xy, xz, yy, yz, zz) and ``spn`` (9,) of
    ``dp dn^T`` (row-major). The centred covariances are projected on the
    tangent frame ``(t1, t2)`` of the centre normal, ``W`` minimising
    ``sum |dn_t - W dp_t|^2`` is ``B^T A^{-1}`` (``A`` the covariance of
    ``dp_t``, ``B`` the cross-covariance of ``dp_t`` and ``dn_t``), and the
    curvatures are the eigenvalues of its symmetric part. NaN when the
    tangent positions are (nearly) collinear.
    """
    t1x, t1y, t1z, t2x, t2y, t2z = _tangent_basis(nx, ny, nz)
    fn = np.float64(n)
    m0 = sp[0] / fn
    m1 = sp[1] / fn
    m2 = sp[2] / fn
    q0 = sn[0] / fn
    q1 = sn[1] / fn
    q2 = sn[2] / fn
    c00 = spp[0] / fn - m0 * m0
    c01 = spp[1] / fn - m0 * m1
    c02 = spp[2] / fn - m0 * m2
    c11 = spp[3] / fn - m1 * m1
    c12 = spp[4] / fn - m1 * m2
    c22 = spp[5] / fn - m2 * m2
    # Cpp t1, Cpp t2
    u0 = c00 * t1x + c01 * t1y + c02 * t1z
    u1 = c01 * t1x + c11 * t1y + c12 * t1z
    u2 = c02 * t1x + c12 * t1y + c22 * t1z
    w0 = c00 * t2x + c01 * t2y + c02 * t2z
    w1 = c01 * t2x + c11 * t2y + c12 * t2z
    w2 = c02 * t2x + c12 * t2y + c22 * t2z
    a00 = t1x * u0 + t1y * u1 + t1z * u2
    a01 = t1x * w0 + t1y * w1 + t1z * w2
    a11 = t2x * w0 + t2y * w1 + t2z * w2
    det = a00 * a11 - a01 * a01
    tr = a00 + a11
    if not (det > 1e-6 * tr * tr):
        return np.nan, np.nan
    # cross-covariance D = Cpn (3x3), B_ij = t_i^T D t_j
    d00 = spn[0] / fn - m0 * q0
    d01 = spn[1] / fn - m0 * q1
    d02 = spn[2] / fn - m0 * q2
    d10 = spn[3] / fn - m1 * q0
    d11 = spn[4] / fn - m1 * q1
    d12 = spn[5] / fn - m1 * q2
    d20 = spn[6] / fn - m2 * q0
    d21 = spn[7] / fn - m2 * q1
    d22 = spn[8] / fn - m2 * q2
    e0 = d00 * t1x + d01 * t1y + d02 * t1z  # D t1
    e1 = d10 * t1x + d11 * t1y + d12 * t1z
    e2 = d20 * t1x + d21 * t1y + d22 * t1z
    f0 = d00 * t2x + d01 * t2y + d02 * t2z  # D t2
    f1 = d10 * t2x + d11 * t2y + d12 * t2z
    f2 = d20 * t2x + d21 * t2y + d22 * t2z
    b00 = t1x * e0 + t1y * e1 + t1z * e2
    b01 = t1x * f0 + t1y * f1 + t1z * f2
    b10 = t2x * e0 + t2y * e1 + t2z * e2
    b11 = t2x * f0 + t2y * f1 + t2z * f2
    i00 = a11 / det
    i01 = -a01 / det
    i11 = a00 / det
    w00 = b00 * i00 + b10 * i01
    w01 = b00 * i01 + b10 * i11
    w10 = b01 * i00 + b11 * i01
    w11 = b01 * i01 + b11 * i11
    hm = 0.5 * (w00 + w11)
    hd = 0.5 * (w00 - w11)
    s = 0.5 * (w01 + w10)
    r = np.sqrt(hd * hd + s * s)
    return hm + r, hm - r


@njit(cache=True, parallel=True)
def curvatures_weingarten_nb(points, normals, half, range_tol, min_points, step):
    """Principal curvatures from a least-squares fit of the normal field.

    For each pixel with a point and a normal, the gated neighbours (range
    gate as in :func:`normals_pca_nb`) that have a normal give the pairs
    ``(dp, dn) = (q - p, n_q - n_p)``; the 2x2 map ``W`` with
    ``dn_t ~ W dp_t`` in the centre's tangent frame (the Weingarten map,
    ``dn = W dp`` on a smooth surface) is fitted by least squares and
    ``(k1, k2)`` are the eigenvalues of its symmetric part
    (:func:`_principal_from_sums`). With camera-facing normals a sphere
    seen from outside has ``n = (p - c) / r``, so ``dn = dp / r``: positive
    curvature, the convention of :func:`curvatures_quadric_nb`.

    Only every ``step``-th row and column of the window is read (offsets
    ``-half, -half + step, ...``; ``step = 2`` on an 11x11 window reads the
    36 offsets +-1, +-3, +-5): a linear fit needs the window's extent, not
    every pixel, and the PCA normals are already smooth at that scale.

    The 22 window sums (count, ``dp``, ``dn``, ``dp dp^T``, ``dp dn^T``)
    are accumulated offset by offset over blocks of a row in float32,
    branch-free and vectorised, rows in parallel; the solve is float64.
    """
    h, w = points.shape[:2]
    k1 = np.full((h, w), np.nan, dtype=np.float32)
    k2 = np.full((h, w), np.nan, dtype=np.float32)
    planes = _padded_planes(points, normals, half, True)
    PX = planes[0]
    PY = planes[1]
    PZ = planes[2]
    NX = planes[3]
    NY = planes[4]
    NZ = planes[5]
    PR = planes[6]
    nb = (w + _BLOCK - 1) // _BLOCK
    one = np.float32(1.0)
    zero = np.float32(0.0)
    win = 2 * half + 1
    for job in prange(h * nb):
        v = job // nb
        u0 = (job % nb) * _BLOCK
        u1 = min(w, u0 + _BLOCK)
        m = u1 - u0
        acc = np.zeros((22, _BLOCK), dtype=np.float32)
        cx = PX[v + half, u0 + half:u1 + half]
        cy = PY[v + half, u0 + half:u1 + half]
        cz = PZ[v + half, u0 + half:u1 + half]
        cnx = NX[v + half, u0 + half:u1 + half]
        cny = NY[v + half, u0 + half:u1 + half]
        cnz = NZ[v + half, u0 + half:u1 + half]
        lo2 = np.empty(_BLOCK, dtype=np.float32)
        hi2 = np.empty(_BLOCK, dtype=np.float32)
        _range_gate(PR[v + half, u0 + half:u1 + half], range_tol, lo2, hi2)
        a_n = acc[0]
        a_px = acc[1]
        a_py = acc[2]
        a_pz = acc[3]
        a_nx = acc[4]
        a_ny = acc[5]
        a_nz = acc[6]
        a_xx = acc[7]
        a_xy = acc[8]
        a_xz = acc[9]
        a_yy = acc[10]
        a_yz = acc[11]
        a_zz = acc[12]
        b_xx = acc[13]
        b_xy = acc[14]
        b_xz = acc[15]
        b_yx = acc[16]
        b_yy = acc[17]
        b_yz = acc[18]
        b_zx = acc[19]
        b_zy = acc[20]
        b_zz = acc[21]
        for dv in range(0, win, step):
            for du in range(0, win, step):
                qx = PX[v + dv, u0 + du:u1 + du]
                qy = PY[v + dv, u0 + du:u1 + du]
                qz = PZ[v + dv, u0 + du:u1 + du]
                ux = NX[v + dv, u0 + du:u1 + du]
                uy = NY[v + dv, u0 + du:u1 + du]
                uz = NZ[v + dv, u0 + du:u1 + du]
                qr = PR[v + dv, u0 + du:u1 + du]
                for i in range(m):
                    r2 = qr[i]
                    g = one if (r2 >= lo2[i]) & (r2 <= hi2[i]) else zero
                    dx = (qx[i] - cx[i]) * g
                    dy = (qy[i] - cy[i]) * g
                    dz = (qz[i] - cz[i]) * g
                    ex = (ux[i] - cnx[i]) * g
                    ey = (uy[i] - cny[i]) * g
                    ez = (uz[i] - cnz[i]) * g
                    a_n[i] += g
                    a_px[i] += dx
                    a_py[i] += dy
                    a_pz[i] += dz
                    a_nx[i] += ex
                    a_ny[i] += ey
                    a_nz[i] += ez
                    a_xx[i] += dx * dx
                    a_xy[i] += dx * dy
                    a_xz[i] += dx * dz
                    a_yy[i] += dy * dy
                    a_yz[i] += dy * dz
                    a_zz[i] += dz * dz
                    b_xx[i] += dx * ex
                    b_xy[i] += dx * ey
                    b_xz[i] += dx * ez
                    b_yx[i] += dy * ex
                    b_yy[i] += dy * ey
                    b_yz[i] += dy * ez
                    b_zx[i] += dz * ex
                    b_zy[i] += dz * ey
                    b_zz[i] += dz * ez
        sp = np.empty(3)
        sn = np.empty(3)
        spp = np.empty(6)
        spn = np.empty(9)
        for i in range(m):
            n = a_n[i]
            if n < min_points:
                continue
            for j in range(3):
                sp[j] = acc[1 + j, i]
                sn[j] = acc[4 + j, i]
            for j in range(6):
                spp[j] = acc[7 + j, i]
            for j in range(9):
                spn[j] = acc[13 + j, i]
            c1, c2 = _principal_from_sums(n, sp, sn, spp, spn, np.float64(cnx[i]), np.float64(cny[i]),
                                          np.float64(cnz[i]))
            k1[v, u0 + i] = c1
            k2[v, u0 + i] = c2
    return k1, k2


def curvatures_weingarten_np(points, normals, half, range_tol, min_points, step):
    """Numpy twin of :func:`curvatures_weingarten_nb` (float64, shifted copies).

    The window sums are accumulated over shifted copies of the maps and the
    2x2 least-squares problem of each pixel is solved with ``np.linalg``
    (``W^T = A^{-1} B``, eigenvalues of ``(W + W^T) / 2`` by ``eigvalsh``).
    """
    p = np.asarray(points, dtype=np.float64)
    nr = np.asarray(normals, dtype=np.float64)
    h, w = p.shape[:2]
    ok_c = np.all(np.isfinite(p), axis=2) & np.all(np.isfinite(nr), axis=2)
    pv = np.where(ok_c[..., None], p, np.nan)
    rc = np.linalg.norm(pv, axis=2)
    cnt = np.zeros((h, w))
    sp = np.zeros((h, w, 3))
    sn = np.zeros((h, w, 3))
    spp = np.zeros((h, w, 3, 3))
    spn = np.zeros((h, w, 3, 3))
    for dv in range(-half, half + 1, step):
        for du in range(-half, half + 1, step):
            q = _shifted(pv, dv, du)
            nq = _shifted(nr, dv, du)
            rq = np.linalg.norm(q, axis=2)
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(rq) & ok_c & (np.abs(rq - rc) <= range_tol * rc)
            dp = np.where(ok[..., None], q - p, 0.0)
            dn = np.where(ok[..., None], nq - nr, 0.0)
            cnt += ok
            sp += dp
            sn += dn
            spp += dp[..., :, None] * dp[..., None, :]
            spn += dp[..., :, None] * dn[..., None, :]
    k1 = np.full((h, w), np.nan, dtype=np.float32)
    k2 = np.full((h, w), np.nan, dtype=np.float32)
    sel = ok_c & (cnt >= min_points)
    if not sel.any():
        return k1, k2
    c = cnt[sel][:, None]
    mp = sp[sel] / c
    mn = sn[sel] / c
    cpp = spp[sel] / c[..., None] - mp[:, :, None] * mp[:, None, :]
    cpn = spn[sel] / c[..., None] - mp[:, :, None] * mn[:, None, :]
    t1, t2 = _tangent_basis_np(nr[sel])
    T = np.stack([t1, t2], axis=2)  # (N, 3, 2)
    A = np.einsum("nik,nij,njl->nkl", T, cpp, T)
    B = np.einsum("nik,nij,njl->nkl", T, cpn, T)
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] ** 2
    tr = A[:, 0, 0] + A[:, 1, 1]
    good = det > 1e-6 * tr * tr
    Wt = np.linalg.solve(np.where(good[:, None, None], A, np.eye(2)), B)  # W^T = A^-1 B
    ev = np.linalg.eigvalsh(0.5 * (Wt + np.swapaxes(Wt, 1, 2)))
    ev[~good] = np.nan
    k1[sel] = ev[:, 1]
    k2[sel] = ev[:, 0]
    return k1, k2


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
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(~np.asarray(valid, bool), return_distances=False, return_indices=True)
    return idx[0].astype(np.int32), idx[1].astype(np.int32)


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
