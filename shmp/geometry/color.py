"""Colour conversion: the one home of RGB -> grayscale and RGB -> CIELAB.

The *gray* raw feature of HMP (thesis section 2.7.1) is :func:`rgb_to_gray`;
RGB-D SLIC (eq. 2.1) and the region graph's segment colours use
:func:`rgb_to_lab`. Both follow skimage.color (``rgb2gray``, ``rgb2lab``
with the D65 white and the 2-degree observer).

Numba kernels that need CIELAB per pixel (the fused SLIC feature kernel)
inline :func:`lab_of_srgb8` with :data:`SRGB_LINEAR_LUT` and
:data:`LAB_MATRIX`, so their Lab values equal :func:`rgb_to_lab`'s to the
bit; no other module converts colour.

Constants
---------
GRAY_WEIGHTS
    float32 (3,): the luminance weights of R, G, B.
SRGB_LINEAR_LUT
    float64 (256,): linear RGB of each uint8 sRGB level.
LAB_MATRIX
    float64 (3, 3): linear RGB -> (X/Xn, Y/Yn, Z/Zn) for the D65 white
    (skimage.color's ``xyz_from_rgb`` over the white point).
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import FrameError
from shmp.geometry._color_kernels import (
    LAB_MATRIX,
    lab_from_linear_nb,
    lab_from_linear_np,
    lab_of_srgb8,
    srgb_linear_np,
)

__all__ = ["rgb_to_gray", "rgb_to_lab", "GRAY_WEIGHTS", "SRGB_LINEAR_LUT", "LAB_MATRIX", "lab_of_srgb8"]

#: Luminance weights of R, G, B (those of skimage.color.rgb2gray), float32.
GRAY_WEIGHTS = np.array([0.2125, 0.7154, 0.0721], dtype=np.float32)
#: Linear RGB of each uint8 sRGB level (the inverse sRGB companding of ``i / 255``), float64 (256,).
SRGB_LINEAR_LUT = srgb_linear_np(np.arange(256) / 255.0)


def _unit_rgb(rgb):
    """``rgb`` as float32 in [0, 1], HxWx3 (uint8 is divided by 255)."""
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        got = f"{rgb.dtype} array of shape {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise FrameError(None, f"rgb must be an HxWx3 array, got {got}")
    if rgb.dtype == np.uint8:
        return rgb.astype(np.float32) / np.float32(255.0)
    if np.issubdtype(rgb.dtype, np.floating):
        if rgb.size and (np.nanmin(rgb) < 0 or np.nanmax(rgb) > 1):
            raise FrameError(None, "a float rgb image must lie in [0, 1]")
        return rgb.astype(np.float32, copy=False)
    raise FrameError(None, f"rgb must be uint8 or float in [0, 1], got {rgb.dtype}")


def rgb_to_gray(rgb):
    """Luminance in [0, 1]: ``0.2125 R + 0.7154 G + 0.0721 B`` (as skimage.color.rgb2gray).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3)
        uint8, or float in [0, 1].

    Returns
    -------
    ndarray of float32, shape (H, W)

    Raises
    ------
    FrameError
        If ``rgb`` is not HxWx3, or is float outside [0, 1].
    """
    x = _unit_rgb(rgb)
    return (x @ GRAY_WEIGHTS).astype(np.float32)


def rgb_to_lab(rgb):
    """CIELAB (D65, 2-degree observer) of an sRGB image, as skimage.color.rgb2lab.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3)
        uint8 (converted by the numba kernel through
        :data:`SRGB_LINEAR_LUT`), or float in [0, 1] (numpy).

    Returns
    -------
    ndarray of float32, shape (H, W, 3)
        L in [0, 100], a and b roughly in [-128, 127].

    Raises
    ------
    FrameError
        If ``rgb`` is not HxWx3, or is float outside [0, 1].
    """
    if isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3:
        return lab_from_linear_nb(SRGB_LINEAR_LUT, np.ascontiguousarray(rgb), LAB_MATRIX)
    return lab_from_linear_np(srgb_linear_np(_unit_rgb(rgb)))
