"""Capture conditions: depth registered to colour, the tool at the distance and size of the training frames."""

from __future__ import annotations

import numpy as np
import pytest

from shmp.core.errors import FrameError
from shmp.geometry import backproject, capture_problems, clean_depth, region_of_interest, registration_offset
from shmp.io.frame import Intrinsics
from shmp.synthetic import sample_frame


def _edge_scene(shape=(120, 160), shift=(0, 0)):
    """A bright box on a dark table and the box 10 cm nearer in depth, the depth moved by ``shift``."""
    H, W = shape
    rgb = np.full((H, W, 3), 40, np.uint8)
    depth = np.full((H, W), 0.9, np.float32)
    rgb[40:80, 50:110] = 220
    depth[40:80, 50:110] = 0.8
    return rgb, np.roll(depth, shift, axis=(0, 1))


@pytest.mark.parametrize("shape", [(120, 160), (480, 640)])
@pytest.mark.parametrize("shift", [(0, 0), (0, 12), (-8, 0), (6, -10)])
def test_registration_offset_recovers_a_planted_shift(shape, shift):
    """The depth of a box moved by (dy, dx) pixels: the offset found moves it back (to two pixels; four at half
    resolution), within the edge tolerance, with a gain over 1.5; a registered pair gives (0, 0) and gain 1."""
    k = max(1, shape[0] // 240)  # up to 24 px at 640x480, within the 32 px searched
    s = (shift[0] * k, shift[1] * k)
    rgb, depth = _edge_scene(shape, s)
    (dy, dx), gain = registration_offset(rgb, depth)
    tol = 2 if min(shape) < 400 else 4  # within the 2-pixel edge tolerance (at half resolution, twice)
    assert abs(dy + s[0]) <= tol and abs(dx + s[1]) <= tol
    if s == (0, 0):
        assert gain == pytest.approx(1.0)
    else:
        assert gain > 1.5


def test_registration_offset_without_discontinuities_and_bad_input():
    rgb = np.zeros((60, 80, 3), np.uint8)
    (dy, dx), gain = registration_offset(rgb, np.full((60, 80), 1.0, np.float32))
    assert (dy, dx) == (0, 0) and np.isnan(gain)
    with pytest.raises(FrameError):
        registration_offset(rgb, np.full((60, 81), 1.0, np.float32))


def test_capture_problems_of_synthetic_frames_none_until_the_depth_moves_or_the_tool_is_far():
    """A synthetic frame (as trained on) has no problem; its depth shifted 24 px, or the tool 3 m away, or the
    region 40 cm^2 at 3 m shrunk to a few pixels, each gives its sentence."""
    f = sample_frame("hammer_01", seed=1, view=3)
    roi = region_of_interest(backproject(clean_depth(f.depth)[0], f.intrinsics), f.rgb)[0]
    assert roi is not None
    assert capture_problems(f.rgb, f.depth, f.intrinsics, roi) == []
    moved = capture_problems(f.rgb, np.roll(f.depth, 24, axis=1), f.intrinsics, roi)
    assert len(moved) == 1 and "registered" in moved[0]
    dx = int(moved[0].split("shifted by ")[1].split(",")[0])
    assert abs(dx + 24) <= 4
    far = capture_problems(f.rgb, f.depth * 3.5, f.intrinsics, roi)
    assert any("m away" in p for p in far)
    tiny = np.zeros_like(roi)
    tiny[240, 320:323] = True
    small = capture_problems(f.rgb, f.depth, f.intrinsics, tiny)
    assert any("cm^2" in p for p in small)
    big = Intrinsics(fx=40.0, fy=40.0, cx=f.intrinsics.cx, cy=f.intrinsics.cy)  # a very wide lens: huge area
    assert any("cm^2" in p for p in capture_problems(f.rgb, f.depth, big, roi))
