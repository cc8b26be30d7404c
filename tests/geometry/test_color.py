"""Tests of shmp.geometry.color: RGB -> gray / CIELAB against skimage, and the one Lab kernel everywhere."""

from __future__ import annotations

import numpy as np
import pytest
import skimage.color

from shmp.core.errors import FrameError
from shmp.geometry import _color_kernels as colk
from shmp.geometry import color
from shmp.superpixels import slic_features


def all_colours(step=1):
    """Every uint8 sRGB colour (every ``step``-th level per channel) as an image."""
    lv = np.arange(0, 256, step, dtype=np.uint8)
    return np.stack(np.meshgrid(lv, lv, lv, indexing="ij"), axis=-1).reshape(len(lv), -1, 3)


def test_matches_skimage():
    rng = np.random.default_rng(10)
    rgb = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    np.testing.assert_allclose(color.rgb_to_lab(rgb), skimage.color.rgb2lab(rgb), atol=1e-3)
    f = rgb.astype(np.float32) / 255
    np.testing.assert_allclose(color.rgb_to_lab(f), skimage.color.rgb2lab(f), atol=1e-3)
    np.testing.assert_allclose(color.rgb_to_gray(rgb), skimage.color.rgb2gray(rgb), atol=1e-6)
    assert color.rgb_to_lab(rgb).dtype == np.float32 and color.rgb_to_gray(rgb).dtype == np.float32


def test_lab_kernel_matches_twin_on_every_colour():
    rgb = all_colours(step=2)  # 128^3 colours
    nb = colk.lab_from_linear_nb(color.SRGB_LINEAR_LUT, rgb, color.LAB_MATRIX)
    np.testing.assert_array_equal(nb, color.rgb_to_lab(rgb))
    np.testing.assert_allclose(nb, colk.lab_from_linear_np(colk.srgb_linear_np(rgb / 255.0)), atol=1e-4)
    np.testing.assert_array_equal(color.SRGB_LINEAR_LUT, colk.srgb_linear_np(np.arange(256) / 255.0))


def test_fused_slic_features_use_the_same_lab_bits():
    """The SLIC feature kernel converts colour through the same inlined routine."""
    rgb = all_colours(step=4)  # 64^3 colours
    missing = np.full(rgb.shape, np.nan, np.float32)
    for alpha in (1.0, 10.0):
        fused = slic_features(rgb, missing, missing, alpha, 0.05)
        given = slic_features(rgb, missing, missing, alpha, 0.05, lab=color.rgb_to_lab(rgb))
        np.testing.assert_array_equal(fused, given)
        np.testing.assert_array_equal(fused[0:3], np.moveaxis(color.rgb_to_lab(rgb) * np.float32(1 / alpha), 2, 0))


def test_bad_input_raises_frame_error():
    for bad in (np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), np.full((2, 2, 3), 2.0),
                np.zeros((2, 2, 3), np.int16), [[1, 2, 3]]):
        with pytest.raises(FrameError):
            color.rgb_to_lab(bad)
        with pytest.raises(FrameError):
            color.rgb_to_gray(bad)
