"""Numba kernels of RGB-D SLIC and the region graph (:mod:`shmp.superpixels`) with numpy twins.

Data layout shared by kernels and twins:

``feat`` (11, H, W) float32, channel planes
    ``[L/alpha, a/alpha, b/alpha, x/beta, y/beta, z/beta, nx, ny, nz,
    has_point, has_normal]``; the point (normal) channels hold 0 where the
    pixel has none and the two flags are 1.0 / 0.0, so the kernel needs no
    branch on missing data.
``cen`` (K, 15) float32, per cluster centre
    ``[L/alpha, a/alpha, b/alpha, x/beta, y/beta, z/beta, nx, ny, nz,
    u, v, has_point, has_normal, z/(fx beta), z/(fy beta)]``: mean features
    of its pixels, its mean image position (column ``u``, row ``v``) and the
    size of a pixel, in units of ``beta``, at its depth (used when the pixel
    or the centre lacks a 3D point).

The squared distance of eq. 2.1 between pixel ``i`` and centre ``k`` is
``dc^2 + ds^2 + (angle / gamma)^2`` in these scaled units, with

* ``ds^2 = |x_i - x_k|^2`` when both have a point, else the image-plane
  distance converted to metres at the centre's depth,
  ``((u_i - u_k) z_k / fx)^2 + ((v_i - v_k) z_k / fy)^2`` (over ``beta^2``);
* the normal term dropped when either lacks a normal.

The angle uses the polynomial arccos of Abramowitz & Stegun 4.4.45 (error
below 1e-4 rad), inlined in :func:`assign_nb`; :func:`acos_approx_np` is its
numpy twin.
"""

from __future__ import annotations

import numpy as np
from numba import get_thread_id, njit, prange

from shmp.color import lab_of_srgb8

__all__ = [
    "N_FEAT",
    "N_CEN",
    "N_ACC",
    "acos_approx_np",
    "assign_nb",
    "assign_np",
    "accumulate_np",
    "enforce_connectivity_nb",
    "enforce_connectivity_py",
    "features_nb",
    "features_np",
    "features_rgb_nb",
    "segment_sums_nb",
    "segment_sums_np",
]

N_FEAT = 11
N_CEN = 15
N_ACC = 14  # count, Lab(3), n_pt, xyz(3), n_nrm, nrm(3), u, v

# Abramowitz & Stegun 4.4.45: acos(x) = sqrt(1 - x) (a0 + a1 x + a2 x^2 + a3 x^3), 0 <= x <= 1
_A0 = np.float32(1.5707288)
_A1 = np.float32(-0.2121144)
_A2 = np.float32(0.0742610)
_A3 = np.float32(-0.0187293)
_PI = np.float32(np.pi)
_BIG = np.float32(3.0e38)


def acos_approx_np(x):
    """Polynomial arccos of float32 values in [-1, 1] (clipped), |error| < 1e-4 rad.

    Numpy twin of the arccos that :func:`assign_nb` inlines in its
    distance loop (used by :func:`assign_np`).
    """
    x = np.clip(np.asarray(x, dtype=np.float32), np.float32(-1.0), np.float32(1.0))
    ax = np.abs(x)
    r = np.sqrt(np.float32(1.0) - ax) * (_A0 + ax * (_A1 + ax * (_A2 + ax * _A3)))
    return np.where(x < 0, _PI - r, r).astype(np.float32)


@njit(cache=True, inline="always")
def _row_planes(feat, v, u0, u1):
    """Columns ``u0:u1`` of row ``v`` of each of the 11 channel planes of ``feat``.

    Unit-stride views: the loops over them are the ones LLVM vectorises.
    """
    return (feat[0, v, u0:u1], feat[1, v, u0:u1], feat[2, v, u0:u1], feat[3, v, u0:u1], feat[4, v, u0:u1],
            feat[5, v, u0:u1], feat[6, v, u0:u1], feat[7, v, u0:u1], feat[8, v, u0:u1], feat[9, v, u0:u1],
            feat[10, v, u0:u1])


@njit(cache=True, parallel=True, fastmath=True)
def assign_nb(feat, cen, S, inv_g2, labels, acc):
    """Assignment step, fused with the sums of the update step.

    Each pixel joins the nearest centre (eq. 2.1) whose ``2S x 2S`` window
    (``|u - u_k| <= S``, ``|v - v_k| <= S``) holds it. Parallel over rows;
    for a row, every centre whose window covers it is scanned in increasing
    index over its columns with a branch-free inner loop that LLVM
    vectorises. Pixels in no centre's window keep their label; ties go to
    the lower centre index. ``labels`` is updated in place.

    Once a row is assigned, its pixels are added to ``acc[thread]`` (shape
    (n_threads, K, 14), zeroed by the caller, summed over threads by the
    caller): the sums of :func:`accumulate_np`.
    """
    h, w = feat.shape[1:]
    k_n = cen.shape[0]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for v in prange(h):
        best = np.full(w, _BIG, dtype=np.float32)  # finite: fastmath assumes no inf
        dist = np.empty(w, dtype=np.float32)
        lab = labels[v]
        fv = np.float32(v)
        for k in range(k_n):
            dv = fv - cen[k, 10]
            if abs(dv) > S:
                continue
            cu = cen[k, 9]
            u0 = max(0, int(np.ceil(cu - S)))
            u1 = min(w - 1, int(np.floor(cu + S)))
            cl, ca, cb = cen[k, 0], cen[k, 1], cen[k, 2]
            cx, cy, cz = cen[k, 3], cen[k, 4], cen[k, 5]
            cnx, cny, cnz = cen[k, 6], cen[k, 7], cen[k, 8]
            cpt, cno = cen[k, 11], cen[k, 12]
            mx, my = cen[k, 13], cen[k, 14]
            ev = dv * my
            ev2 = ev * ev
            kk = np.int32(k)
            n = u1 - u0 + 1
            if n <= 0:
                continue
            # slices give LLVM a unit-stride loop it vectorises
            Ls, As, Bs, Xs, Ys, Zs, NXs, NYs, NZs, PTs, NOs = _row_planes(feat, v, u0, u1 + 1)
            bs = best[u0:u1 + 1]
            ls = lab[u0:u1 + 1]
            fu0 = np.float32(u0) - cu
            ds = dist[:n]
            for i in range(n):
                e0 = Ls[i] - cl
                e1 = As[i] - ca
                e2 = Bs[i] - cb
                d = e0 * e0 + e1 * e1 + e2 * e2
                e0 = Xs[i] - cx
                e1 = Ys[i] - cy
                e2 = Zs[i] - cz
                d3 = e0 * e0 + e1 * e1 + e2 * e2
                eu = (np.float32(i) + fu0) * mx
                dp = eu * eu + ev2
                m = PTs[i] * cpt
                d += m * d3 + (one - m) * dp
                x = NXs[i] * cnx + NYs[i] * cny + NZs[i] * cnz
                x = min(max(x, -one), one)
                ax = abs(x)
                r = np.sqrt(one - ax) * (_A0 + ax * (_A1 + ax * (_A2 + ax * _A3)))
                r = np.float32(_PI - r) if x < zero else r
                ds[i] = d + (NOs[i] * cno) * (r * r * inv_g2)
            # the select in a loop of its own: three streams, so the distance
            # loop above keeps a single store stream and vectorises cleanly
            for i in range(n):
                d = ds[i]
                b = bs[i]
                better = d < b
                bs[i] = d if better else b
                ls[i] = kk if better else ls[i]
        _accumulate_row(feat, lab, v, acc[get_thread_id()])


@njit(cache=True, inline="always")
def _accumulate_row(feat, lab, v, a):
    """Add row ``v`` to the per-centre sums, branch-free: the point and
    normal channels are 0 where their flag is 0 (:func:`features_nb`)."""
    w = lab.shape[0]
    L, A, B, X, Y, Z, NX, NY, NZ, PT, NO = _row_planes(feat, v, 0, w)
    fv = np.float64(v)
    # runs of one label are summed in registers and flushed when the label
    # changes (segments cross a row in runs of tens of pixels)
    u = 0
    while u < w:
        k = lab[u]
        s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = s10 = s11 = 0.0
        u_start = u
        while u < w and lab[u] == k:
            s1 += L[u]
            s2 += A[u]
            s3 += B[u]
            s4 += PT[u]
            s5 += X[u]
            s6 += Y[u]
            s7 += Z[u]
            s8 += NO[u]
            s9 += NX[u]
            s10 += NY[u]
            s11 += NZ[u]
            u += 1
        cnt = np.float64(u - u_start)
        a[k, 0] += cnt
        a[k, 1] += s1
        a[k, 2] += s2
        a[k, 3] += s3
        a[k, 4] += s4
        a[k, 5] += s5
        a[k, 6] += s6
        a[k, 7] += s7
        a[k, 8] += s8
        a[k, 9] += s9
        a[k, 10] += s10
        a[k, 11] += s11
        a[k, 12] += cnt * (u_start + u - 1) / 2.0  # sum of u_start..u-1
        a[k, 13] += cnt * fv


def assign_np(feat, cen, S, inv_g2, labels):
    """Numpy twin of :func:`assign_nb`: loops over centres, vectorised over each window."""
    h, w = feat.shape[1:]
    out = labels.copy()
    best = np.full((h, w), _BIG, dtype=np.float32)
    uu = np.arange(w, dtype=np.float32)
    vv = np.arange(h, dtype=np.float32)
    one = np.float32(1.0)
    inv_g2 = np.float32(inv_g2)
    for k in range(len(cen)):
        c = cen[k]
        du = uu - c[9]
        dv = vv - c[10]
        cols = np.nonzero(np.abs(du) <= S)[0]
        rows = np.nonzero(np.abs(dv) <= S)[0]
        if len(cols) == 0 or len(rows) == 0:
            continue
        f = feat[:, rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        e = f[0:3] - c[0:3, None, None]
        d = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        e = f[3:6] - c[3:6, None, None]
        d3 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        fu0 = np.float32(cols[0]) - c[9]
        eu = ((np.arange(len(cols), dtype=np.float32) + fu0) * c[13])[None, :]
        ev = (dv[rows] * c[14])[:, None]
        dp = eu * eu + ev * ev
        m = f[9] * c[11]
        d = d + (m * d3 + (one - m) * dp)
        x = f[6] * c[6] + f[7] * c[7] + f[8] * c[8]
        r = acos_approx_np(x)
        d = d + (f[10] * c[12]) * (r * r * inv_g2)
        d = d.astype(np.float32)
        b = best[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        o = out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        better = d < b
        b[better] = d[better]
        o[better] = k
    return out


def accumulate_np(feat, labels, n_centres):
    """Per-centre sums of the update step, (K, 14) float64.

    Columns: count, sum of Lab, number of points, sum of xyz, number of
    normals, sum of normals, sum of u, sum of v. Reference for the sums that
    :func:`assign_nb` accumulates.
    """
    h, w = feat.shape[1:]
    lab = labels.ravel()
    f = feat.reshape(N_FEAT, -1).astype(np.float64)
    acc = np.zeros((n_centres, N_ACC))
    has_pt = f[9] > 0
    has_n = f[10] > 0
    acc[:, 0] = np.bincount(lab, minlength=n_centres)
    for i in range(3):
        acc[:, 1 + i] = np.bincount(lab, f[i], minlength=n_centres)
        acc[:, 5 + i] = np.bincount(lab[has_pt], f[3 + i, has_pt], minlength=n_centres)
        acc[:, 9 + i] = np.bincount(lab[has_n], f[6 + i, has_n], minlength=n_centres)
    acc[:, 4] = np.bincount(lab[has_pt], minlength=n_centres)
    acc[:, 8] = np.bincount(lab[has_n], minlength=n_centres)
    vv, uu = np.divmod(np.arange(h * w), w)
    acc[:, 12] = np.bincount(lab, uu.astype(np.float64), minlength=n_centres)
    acc[:, 13] = np.bincount(lab, vv.astype(np.float64), minlength=n_centres)
    return acc


@njit(cache=True)
def enforce_connectivity_nb(labels, min_size):
    """Relabel 4-connected components; merge those under ``min_size`` pixels into a neighbour.

    Components are visited in raster order of their first pixel and get
    consecutive new labels. A component smaller than ``min_size`` takes the
    new label of the pixel left of (else above) its first pixel, which was
    visited before; the first component of the image is never merged.
    Returns int32 labels ``0..n-1``.
    """
    h, w = labels.shape
    out = np.full((h, w), -1, dtype=np.int32)
    qv = np.empty(h * w, dtype=np.int64)
    qu = np.empty(h * w, dtype=np.int64)
    nxt = 0
    for v0 in range(h):
        for u0 in range(w):
            if out[v0, u0] >= 0:
                continue
            lab = labels[v0, u0]
            adj = -1
            if u0 > 0:
                adj = out[v0, u0 - 1]
            elif v0 > 0:
                adj = out[v0 - 1, u0]
            out[v0, u0] = nxt
            qv[0] = v0
            qu[0] = u0
            head = 0
            tail = 1
            while head < tail:
                v = qv[head]
                u = qu[head]
                head += 1
                for d in range(4):
                    if d == 0:
                        vv, uu = v, u + 1
                    elif d == 1:
                        vv, uu = v + 1, u
                    elif d == 2:
                        vv, uu = v, u - 1
                    else:
                        vv, uu = v - 1, u
                    if vv < 0 or vv >= h or uu < 0 or uu >= w:
                        continue
                    if out[vv, uu] >= 0 or labels[vv, uu] != lab:
                        continue
                    out[vv, uu] = nxt
                    qv[tail] = vv
                    qu[tail] = uu
                    tail += 1
            if tail < min_size and adj >= 0:
                for i in range(tail):
                    out[qv[i], qu[i]] = adj
            else:
                nxt += 1
    return out


def enforce_connectivity_py(labels, min_size):
    """Plain-Python twin of :func:`enforce_connectivity_nb` (small images only)."""
    from collections import deque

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


@njit(cache=True, inline="always")
def _geometry_channels(feat, v, u, points, normals, inv_beta):
    """Write the point (3-5), normal (6-8) and validity (9, 10) channels of pixel (v, u)."""
    x = points[v, u, 0]
    y = points[v, u, 1]
    z = points[v, u, 2]
    if np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
        feat[3, v, u] = x * inv_beta
        feat[4, v, u] = y * inv_beta
        feat[5, v, u] = z * inv_beta
        feat[9, v, u] = 1.0
        a = normals[v, u, 0]
        b = normals[v, u, 1]
        c = normals[v, u, 2]
        if np.isfinite(a) and np.isfinite(b) and np.isfinite(c):
            feat[6, v, u] = a
            feat[7, v, u] = b
            feat[8, v, u] = c
            feat[10, v, u] = 1.0


@njit(cache=True, parallel=True)
def features_nb(lab, points, normals, inv_alpha, inv_beta):
    """Channel planes ``feat`` (11, H, W) of the module docstring from Lab, points, normals."""
    h, w = lab.shape[:2]
    feat = np.zeros((N_FEAT, h, w), dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            feat[0, v, u] = lab[v, u, 0] * inv_alpha
            feat[1, v, u] = lab[v, u, 1] * inv_alpha
            feat[2, v, u] = lab[v, u, 2] * inv_alpha
            _geometry_channels(feat, v, u, points, normals, inv_beta)
    return feat


def features_np(lab, points, normals, inv_alpha, inv_beta):
    """Numpy twin of :func:`features_nb`."""
    inv_alpha = np.float32(inv_alpha)
    inv_beta = np.float32(inv_beta)
    feat = np.zeros((N_FEAT,) + lab.shape[:2], dtype=np.float32)
    feat[0:3] = np.moveaxis(lab * inv_alpha, 2, 0)
    pt = np.all(np.isfinite(points), axis=2)
    nr = pt & np.all(np.isfinite(normals), axis=2)
    feat[3:6] = np.moveaxis(np.where(pt[..., None], points * inv_beta, 0), 2, 0)
    feat[6:9] = np.moveaxis(np.where(nr[..., None], normals, 0), 2, 0)
    feat[9] = pt
    feat[10] = nr
    return feat


@njit(cache=True, parallel=True)
def features_rgb_nb(rgb, lin_lut, M, points, normals, inv_alpha, inv_beta):
    """:func:`features_nb` straight from uint8 sRGB (CIELAB computed on the fly).

    ``lin_lut`` and ``M`` are :data:`shmp.color.SRGB_LINEAR_LUT` and
    :data:`shmp.color.LAB_MATRIX`; the Lab values are those of
    :func:`shmp.color.rgb_to_lab` (the same inlined
    :func:`shmp.color.lab_of_srgb8`), rounded to float32 before the scaling.
    """
    h, w = rgb.shape[:2]
    feat = np.zeros((N_FEAT, h, w), dtype=np.float32)
    for v in prange(h):
        for u in range(w):
            L, a, b = lab_of_srgb8(lin_lut, M, rgb[v, u, 0], rgb[v, u, 1], rgb[v, u, 2])
            feat[0, v, u] = np.float32(L) * inv_alpha
            feat[1, v, u] = np.float32(a) * inv_alpha
            feat[2, v, u] = np.float32(b) * inv_alpha
            _geometry_channels(feat, v, u, points, normals, inv_beta)
    return feat


@njit(cache=True)
def segment_sums_nb(labels_flat, values, n):
    """Per-segment count and sums of the rows of ``values`` (N, C) that are all finite.

    One pass over the pixels; the region adjacency graph's segment means.
    Returns ``(count (n,), sums (n, C))`` in float64.
    """
    c = values.shape[1]
    cnt = np.zeros(n)
    sums = np.zeros((n, c))
    for i in range(labels_flat.shape[0]):
        ok = True
        for j in range(c):
            if not np.isfinite(values[i, j]):
                ok = False
        if not ok:
            continue
        k = labels_flat[i]
        cnt[k] += 1.0
        for j in range(c):
            sums[k, j] += values[i, j]
    return cnt, sums


def segment_sums_np(labels_flat, values, n):
    """Numpy twin of :func:`segment_sums_nb` (``np.bincount``)."""
    v = np.asarray(values, dtype=np.float64)
    ok = np.all(np.isfinite(v), axis=1)
    cnt = np.bincount(labels_flat[ok], minlength=n).astype(np.float64)
    sums = np.stack([np.bincount(labels_flat[ok], v[ok, j], minlength=n) for j in range(v.shape[1])], axis=1)
    return cnt, sums.reshape(n, v.shape[1])
