"""Numba kernels of the synthetic renderer, each with a pure-numpy twin.

The twins (``*_np``) are slow, obvious references that the tests compare
the kernels against; the renderer calls the numba versions.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "rasterize",
    "rasterize_np",
    "projector_shadow",
    "projector_shadow_np",
    "shade",
    "shade_np",
    "PATTERN_NONE",
    "PATTERN_GRAIN",
    "PATTERN_NOISE",
    "PATTERN_STRIPES",
]


_FM = {"nsz", "arcp", "contract", "afn", "reassoc"}
#: Pixel centres within this (barycentric) distance of an edge count as inside, so
#: that shared edges leave no cracks; the z-test settles the overlap.
_EPS = 1e-9


@njit(inline="always", fastmath=_FM)
def _pixel_range(c0, c1, c2, lo, hi):  # pragma: no cover - numba
    """First and last pixel index in ``lo .. hi - 1`` whose centre lies within ``[min c, max c]``."""
    first = int(np.ceil(min(c0, min(c1, c2))))
    last = int(np.floor(max(c0, max(c1, c2))))
    if first < lo:
        first = lo
    if last > hi - 1:
        last = hi - 1
    return first, last


@njit(inline="always", fastmath=_FM)
def _half_plane_span(a, b, lo, hi):  # pragma: no cover - numba
    """``[lo, hi]`` cut to where ``a u + b >= 0`` (one edge of a triangle, along a row).

    ``a == 0`` leaves the span whole when ``b >= 0`` and empties it
    (``hi = -inf``) when ``b < 0``.
    """
    if a > 0:
        lo = max(lo, -b / a)
    elif a < 0:
        hi = min(hi, -b / a)
    elif b < 0:
        hi = -np.inf
    return lo, hi


@njit(cache=True, nogil=True, fastmath=_FM)
def _raster_band(U, Vp, Zc, A, F, FP, znear, r0, r1, zbuf, abuf, pbuf):  # pragma: no cover - numba
    H, W = zbuf.shape
    k = A.shape[1]
    for t in range(F.shape[0]):
        i0 = F[t, 0]
        i1 = F[t, 1]
        i2 = F[t, 2]
        z0 = Zc[i0]
        z1 = Zc[i1]
        z2 = Zc[i2]
        if z0 < znear or z1 < znear or z2 < znear:
            continue
        v0 = Vp[i0]
        v1 = Vp[i1]
        v2 = Vp[i2]
        vmin, vmax = _pixel_range(v0, v1, v2, r0, r1)
        if vmin > vmax:
            continue
        u0 = U[i0]
        u1 = U[i1]
        u2 = U[i2]
        umin, umax = _pixel_range(u0, u1, u2, 0, W)
        if umin > umax:
            continue
        area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
        if area == 0.0:
            continue
        inv_area = 1.0 / area
        iz0 = 1.0 / z0
        iz1 = 1.0 / z1
        iz2 = 1.0 / z2
        # w0 = a0 u + b0(v), w1 = a1 u + b1(v): the covered span of each row
        a0 = (v1 - v2) * inv_area
        a1 = (v2 - v0) * inv_area
        a2 = -a0 - a1
        for v in range(vmin, vmax + 1):
            b0 = (u1 * (v2 - v) - u2 * (v1 - v)) * inv_area
            b1 = (u2 * (v0 - v) - u0 * (v2 - v)) * inv_area
            b2 = 1.0 - b0 - b1
            lo, hi = _half_plane_span(a0, b0, float(umin), float(umax))
            lo, hi = _half_plane_span(a1, b1, lo, hi)
            lo, hi = _half_plane_span(a2, b2, lo, hi)
            if lo > hi + 1.0:  # also the empty span of an edge parallel to the rows
                continue
            ulo = max(umin, int(np.floor(lo)) - 1)
            uhi = min(umax, int(np.ceil(hi)) + 1)
            for u in range(ulo, uhi + 1):
                w0 = a0 * u + b0
                w1 = a1 * u + b1
                w2 = 1.0 - w0 - w1
                if w0 < -_EPS or w1 < -_EPS or w2 < -_EPS:
                    continue
                iz = w0 * iz0 + w1 * iz1 + w2 * iz2
                if iz * zbuf[v, u] <= 1.0:  # z = 1 / iz is not nearer (no division)
                    continue
                z = 1.0 / iz
                zbuf[v, u] = z
                pbuf[v, u] = FP[t]
                c0 = w0 * iz0 * z
                c1 = w1 * iz1 * z
                c2 = w2 * iz2 * z
                for c in range(k):
                    abuf[v, u, c] = c0 * A[i0, c] + c1 * A[i1, c] + c2 * A[i2, c]


@njit(cache=True, nogil=True, parallel=True)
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
    triangle (barycentric coordinates >= -1e-9, so shared edges leave no
    cracks; the z-test settles ties). Attributes and depth are interpolated
    with the perspective-correct rule: ``1/z`` and ``a/z`` are affine in
    screen space. Rows are cut into bands rasterised in parallel; within a
    row only the span the triangle covers is visited.
    """
    H, W = zbuf.shape
    n = V.shape[0]
    U = np.empty(n)
    Vp = np.empty(n)
    Zc = np.empty(n)
    for i in range(n):
        z = V[i, 2]
        Zc[i] = z
        if z > 0:
            U[i] = fx * V[i, 0] / z + cx
            Vp[i] = fy * V[i, 1] / z + cy
        else:
            U[i] = 0.0
            Vp[i] = 0.0
    nb = 16
    step = (H + nb - 1) // nb
    for b in prange(nb):
        r0 = b * step
        r1 = min(H, r0 + step)
        if r0 < r1:
            _raster_band(U, Vp, Zc, A, F, FP, znear, r0, r1, zbuf, abuf, pbuf)


def rasterize_np(V, A, F, FP, fx, fy, cx, cy, znear, zbuf, abuf, pbuf):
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
        inb = (uu >= np.ceil(u.min())) & (uu <= np.floor(u.max())) & (vv >= np.ceil(v.min())) & (vv <= np.floor(v.max()))
        w0 = np.where(inb, w0, -1.0)
        w2 = 1.0 - w0 - w1
        inside = (w0 >= -_EPS) & (w1 >= -_EPS) & (w2 >= -_EPS)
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


def projector_shadow_np(depth, fb, tol):
    """Pure-numpy twin of :func:`projector_shadow` (running minimum)."""
    H, W = depth.shape
    ok = np.isfinite(depth) & (depth > 0)
    xp = np.where(ok, np.arange(W)[None, :] - fb / np.where(ok, depth, 1.0), np.inf)
    run = np.minimum.accumulate(xp[:, ::-1], axis=1)[:, ::-1]
    prev = np.concatenate([run[:, 1:], np.full((H, 1), np.inf)], axis=1)
    return ok & (xp > prev + tol)


# Texture ids (mirrors tools.TEXTURES; kept literal here so the kernel is self-contained).
_T_WOOD, _T_PAPER, _T_BRUSHED, _T_FELT, _T_BOARD, _T_TABLE, _T_DOTS, _T_GRIP = 1, 2, 3, 4, 5, 6, 7, 8
_MARKER = 0.022


@njit(cache=True, nogil=True, fastmath=_FM)
def _texel(tex, x, y, z, ph, noise, bw, bd, r, g, b):  # pragma: no cover - numba
    if tex == _T_WOOD:
        s = 0.9 + 0.1 * np.sin(2 * np.pi * (y * 70 + z * 70 + 0.7 * np.sin(x * 23 + ph) + ph))
        return r * s, g * s, b * s
    if tex == _T_PAPER:
        band = np.sin(np.arctan2(y, x) * 3 + z * 25 + ph)
        if band > 0.75:
            return 0.80, 0.20, 0.30
        if band < -0.85:
            return 0.30, 0.60, 0.80
        return r, g, b
    if tex == _T_BRUSHED:
        s = 0.96 + 0.04 * np.sin(x * 900)
        return r * s, g * s, b * s
    if tex == _T_GRIP:
        s = 0.85 + 0.15 * (np.sin(x * 700) * np.sin(y * 700) > 0)
        return r * s, g * s, b * s
    if tex == _T_DOTS:
        a = np.arctan2(y, x) * (6 / (2 * np.pi))
        zz = z * 18
        d2 = (a - np.floor(a) - 0.5) ** 2 + (zz - np.floor(zz) - 0.5) ** 2
        if d2 < 0.06:
            return 0.85, 0.85, 0.80
        return r, g, b
    if tex == _T_FELT or tex == _T_BOARD or tex == _T_TABLE:
        s = 1.0 + 0.04 * noise
        r, g, b = r * s, g * s, b * s
        if tex == _T_BOARD:
            ax = bw - abs(x)
            ay = bd - abs(y)
            if ax < 2 * _MARKER and ay < 2 * _MARKER and ax > 0.002 and ay > 0.002:
                if (np.floor(ax / _MARKER) + np.floor(ay / _MARKER)) % 2 == 0:
                    return 0.03, 0.03, 0.03
                return 0.9, 0.9, 0.9
        return r, g, b
    return r, g, b


#: Procedural overlay patterns (the ``pattern`` rows of :func:`shade`): none, wood grain, smooth noise, stripes.
PATTERN_NONE, PATTERN_GRAIN, PATTERN_NOISE, PATTERN_STRIPES = 0, 1, 2, 3
_TWO_PI = 2.0 * np.pi


@njit(cache=True, nogil=True, fastmath=_FM)
def _pattern(q, x, y, z, ph, r, g, b):  # pragma: no cover - numba
    """Overlay pattern ``q = (kind, freq, contrast, dx, dy, dz, r2, g2, b2)`` on the texel ``r, g, b``."""
    kind = q[0]
    t = q[1] * (x * q[3] + y * q[4] + z * q[5])
    if kind == PATTERN_GRAIN:
        w = 0.5 + 0.5 * np.sin(_TWO_PI * (t + 0.6 * np.sin(_TWO_PI * 0.11 * q[1] * (x * q[5] + y * q[3] + z * q[4])
                                                               + ph)))
        s = 1.0 - q[2] * w * w
        return r * s, g * s, b * s
    if kind == PATTERN_NOISE:
        n = (np.sin(_TWO_PI * t + ph)
             + 0.6 * np.sin(_TWO_PI * 1.93 * q[1] * (x * q[4] + y * q[5] + z * q[3]) + 2.1 * ph)
             + 0.35 * np.sin(_TWO_PI * 3.71 * q[1] * (x * q[5] + y * q[3] + z * q[4]) + 0.7)) / 1.95
        s = 1.0 + q[2] * n
        return r * s, g * s, b * s
    if kind == PATTERN_STRIPES:
        if np.sin(_TWO_PI * t + ph) > 0.0:
            return r + q[2] * (q[6] - r), g + q[2] * (q[7] - g), b + q[2] * (q[8] - b)
    return r, g, b


@njit(cache=True, nogil=True)
def _encode(lut, x, n):  # pragma: no cover - numba
    if x < 0.0:
        x = 0.0
    elif x > 1.0:
        x = 1.0
    y = lut[int(x * 4095.0 + 0.5)] + n + 0.5
    if y < 0.0:
        return 0
    if y > 255.0:
        return 255
    return int(y)


@njit(cache=True, nogil=True, fastmath=_FM, parallel=True)
def shade(zbuf, abuf, pbuf, albedo, ks, shin, tex, pattern, phase, lights, intensity, lcolour, ambient, tint, fx, fy,
          cx, cy, vignette, noise, bw, bd, lut, cnoise, rgb, ndv_out, spec_out, lum_out):  # pragma: no cover - numba
    """Per-pixel shading: texture, ambient + directional lights (Lambert + Blinn-Phong), vignetting.

    ``lights`` (k, 3) are unit vectors towards directional lights, in the
    camera frame, with strengths ``intensity`` (k,) and colours ``lcolour``
    (k, 3; 1 = white); ``ambient`` (3,) is the ambient light per channel and
    ``tint`` (3,) the camera's white-balance gains times its exposure.
    ``pattern`` (n_parts, 9) is each part's procedural overlay
    ``(kind, freq, contrast, dx, dy, dz, r2, g2, b2)`` (kind 0: none; see
    :data:`PATTERN_GRAIN` ..). Writes 8-bit RGB (``rgb``, H x W x 3: linear
    radiance through the camera response ``lut`` (4096 entries over [0, 1])
    plus the luminance noise ``cnoise`` in grey levels), |cos| between the
    normal and the view ray (``ndv_out``), the (colourless) specular
    strength (``spec_out``) and the albedo luminance (``lum_out``). Normals
    are flipped to face the camera (two-sided surfaces). Pixels without a
    surface (``pbuf < 0``) are black.
    """
    H, W = zbuf.shape
    nl = lights.shape[0]
    for v in prange(H):
        ry = (v - cy) / fy
        for u in range(W):
            p = pbuf[v, u]
            if p < 0:
                rgb[v, u, 0] = 0
                rgb[v, u, 1] = 0
                rgb[v, u, 2] = 0
                ndv_out[v, u] = 0.0
                spec_out[v, u] = 0.0
                lum_out[v, u] = 0.0
                continue
            rx = (u - cx) / fx
            rn = np.sqrt(rx * rx + ry * ry + 1.0)
            vx, vy, vz = -rx / rn, -ry / rn, -1.0 / rn
            nx, ny, nz = abuf[v, u, 0], abuf[v, u, 1], abuf[v, u, 2]
            nn = np.sqrt(nx * nx + ny * ny + nz * nz)
            if nn < 1e-6:
                nn = 1e-6
            nx, ny, nz = nx / nn, ny / nn, nz / nn
            ndv = nx * vx + ny * vy + nz * vz
            if ndv < 0:
                nx, ny, nz, ndv = -nx, -ny, -nz, -ndv
            x, y, zl = abuf[v, u, 3], abuf[v, u, 4], abuf[v, u, 5]
            r, g, b = _texel(tex[p], x, y, zl, phase[p], noise[v, u], bw, bd, albedo[p, 0], albedo[p, 1], albedo[p, 2])
            if pattern[p, 0] != PATTERN_NONE:
                r, g, b = _pattern(pattern[p], x, y, zl, phase[p], r, g, b)
            dr, dg, db = ambient[0], ambient[1], ambient[2]
            sp = 0.0
            sr, sg, sb = 0.0, 0.0, 0.0
            shiny = ks[p] >= 0.03
            for k in range(nl):
                # lights are directional in the camera frame (unit vectors towards the light)
                lx, ly, lz = lights[k, 0], lights[k, 1], lights[k, 2]
                ndl = nx * lx + ny * ly + nz * lz
                if ndl > 0:
                    e = intensity[k] * ndl
                    dr += e * lcolour[k, 0]
                    dg += e * lcolour[k, 1]
                    db += e * lcolour[k, 2]
                    if shiny:
                        hx, hy, hz = lx + vx, ly + vy, lz + vz
                        hn2 = hx * hx + hy * hy + hz * hz
                        if hn2 > 1e-12:
                            ndh = (nx * hx + ny * hy + nz * hz) / np.sqrt(hn2)
                            if ndh > 0:
                                h = intensity[k] * ndh ** shin[p]
                                sp += h
                                sr += h * lcolour[k, 0]
                                sg += h * lcolour[k, 1]
                                sb += h * lcolour[k, 2]
            sp *= ks[p]
            vig = 1.0 - vignette * (rx * rx + ry * ry)
            rgb[v, u, 0] = _encode(lut, (r * dr + sr * ks[p]) * tint[0] * vig, cnoise[v, u])
            rgb[v, u, 1] = _encode(lut, (g * dg + sg * ks[p]) * tint[1] * vig, cnoise[v, u])
            rgb[v, u, 2] = _encode(lut, (b * db + sb * ks[p]) * tint[2] * vig, cnoise[v, u])
            ndv_out[v, u] = ndv
            spec_out[v, u] = sp
            lum_out[v, u] = 0.3 * r + 0.5 * g + 0.2 * b


def _texel_np(tex, x, y, z, ph, noise, bw, bd, alb):
    out = alb.copy()
    m = tex == _T_WOOD
    s = 0.9 + 0.1 * np.sin(2 * np.pi * (y * 70 + z * 70 + 0.7 * np.sin(x * 23 + ph) + ph))
    out[m] *= s[m, None]
    m = tex == _T_PAPER
    band = np.sin(np.arctan2(y, x) * 3 + z * 25 + ph)
    out[m & (band > 0.75)] = (0.80, 0.20, 0.30)
    out[m & (band < -0.85)] = (0.30, 0.60, 0.80)
    m = tex == _T_BRUSHED
    out[m] *= (0.96 + 0.04 * np.sin(x * 900))[m, None]
    m = tex == _T_GRIP
    out[m] *= (0.85 + 0.15 * (np.sin(x * 700) * np.sin(y * 700) > 0))[m, None]
    m = tex == _T_DOTS
    a = np.arctan2(y, x) * (6 / (2 * np.pi))
    zz = z * 18
    d2 = (a - np.floor(a) - 0.5) ** 2 + (zz - np.floor(zz) - 0.5) ** 2
    out[m & (d2 < 0.06)] = (0.85, 0.85, 0.80)
    m = (tex == _T_FELT) | (tex == _T_BOARD) | (tex == _T_TABLE)
    out[m] *= (1.0 + 0.04 * noise)[m, None]
    m = tex == _T_BOARD
    ax, ay = bw - np.abs(x), bd - np.abs(y)
    ins = m & (ax < 2 * _MARKER) & (ay < 2 * _MARKER) & (ax > 0.002) & (ay > 0.002)
    chk = (np.floor(ax / _MARKER) + np.floor(ay / _MARKER)) % 2 == 0
    out[ins & chk] = 0.03
    out[ins & ~chk] = 0.9
    return out


def _pattern_np(q, x, y, z, ph, alb):
    """Pure-numpy twin of :func:`_pattern`: ``q`` (..., 9) per pixel, ``alb`` (..., 3) texels."""
    out = alb.copy()
    kind = q[..., 0]
    f = q[..., 1]
    c = q[..., 2]
    d = q[..., 3:6]
    t = f * (x * d[..., 0] + y * d[..., 1] + z * d[..., 2])
    w = 0.5 + 0.5 * np.sin(2 * np.pi * (t + 0.6 * np.sin(2 * np.pi * 0.11 * f * (x * d[..., 2] + y * d[..., 0]
                                                                                 + z * d[..., 1]) + ph)))
    m = kind == PATTERN_GRAIN
    out[m] *= (1.0 - c * w * w)[m, None]
    n = (np.sin(2 * np.pi * t + ph)
         + 0.6 * np.sin(2 * np.pi * 1.93 * f * (x * d[..., 1] + y * d[..., 2] + z * d[..., 0]) + 2.1 * ph)
         + 0.35 * np.sin(2 * np.pi * 3.71 * f * (x * d[..., 2] + y * d[..., 0] + z * d[..., 1]) + 0.7)) / 1.95
    m = kind == PATTERN_NOISE
    out[m] *= (1.0 + c * n)[m, None]
    m = (kind == PATTERN_STRIPES) & (np.sin(2 * np.pi * t + ph) > 0)
    out[m] += c[m, None] * (q[..., 6:9][m] - out[m])
    return out


def shade_np(zbuf, abuf, pbuf, albedo, ks, shin, tex, pattern, phase, lights, intensity, lcolour, ambient, tint, fx,
                fy, cx, cy, vignette, noise, bw, bd, lut, cnoise, rgb, ndv_out, spec_out, lum_out):
    """Pure-numpy twin of :func:`shade`."""
    H, W = zbuf.shape
    hit = pbuf >= 0
    p = np.where(hit, pbuf, 0)
    rx = ((np.arange(W) - cx) / fx)[None, :].repeat(H, 0)
    ry = ((np.arange(H) - cy) / fy)[:, None].repeat(W, 1)
    z = np.where(hit, zbuf, 1.0).astype(np.float64)
    P = np.stack([rx * z, ry * z, z], -1)
    rn = np.sqrt(rx ** 2 + ry ** 2 + 1)
    Vd = -np.stack([rx, ry, np.ones_like(rx)], -1) / rn[..., None]
    n = abuf[..., :3].astype(np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-6)
    ndv = (n * Vd).sum(-1)
    n = np.where((ndv < 0)[..., None], -n, n)
    ndv = np.abs(ndv)
    alb = _texel_np(tex[p], abuf[..., 3].astype(np.float64), abuf[..., 4].astype(np.float64),
                       abuf[..., 5].astype(np.float64), phase[p], noise, bw, bd, albedo[p].astype(np.float64))
    alb = _pattern_np(np.asarray(pattern, np.float64)[p], abuf[..., 3].astype(np.float64),
                         abuf[..., 4].astype(np.float64), abuf[..., 5].astype(np.float64), phase[p], alb)
    dif = np.broadcast_to(np.asarray(ambient, np.float64), (H, W, 3)).copy()
    sp = np.zeros((H, W))
    spc = np.zeros((H, W, 3))
    for k in range(lights.shape[0]):
        L = np.broadcast_to(lights[k][None, None, :], P.shape)
        ndl = (n * L).sum(-1)
        lit = ndl > 0
        dif += np.where(lit, intensity[k] * ndl, 0)[..., None] * np.asarray(lcolour[k])
        Hh = L + Vd
        hn = np.linalg.norm(Hh, axis=-1)
        ndh = (n * Hh).sum(-1) / np.maximum(hn, 1e-6)
        h = np.where(lit & (hn > 1e-6) & (ndh > 0) & (ks[p] >= 0.03), intensity[k] * np.maximum(ndh, 0) ** shin[p], 0)
        sp += h
        spc += h[..., None] * np.asarray(lcolour[k])
    sp *= ks[p]
    vig = 1.0 - vignette * (rx ** 2 + ry ** 2)
    out = (alb * dif + spc * ks[p][..., None]) * np.asarray(tint)[None, None, :] * vig[..., None]
    idx = (np.clip(out, 0, 1) * 4095.0 + 0.5).astype(np.int64)
    enc = np.clip(np.floor(lut[idx] + cnoise[..., None] + 0.5), 0, 255)
    rgb[:] = np.where(hit[..., None], enc, 0).astype(np.uint8)
    ndv_out[:] = np.where(hit, ndv, 0)
    spec_out[:] = np.where(hit, sp, 0)
    lum_out[:] = np.where(hit, alb @ np.array([0.3, 0.5, 0.2]), 0)
