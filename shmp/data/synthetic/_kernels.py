"""Numba kernels of the synthetic renderer, each with a pure-numpy twin.

The twins (``*_numpy``) are slow, obvious references that the tests compare
the kernels against; the renderer calls the numba versions.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "rasterize",
    "rasterize_numpy",
    "projector_shadow",
    "projector_shadow_numpy",
]


@njit(cache=True, nogil=True)
def rasterize(V, A, F, FP, fx, fy, cx, cy, znear, zbuf, abuf, pbuf):  # pragma: no cover - numba
    """Z-buffer triangles into depth, attribute and part-id buffers (in place).

    Parameters
    ----------
    V : float64 (n, 3)
        Vertex positions in the camera frame (x right, y down, z forward), m.
    A : float32 (n, k)
        Vertex attributes, interpolated perspective-correctly.
    F : int32 (m, 3)
        Triangles (vertex indices).
    FP : int32 (m,)
        Part id of each triangle.
    fx, fy, cx, cy : float
        Pinhole intrinsics, 0-based principal point.
    znear : float
        Triangles with a vertex closer than this are dropped (the scenes are
        tessellated finely enough that such triangles are out of view).
    zbuf : float32 (H, W)
        Camera z of the nearest surface; initialise with ``inf``.
    abuf : float32 (H, W, k)
    pbuf : int32 (H, W)
        Part id of the nearest surface; initialise with -1.

    Notes
    -----
    A pixel (u, v) is covered when its centre lies inside the projected
    triangle (edge functions of the same sign, either winding). Attributes
    and depth are interpolated with the perspective-correct rule: ``1/z`` and
    ``a/z`` are affine in screen space.
    """
    H, W = zbuf.shape
    k = A.shape[1]
    for t in range(F.shape[0]):
        i0 = F[t, 0]
        i1 = F[t, 1]
        i2 = F[t, 2]
        z0 = V[i0, 2]
        z1 = V[i1, 2]
        z2 = V[i2, 2]
        if z0 < znear or z1 < znear or z2 < znear:
            continue
        u0 = fx * V[i0, 0] / z0 + cx
        v0 = fy * V[i0, 1] / z0 + cy
        u1 = fx * V[i1, 0] / z1 + cx
        v1 = fy * V[i1, 1] / z1 + cy
        u2 = fx * V[i2, 0] / z2 + cx
        v2 = fy * V[i2, 1] / z2 + cy
        area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
        if area == 0.0:
            continue
        umin = int(np.ceil(min(u0, min(u1, u2))))
        umax = int(np.floor(max(u0, max(u1, u2))))
        vmin = int(np.ceil(min(v0, min(v1, v2))))
        vmax = int(np.floor(max(v0, max(v1, v2))))
        if umin < 0:
            umin = 0
        if vmin < 0:
            vmin = 0
        if umax > W - 1:
            umax = W - 1
        if vmax > H - 1:
            vmax = H - 1
        if umin > umax or vmin > vmax:
            continue
        inv_area = 1.0 / area
        iz0 = 1.0 / z0
        iz1 = 1.0 / z1
        iz2 = 1.0 / z2
        for v in range(vmin, vmax + 1):
            for u in range(umin, umax + 1):
                w0 = ((u1 - u) * (v2 - v) - (u2 - u) * (v1 - v)) * inv_area
                w1 = ((u2 - u) * (v0 - v) - (u0 - u) * (v2 - v)) * inv_area
                w2 = 1.0 - w0 - w1
                if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
                    continue
                iz = w0 * iz0 + w1 * iz1 + w2 * iz2
                z = 1.0 / iz
                if z >= zbuf[v, u]:
                    continue
                zbuf[v, u] = z
                pbuf[v, u] = FP[t]
                a0 = w0 * iz0 * z
                a1 = w1 * iz1 * z
                a2 = w2 * iz2 * z
                for c in range(k):
                    abuf[v, u, c] = a0 * A[i0, c] + a1 * A[i1, c] + a2 * A[i2, c]


def rasterize_numpy(V, A, F, FP, fx, fy, cx, cy, znear, zbuf, abuf, pbuf):
    """Pure-numpy twin of :func:`rasterize` (one vectorised pass per triangle)."""
    H, W = zbuf.shape
    for t in range(F.shape[0]):
        idx = F[t]
        z = V[idx, 2]
        if np.any(z < znear):
            continue
        u = fx * V[idx, 0] / z + cx
        v = fy * V[idx, 1] / z + cy
        area = (u[1] - u[0]) * (v[2] - v[0]) - (u[2] - u[0]) * (v[1] - v[0])
        if area == 0.0:
            continue
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        w0 = ((u[1] - uu) * (v[2] - vv) - (u[2] - uu) * (v[1] - vv)) / area
        w1 = ((u[2] - uu) * (v[0] - vv) - (u[0] - uu) * (v[2] - vv)) / area
        w2 = 1.0 - w0 - w1
        inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
        iz = w0 / z[0] + w1 / z[1] + w2 / z[2]
        with np.errstate(divide="ignore"):
            zz = np.where(inside, 1.0 / np.where(inside, iz, 1.0), np.inf)
        win = inside & (zz < zbuf)
        if not win.any():
            continue
        zbuf[win] = zz[win]
        pbuf[win] = FP[t]
        b = np.stack([w0 / z[0], w1 / z[1], w2 / z[2]], -1) * zz[..., None]
        abuf[win] = (b[win] @ A[idx].astype(np.float64)).astype(abuf.dtype)


@njit(cache=True, nogil=True)
def projector_shadow(depth, fb, tol):  # pragma: no cover - numba
    """Pixels the projector cannot see (structured-light shadow), row by row.

    Parameters
    ----------
    depth : float32 (H, W)
        Camera z in metres; NaN or inf where there is no surface.
    fb : float
        Focal length times the camera-projector baseline (px m). The
        projector sits on the camera's +x side (to the right in the image), so
        the shadow falls to the left of foreground objects.
    tol : float
        Tolerance in projector pixels.

    Returns
    -------
    shadow : bool (H, W)

    Notes
    -----
    A surface point at column ``u`` and depth ``z`` has projector column
    ``x_p = u - fb / z``. Scanning a row from the right, a point is shadowed
    when a point to its right has a smaller ``x_p``: the projector ray
    towards it is blocked by that nearer surface.
    """
    H, W = depth.shape
    out = np.zeros((H, W), np.bool_)
    for v in range(H):
        run = np.inf
        for u in range(W - 1, -1, -1):
            z = depth[v, u]
            if not (z > 0.0 and z < np.inf):
                continue
            xp = u - fb / z
            if xp > run + tol:
                out[v, u] = True
            elif xp < run:
                run = xp
    return out


def projector_shadow_numpy(depth, fb, tol):
    """Pure-numpy twin of :func:`projector_shadow` (running minimum)."""
    H, W = depth.shape
    ok = np.isfinite(depth) & (depth > 0)
    xp = np.where(ok, np.arange(W)[None, :] - fb / np.where(ok, depth, 1.0), np.inf)
    run = np.minimum.accumulate(xp[:, ::-1], axis=1)[:, ::-1]
    prev = np.concatenate([run[:, 1:], np.full((H, 1), np.inf)], axis=1)
    return ok & (xp > prev + tol)
