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

The other kernels here, each with its twin: :func:`move_seeds_nb` (seeds to
the lowest gradient of their 3x3 neighbourhood), :func:`accumulate_nb` (the
per-centre sums of the update) and :func:`update_centres_nb`. Beside them, by
topic (and re-exported here, the one import of :mod:`shmp.superpixels`):
``_feature_kernels`` (the feature planes, :func:`features_nb`),
``_smooth_kernels`` (the Gaussian on the colour planes, ``sigma`` of
:func:`~shmp.superpixels.rgbd_slic`), ``_connectivity_kernels`` (run-length
union-find) and ``_graph_kernels`` (per-segment sums of the region graph).
"""

from __future__ import annotations

import numpy as np
from numba import get_thread_id, njit, prange

from ._connectivity_kernels import enforce_connectivity_nb, enforce_connectivity_np  # noqa: F401
from ._feature_kernels import N_FEAT, features_nb, features_np, features_rgb_nb  # noqa: F401
from ._graph_kernels import segment_sums_nb, segment_sums_np  # noqa: F401
from ._smooth_kernels import gaussian_weights, smooth_colour_nb, smooth_colour_np  # noqa: F401

__all__ = [
    "N_ACC",
    "N_CEN",
    "N_FEAT",
    "accumulate_nb",
    "accumulate_np",
    "acos_approx_np",
    "assign_nb",
    "assign_np",
    "enforce_connectivity_nb",
    "enforce_connectivity_np",
    "features_nb",
    "features_np",
    "features_rgb_nb",
    "gaussian_weights",
    "move_seeds_nb",
    "move_seeds_np",
    "segment_sums_nb",
    "segment_sums_np",
    "smooth_colour_nb",
    "smooth_colour_np",
    "update_centres_nb",
    "update_centres_np",
]

# N_FEAT (the planes of ``feat``) comes from _feature_kernels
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
def _seed_gradient(feat, v, u, inv_gamma):
    """Squared gradient of the scaled features at (v, u): central differences along u and v."""
    h, w = feat.shape[1:]
    g = 0.0
    for dv, du in ((0, 1), (1, 0)):
        va = min(max(v + dv, 0), h - 1)
        ua = min(max(u + du, 0), w - 1)
        vb = min(max(v - dv, 0), h - 1)
        ub = min(max(u - du, 0), w - 1)
        e0 = np.float64(feat[0, va, ua]) - np.float64(feat[0, vb, ub])
        e1 = np.float64(feat[1, va, ua]) - np.float64(feat[1, vb, ub])
        e2 = np.float64(feat[2, va, ua]) - np.float64(feat[2, vb, ub])
        gd = e0 * e0 + e1 * e1 + e2 * e2
        if np.float64(feat[9, va, ua]) * np.float64(feat[9, vb, ub]) > 0:
            e0 = np.float64(feat[3, va, ua]) - np.float64(feat[3, vb, ub])
            e1 = np.float64(feat[4, va, ua]) - np.float64(feat[4, vb, ub])
            e2 = np.float64(feat[5, va, ua]) - np.float64(feat[5, vb, ub])
            gd = gd + (e0 * e0 + e1 * e1 + e2 * e2)
        if np.float64(feat[10, va, ua]) * np.float64(feat[10, vb, ub]) > 0:
            e0 = (np.float64(feat[6, va, ua]) - np.float64(feat[6, vb, ub])) * inv_gamma
            e1 = (np.float64(feat[7, va, ua]) - np.float64(feat[7, vb, ub])) * inv_gamma
            e2 = (np.float64(feat[8, va, ua]) - np.float64(feat[8, vb, ub])) * inv_gamma
            gd = gd + (e0 * e0 + e1 * e1 + e2 * e2)
        g = g + gd
    return g


@njit(cache=True)
def move_seeds_nb(feat, V, U, inv_gamma):
    """Move each seed ``(V[i], U[i])`` to the lowest-gradient pixel of its 3x3 neighbourhood.

    The gradient is ``|f(u+1) - f(u-1)|^2 + |f(v+1) - f(v-1)|^2`` of the
    scaled vector ``(c / alpha, x / beta, n / gamma)`` (the planes of
    ``feat`` with the normals times ``inv_gamma``), coordinates clipped at
    the border, the point (normal) part left out where either side lacks
    it; float64, the first minimum in the order ``dv, du = -1, 0, 1``
    wins. Returns the moved ``(V, U)``, int64.
    """
    h, w = feat.shape[1:]
    n = V.shape[0]
    bv = np.empty(n, dtype=np.int64)
    bu = np.empty(n, dtype=np.int64)
    for i in range(n):
        best = np.inf
        bv[i] = V[i]
        bu[i] = U[i]
        for dv in range(-1, 2):
            for du in range(-1, 2):
                cv = min(max(V[i] + dv, 0), h - 1)
                cu = min(max(U[i] + du, 0), w - 1)
                g = _seed_gradient(feat, cv, cu, inv_gamma)
                if g < best:
                    best = g
                    bv[i] = cv
                    bu[i] = cu
    return bv, bu


def move_seeds_np(feat, V, U, inv_gamma):
    """Numpy twin of :func:`move_seeds_nb`, vectorised over the seeds."""
    h, w = feat.shape[1:]
    scale = np.ones(N_FEAT)
    scale[6:9] = inv_gamma

    def grad(cv, cu, dv, du):
        a = feat[:, np.clip(cv + dv, 0, h - 1), np.clip(cu + du, 0, w - 1)].astype(np.float64)
        b = feat[:, np.clip(cv - dv, 0, h - 1), np.clip(cu - du, 0, w - 1)].astype(np.float64)
        e = (a - b) * scale[:, None]
        g = np.sum(e[0:3] ** 2, axis=0)
        g += np.where(a[9] * b[9] > 0, np.sum(e[3:6] ** 2, axis=0), 0.0)
        g += np.where(a[10] * b[10] > 0, np.sum(e[6:9] ** 2, axis=0), 0.0)
        return g

    best_v, best_u = V.copy(), U.copy()
    best_g = np.full(V.shape, np.inf)
    for dv in (-1, 0, 1):
        for du in (-1, 0, 1):
            cv = np.clip(V + dv, 0, h - 1)
            cu = np.clip(U + du, 0, w - 1)
            g = grad(cv, cu, 0, 1) + grad(cv, cu, 1, 0)
            better = g < best_g
            best_g[better] = g[better]
            best_v[better] = cv[better]
            best_u[better] = cu[better]
    return best_v, best_u


@njit(cache=True, inline="always")
def _row_planes(feat, v, u0, u1):
    """Columns ``u0:u1`` of row ``v`` of each of the 11 channel planes of ``feat``.

    Unit-stride views: the loops over them are the ones LLVM vectorises.
    """
    return (feat[0, v, u0:u1], feat[1, v, u0:u1], feat[2, v, u0:u1], feat[3, v, u0:u1], feat[4, v, u0:u1],
            feat[5, v, u0:u1], feat[6, v, u0:u1], feat[7, v, u0:u1], feat[8, v, u0:u1], feat[9, v, u0:u1],
            feat[10, v, u0:u1])


@njit(cache=True, parallel=True, fastmath=True)
def assign_nb(feat, cen, S, inv_g2, labels, acc, full=False):
    """Assignment step, fused with the update of the centre sums.

    Each pixel joins the nearest centre (eq. 2.1) whose ``2S x 2S`` window
    (``|u - u_k| <= S``, ``|v - v_k| <= S``) holds it. Parallel over rows;
    for a row, every centre whose window covers it is scanned in increasing
    index over its columns with a branch-free inner loop that LLVM
    vectorises. Pixels in no centre's window keep their label; ties go to
    the lower centre index. ``labels`` is updated in place.

    Once a row is assigned, every pixel whose label changed is moved in
    ``acc[thread]`` (shape (n_threads, K, 14), zeroed by the caller, summed
    over threads by the caller) from its old centre's sums to its new one's:
    ``acc.sum(0)`` is the change of the sums of :func:`accumulate_np`, so the
    caller keeps the sums up to date without adding up every pixel again
    (after the first iterations a few per cent of the pixels change label).
    With ``full`` (the first iteration) every pixel is added to its new
    centre instead: ``acc.sum(0)`` is then the sums themselves.
    """
    h, w = feat.shape[1:]
    k_n = cen.shape[0]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for v in prange(h):
        best = np.full(w, _BIG, dtype=np.float32)  # finite: fastmath assumes no inf
        dist = np.empty(w, dtype=np.float32)
        lab = labels[v]
        old = lab.copy()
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
                ax = min(abs(x), one)  # |x| clipped to 1; the sign is read off x below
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
        if full:
            _accumulate_row(feat, lab, v, acc[get_thread_id()])
        else:
            _move_changed(feat, old, lab, v, acc[get_thread_id()])


@njit(cache=True, inline="always")
def _move_changed(feat, old, lab, v, a):
    """Move the pixels of row ``v`` whose label went from ``old`` to ``lab`` between centre sums.

    Runs of pixels with the same (old, new) pair are summed in registers
    and moved at once, as in :func:`_accumulate_row`.
    """
    w = lab.shape[0]
    L, A, B, X, Y, Z, NX, NY, NZ, PT, NO = _row_planes(feat, v, 0, w)
    fv = np.float64(v)
    u = 0
    while u < w:
        k0 = old[u]
        k1 = lab[u]
        if k0 == k1:
            u += 1
            continue
        s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = s10 = s11 = 0.0
        u_start = u
        while u < w and old[u] == k0 and lab[u] == k1:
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
        su = cnt * (u_start + u - 1) / 2.0
        sv = cnt * fv
        for k, sg in ((k0, -1.0), (k1, 1.0)):
            a[k, 0] += sg * cnt
            a[k, 1] += sg * s1
            a[k, 2] += sg * s2
            a[k, 3] += sg * s3
            a[k, 4] += sg * s4
            a[k, 5] += sg * s5
            a[k, 6] += sg * s6
            a[k, 7] += sg * s7
            a[k, 8] += sg * s8
            a[k, 9] += sg * s9
            a[k, 10] += sg * s10
            a[k, 11] += sg * s11
            a[k, 12] += sg * su
            a[k, 13] += sg * sv


@njit(cache=True, parallel=True)
def accumulate_nb(feat, labels, acc):
    """Per-centre sums of :func:`accumulate_np`, added to ``acc[thread]`` (n_threads, K, 14); parallel over rows."""
    for v in prange(labels.shape[0]):
        _accumulate_row(feat, labels[v], v, acc[get_thread_id()])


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
    :func:`accumulate_nb` adds up and :func:`assign_nb` keeps up to date.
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
def update_centres_nb(sums, cen_old, mpp):
    """Update step: each centre becomes the mean of its pixels, from the sums (K, 14) of :func:`accumulate_np`.

    Colour and image position over all its pixels, 3D position over those
    with a point (flag ``has_point``), normal the renormalised sum over
    those with one (flag ``has_normal``); a centre without pixels keeps its
    values. Columns 13, 14 become ``z_k / (f beta)`` with ``mpp = (1 / fx,
    1 / fy, z_median / beta)``, the median depth standing in for a centre
    without points. float64 arithmetic, float32 result (as
    :func:`update_centres_np`, bit for bit).
    """
    cen = cen_old.copy()
    for k in range(cen.shape[0]):
        cnt = sums[k, 0]
        if cnt > 0:
            for j in range(3):
                cen[k, j] = sums[k, 1 + j] / cnt
            cen[k, 9] = sums[k, 12] / cnt
            cen[k, 10] = sums[k, 13] / cnt
            npt = sums[k, 4]
            if npt > 0:
                for j in range(3):
                    cen[k, 3 + j] = sums[k, 5 + j] / npt
                cen[k, 11] = 1.0
            else:
                for j in range(3):
                    cen[k, 3 + j] = 0.0
                cen[k, 11] = 0.0
            nx, ny, nz = sums[k, 9], sums[k, 10], sums[k, 11]
            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
            if sums[k, 8] > 0 and nn > 0:
                cen[k, 6] = nx / nn
                cen[k, 7] = ny / nn
                cen[k, 8] = nz / nn
                cen[k, 12] = 1.0
            else:
                for j in range(3):
                    cen[k, 6 + j] = 0.0
                cen[k, 12] = 0.0
        zz = cen[k, 5] if cen[k, 11] > 0 else mpp[2]
        cen[k, 13] = zz * mpp[0]
        cen[k, 14] = zz * mpp[1]
    return cen


def update_centres_np(sums, cen_old, mpp):
    """Numpy twin of :func:`update_centres_nb`."""
    cen = cen_old.copy()
    cnt = sums[:, 0]
    live = cnt > 0
    c = cnt[live][:, None]
    cen[live, 0:3] = sums[live, 1:4] / c
    cen[live, 9] = sums[live, 12] / cnt[live]
    cen[live, 10] = sums[live, 13] / cnt[live]
    npt = sums[:, 4]
    has = live & (npt > 0)
    cen[has, 3:6] = sums[has, 5:8] / npt[has][:, None]
    cen[has, 11] = 1.0
    cen[live & ~has, 3:6] = 0.0
    cen[live & ~has, 11] = 0.0
    nsum = sums[:, 9:12]
    nn = np.sqrt(nsum[:, 0] * nsum[:, 0] + nsum[:, 1] * nsum[:, 1] + nsum[:, 2] * nsum[:, 2])
    hasn = live & (sums[:, 8] > 0) & (nn > 0)
    cen[hasn, 6:9] = nsum[hasn] / nn[hasn][:, None]
    cen[hasn, 12] = 1.0
    cen[live & ~hasn, 6:9] = 0.0
    cen[live & ~hasn, 12] = 0.0
    zz = np.where(cen[:, 11] > 0, cen[:, 5], mpp[2])
    cen[:, 13] = zz * mpp[0]
    cen[:, 14] = zz * mpp[1]
    return cen
