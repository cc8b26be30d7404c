"""MATLAB's ``imresize``, emulated for the authors' evaluation protocol.

The authors score their maps after ``imresize(., 0.5)``: nearest neighbour
for label and rank maps, bilinear with antialiasing for probability maps.
:func:`imresize` reproduces MATLAB's sampling positions, kernels and edge
handling (``imresize>contributions``) along each axis, so the pixels scored
here are the pixels the authors scored.

The module is named ``resize`` rather than ``imresize`` so that the
function :func:`imresize`, re-exported by :mod:`shmp.evaluation`, never
shadows a submodule of the same name.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from shmp.core.errors import ConfigError

__all__ = ["imresize"]


def _box(x):
    return ((-0.5 <= x) & (x < 0.5)).astype(np.float64)


def _triangle(x):
    return (1 + x) * ((-1 <= x) & (x < 0)) + (1 - x) * ((0 <= x) & (x <= 1))


@lru_cache(maxsize=64)
def _contributions(in_len: int, scale: float, method: str):
    """Indices (0-based) and weights of MATLAB ``imresize`` along one axis.

    Follows ``imresize>contributions``: output pixel ``x`` (1-based) samples
    the input at ``u = x / scale + 0.5 (1 - 1 / scale)``; when shrinking
    with antialiasing (the default of every method but ``'nearest'``) the
    kernel is stretched by ``1 / scale``; weights are normalised per output
    pixel; indices outside the image are mirrored (edge repeated).
    """
    out_len = int(math.ceil(scale * in_len))
    if method == "nearest":
        kernel, width, antialias = _box, 1.0, False
    else:  # "bilinear" (imresize validates the method)
        kernel, width, antialias = _triangle, 2.0, True
    if scale < 1 and antialias:
        def h(x):
            return scale * kernel(scale * x)
        width = width / scale
    else:
        h = kernel
    x = np.arange(1, out_len + 1, dtype=np.float64)
    u = x / scale + 0.5 * (1 - 1 / scale)
    left = np.floor(u - width / 2)
    P = int(math.ceil(width)) + 2
    ind = left[:, None] + np.arange(P)[None, :]
    w = h(u[:, None] - ind)
    w = w / w.sum(axis=1, keepdims=True)
    aux = np.concatenate([np.arange(in_len), np.arange(in_len - 1, -1, -1)])
    ind = aux[np.mod(ind.astype(np.int64) - 1, aux.size)]  # 1-based -> mirrored 0-based
    ind.setflags(write=False)
    w.setflags(write=False)
    return ind, w


def _resize_axis(a: np.ndarray, axis: int, scale: float, method: str) -> np.ndarray:
    ind, w = _contributions(a.shape[axis], float(scale), method)
    if method == "nearest":
        pick = ind[np.arange(ind.shape[0]), np.argmax(w, axis=1)]
        return np.take(a, pick, axis=axis)
    a = np.moveaxis(a, axis, 0)
    out = np.zeros((ind.shape[0],) + a.shape[1:], dtype=np.float64)
    shape = (-1,) + (1,) * (a.ndim - 1)
    for t in range(ind.shape[1]):
        out += w[:, t].reshape(shape) * a[ind[:, t]]
    return np.moveaxis(out, 0, axis)


def imresize(a, scale: float, method: str = "nearest") -> np.ndarray:
    """Resize the first two axes of ``a`` like MATLAB's ``imresize(a, scale, method)``.

    Parameters
    ----------
    a : ndarray, shape (H, W) or (H, W, C)
    scale : float
        Factor in (0, 1]; the output is ``ceil(scale * H) x ceil(scale * W)``.
    method : {'nearest', 'bilinear'}
        ``'nearest'`` keeps values and dtype (use it for label and rank
        maps); ``'bilinear'`` returns float64 and, as MATLAB does when it
        shrinks, antialiases (for ``scale = 0.5`` each output pixel is the
        ``[1, 3, 3, 1] / 8`` weighted mean of 4x4 input pixels).

    Returns
    -------
    ndarray
        The resized array. Bilinear output is clipped to the range of the
        input, so probabilities stay in [0, 1] despite rounding.

    Raises
    ------
    ConfigError
        On an array that is not 2-D or 3-D, an unknown method or a scale
        outside (0, 1].

    Notes
    -----
    With ``scale = 0.5`` and ``'nearest'``, MATLAB (and this function) picks
    the 0-based rows and columns ``1, 3, 5, ...``.
    """
    a = np.asarray(a)
    scale = float(scale)
    if a.ndim not in (2, 3):
        raise ConfigError(f"imresize expects an (H, W) or (H, W, C) array, got shape {a.shape}")
    if method not in ("nearest", "bilinear"):
        raise ConfigError(f"method must be 'nearest' or 'bilinear', got {method!r}")
    if not (0 < scale <= 1):
        raise ConfigError(f"scale must be in (0, 1], got {scale}")
    if scale == 1 or a.size == 0:
        return a.astype(np.float64) if method == "bilinear" else a
    out = _resize_axis(a, 0, scale, method)
    out = _resize_axis(out, 1, scale, method)
    if method == "bilinear":
        out = np.clip(out, float(a.min()), float(a.max()))
    return out
