"""Numba kernels of :mod:`shmp.geometry.curvature`: the normal-field fit, with numpy twins.

Principal curvatures by a least-squares fit of the normal field
(:func:`curvatures_weingarten_nb`, the fast default of
:func:`shmp.geometry.principal_curvatures`) and the tangent frame of a normal
that it shares with the quadric fit (:mod:`shmp.geometry._quadric_kernels`).
The ``*_np`` functions compute the same quantities with numpy
(``np.linalg``) and are the references the tests compare against. Kernels
receive contiguous arrays of a known dtype; validation happens in
:mod:`shmp.geometry.curvature`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from shmp.geometry._window_kernels import BLOCK, block_span, padded_planes, range_gate, shifted

__all__ = [
    "tangent_basis",
    "tangent_basis_np",
    "curvatures_weingarten_nb",
    "curvatures_weingarten_np",
]


# --------------------------------------------------------------------------
# tangent frame of a normal
# --------------------------------------------------------------------------
@njit(cache=True)
def tangent_basis(nx, ny, nz):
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


def tangent_basis_np(n):
    """Vectorised :func:`tangent_basis` for an (N, 3) array of unit normals."""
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


# --------------------------------------------------------------------------
# principal curvatures from the normal field (fast default)
# --------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _tangent_form(s, fn, p, q, t1, t2):
    """``t_i^T M t_j`` of the centred covariance ``M_ab = s_ab / fn - p_a q_b``.

    ``s`` holds the nine window sums ``s_ab`` row-major, ``p`` and ``q``
    the two means, ``t1`` and ``t2`` the tangents (3-tuples, float64).
    Returns ``(t1.M t1, t1.M t2, t2.M t1, t2.M t2)``.
    """
    s00, s01, s02, s10, s11, s12, s20, s21, s22 = s
    p0, p1, p2 = p
    q0, q1, q2 = q
    t1x, t1y, t1z = t1
    t2x, t2y, t2z = t2
    m00 = s00 / fn - p0 * q0
    m01 = s01 / fn - p0 * q1
    m02 = s02 / fn - p0 * q2
    m10 = s10 / fn - p1 * q0
    m11 = s11 / fn - p1 * q1
    m12 = s12 / fn - p1 * q2
    m20 = s20 / fn - p2 * q0
    m21 = s21 / fn - p2 * q1
    m22 = s22 / fn - p2 * q2
    e0 = m00 * t1x + m01 * t1y + m02 * t1z  # M t1
    e1 = m10 * t1x + m11 * t1y + m12 * t1z
    e2 = m20 * t1x + m21 * t1y + m22 * t1z
    f0 = m00 * t2x + m01 * t2y + m02 * t2z  # M t2
    f1 = m10 * t2x + m11 * t2y + m12 * t2z
    f2 = m20 * t2x + m21 * t2y + m22 * t2z
    return (t1x * e0 + t1y * e1 + t1z * e2, t1x * f0 + t1y * f1 + t1z * f2,
            t2x * e0 + t2y * e1 + t2z * e2, t2x * f0 + t2y * f1 + t2z * f2)


@njit(cache=True)
def _principal_from_sums(n, sp, sn, spp, spn, nx, ny, nz):
    """(k1, k2) from the gated window sums of :func:`curvatures_weingarten_nb`.

    ``sp``, ``sn`` (3,) are the sums of ``dp = q - p`` and ``dn = n_q - n_p``,
    ``spp`` (6,) of ``dp dp^T`` (xx, xy, xz, yy, yz, zz) and ``spn`` (9,) of
    ``dp dn^T`` (row-major). The centred covariances are projected on the
    tangent frame ``(t1, t2)`` of the centre normal (:func:`_tangent_form`),
    ``W`` minimising ``sum |dn_t - W dp_t|^2`` is ``B^T A^{-1}`` (``A`` the
    covariance of ``dp_t``, ``B`` the cross-covariance of ``dp_t`` and
    ``dn_t``), and the curvatures are the eigenvalues of its symmetric part.
    NaN when the tangent positions are (nearly) collinear.
    """
    t1x, t1y, t1z, t2x, t2y, t2z = tangent_basis(nx, ny, nz)
    t1 = (t1x, t1y, t1z)
    t2 = (t2x, t2y, t2z)
    fn = np.float64(n)
    mp = (sp[0] / fn, sp[1] / fn, sp[2] / fn)
    # A = t_i^T Cpp t_j (Cpp symmetric: its lower triangle repeats the upper)
    cpp = (spp[0], spp[1], spp[2], spp[1], spp[3], spp[4], spp[2], spp[4], spp[5])
    a00, a01, _, a11 = _tangent_form(cpp, fn, mp, mp, t1, t2)
    det = a00 * a11 - a01 * a01
    tr = a00 + a11
    if not (det > 1e-6 * tr * tr):
        return np.nan, np.nan
    # cross-covariance D = Cpn (3x3), B_ij = t_i^T D t_j
    mn = (sn[0] / fn, sn[1] / fn, sn[2] / fn)
    cpn = (spn[0], spn[1], spn[2], spn[3], spn[4], spn[5], spn[6], spn[7], spn[8])
    b00, b01, b10, b11 = _tangent_form(cpn, fn, mp, mn, t1, t2)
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
    gate as in :func:`shmp.geometry._normal_kernels.normals_pca_nb`) that
    have a normal give the pairs
    ``(dp, dn) = (q - p, n_q - n_p)``; the 2x2 map ``W`` with
    ``dn_t ~ W dp_t`` in the centre's tangent frame (the Weingarten map,
    ``dn = W dp`` on a smooth surface) is fitted by least squares and
    ``(k1, k2)`` are the eigenvalues of its symmetric part
    (:func:`_principal_from_sums`). With camera-facing normals a sphere
    seen from outside has ``n = (p - c) / r``, so ``dn = dp / r``: positive
    curvature, the convention of
    :func:`shmp.geometry._quadric_kernels.curvatures_quadric_nb`.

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
    planes = padded_planes(points, normals, half, True)
    PX = planes[0]
    PY = planes[1]
    PZ = planes[2]
    NX = planes[3]
    NY = planes[4]
    NZ = planes[5]
    PR = planes[6]
    nb = (w + BLOCK - 1) // BLOCK
    one = np.float32(1.0)
    zero = np.float32(0.0)
    win = 2 * half + 1
    for job in prange(h * nb):
        v, u0, u1 = block_span(job, nb, w)
        m = u1 - u0
        acc = np.zeros((22, BLOCK), dtype=np.float32)
        lo2, hi2 = range_gate(PR[v + half, u0 + half:u1 + half], range_tol)
        cx = PX[v + half, u0 + half:u1 + half]
        cy = PY[v + half, u0 + half:u1 + half]
        cz = PZ[v + half, u0 + half:u1 + half]
        cnx = NX[v + half, u0 + half:u1 + half]
        cny = NY[v + half, u0 + half:u1 + half]
        cnz = NZ[v + half, u0 + half:u1 + half]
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
            q = shifted(pv, dv, du)
            nq = shifted(nr, dv, du)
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
    t1, t2 = tangent_basis_np(nr[sel])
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
