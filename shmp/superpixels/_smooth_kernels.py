"""Gaussian smoothing of the CIELAB planes before RGB-D SLIC clusters them.

Sensor colour noise would otherwise dominate eq. 2.1 (see
:func:`shmp.superpixels.rgbd_slic`'s ``sigma``). :func:`smooth_colour_nb` is
separable and in place; :func:`smooth_colour_np` is its scipy twin.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from scipy import ndimage

__all__ = ["gaussian_weights", "smooth_colour_nb", "smooth_colour_np"]

def gaussian_weights(sigma, truncate=3.0):
    """Normalised 1-D Gaussian of standard deviation ``sigma`` px, radius ``int(truncate sigma + 0.5)``.

    float32, length ``2 r + 1`` (scipy.ndimage's rule for the radius).
    """
    r = int(truncate * float(sigma) + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / float(sigma)) ** 2)
    return (g / g.sum()).astype(np.float32)


_STRIP = 32  # columns per strip of the vertical pass


@njit(cache=True, parallel=True, fastmath=True)
def smooth_colour_nb(feat, wts):
    """Gaussian smoothing of the colour planes ``feat[0:3]`` in place (separable, edges replicated).

    ``wts`` from :func:`gaussian_weights`. Horizontal pass in place row by
    row (parallel over rows) from a padded copy of the row, then the
    vertical pass in place strip by strip of 32 columns (parallel over
    strips) from a padded copy of the strip: no frame-sized buffer, and
    every output is the same ordered sum whatever the thread count. The
    point, normal and flag planes are left alone.
    """
    h, w = feat.shape[1:]
    r = (wts.shape[0] - 1) // 2
    nw = wts.shape[0]
    for v in prange(h):
        pad = np.empty(w + 2 * r, dtype=np.float32)
        for c in range(3):
            row = feat[c, v]
            for u in range(r):
                pad[u] = row[0]
                pad[r + w + u] = row[w - 1]
            for u in range(w):
                pad[r + u] = row[u]
            for u in range(w):
                row[u] = np.float32(0.0)
            for j in range(nw):
                wj = wts[j]
                for u in range(w):
                    row[u] += wj * pad[u + j]
    n_strips = (w + _STRIP - 1) // _STRIP
    for t in prange(n_strips * 3):
        c = t // n_strips
        u0 = (t % n_strips) * _STRIP
        sw = min(_STRIP, w - u0)
        buf = np.empty((h + 2 * r, _STRIP), dtype=np.float32)
        for v in range(h + 2 * r):
            src = feat[c, min(max(v - r, 0), h - 1)]
            for i in range(sw):
                buf[v, i] = src[u0 + i]
        for v in range(h):
            out = feat[c, v, u0:u0 + sw]
            for i in range(sw):
                out[i] = np.float32(0.0)
            for j in range(nw):
                wj = wts[j]
                b = buf[v + j]
                for i in range(sw):
                    out[i] += wj * b[i]


def smooth_colour_np(feat, wts):
    """Numpy twin of :func:`smooth_colour_nb`: ``scipy.ndimage.correlate1d`` along rows, then columns."""

    out = feat.copy()
    c = feat[0:3].astype(np.float64)
    c = ndimage.correlate1d(c, wts.astype(np.float64), axis=2, mode="nearest")
    c = ndimage.correlate1d(c, wts.astype(np.float64), axis=1, mode="nearest")
    out[0:3] = c
    return out
