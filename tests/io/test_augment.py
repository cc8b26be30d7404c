"""Augmentation of frames (shmp.io.augment): labels, ranks, depth and intrinsics stay consistent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shmp.core.errors import ConfigError
from shmp.geometry import backproject
from shmp.io import Augmentation, Frame, FrameId, Intrinsics
from shmp.io.augment import (
    augment_frame,
    color_jitter,
    flip,
    random_augment,
    rotate,
    rotate90,
    scale,
)

#: label -> (column, row, radius) of its disc, around the principal point
_BLOBS = {1: (52, 40, 9), 2: (80, 52, 7), 4: (62, 64, 8)}
#: half a pixel at the frame's depth (0.8 m, f = 150 px): what nearest resampling may move a
#: disc's centroid by when the pixel grids line up (quarter turns, regular scales)
_HALF_PX = 0.5 * 0.8 / 150


def _frame(fx=150.0, fy=150.0, cx=63.4, cy=51.2, h=104, w=128, holes=True) -> Frame:
    """A textured frame: a gently tilted plane at 0.8 m with a bump, three labelled discs, some holes."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    depth = 0.8 + 0.0004 * (u - cx) + 0.0002 * (v - cy) - 0.01 * np.exp(-((u - 62) ** 2 + (v - 50) ** 2) / 300.0)
    labels = np.zeros((h, w), np.uint8)
    ranks = np.zeros((h, w, 7), np.uint8)
    for lab, (x0, y0, r) in _BLOBS.items():
        m = (u - x0) ** 2 + (v - y0) ** 2 <= r * r
        labels[m] = lab
        ranks[m] = 9
        ranks[m, lab - 1] = 1
    rng = np.random.default_rng(3)
    rgb = np.stack([(u * 2) % 256, (v * 2) % 256, (u + v) % 256], axis=-1).astype(np.uint8)
    rgb = (rgb // 2 + rng.integers(0, 100, size=rgb.shape)).astype(np.uint8)
    depth = depth.astype(np.float32)
    if holes:
        depth[5:9, 100:110] = np.nan  # a hole off the discs
    return Frame(rgb, depth, Intrinsics(fx, fy, cx, cy), labels, ranks, FrameId("mug_03", 7))


def _centroids(frame):
    """3D centroid (metres) of each label's pixels with depth."""
    pts = backproject(frame.depth, frame.intrinsics)
    out = {}
    for lab in _BLOBS:
        m = (frame.labels == lab) & np.isfinite(frame.depth)
        out[lab] = pts[m].astype(np.float64).mean(axis=0)
    return out


def _rz(deg):
    """Rz(-deg): what rotate(frame, deg) does to 3D points (x right, y down)."""
    a = math.radians(deg)
    return np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _same(a: Frame, b: Frame):
    assert a.intrinsics == b.intrinsics
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.ranks, b.ranks)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_rotate90_moves_every_point_exactly(k):
    f = _frame(fx=150.0, fy=140.0)
    g = rotate90(f, k)
    assert g.shape == (f.shape if k == 2 else f.shape[::-1])
    p, q = backproject(f.depth, f.intrinsics), backproject(g.depth, g.intrinsics)
    expected = np.rot90(p, k, axes=(0, 1)).copy()
    for _ in range(k):  # one quarter turn: (X, Y, Z) -> (Y, -X, Z)
        expected = np.stack([expected[..., 1], -expected[..., 0], expected[..., 2]], axis=-1)
    np.testing.assert_allclose(q, expected, atol=1e-6, equal_nan=True)
    np.testing.assert_array_equal(g.labels, np.rot90(f.labels, k))
    np.testing.assert_array_equal(g.ranks, np.rot90(f.ranks, k, axes=(0, 1)))
    _same(rotate90(g, 4 - k), f)


def test_flip_mirrors_the_scene():
    f = _frame()
    g = flip(f)
    assert g.intrinsics.cx == pytest.approx(f.shape[1] - 1 - f.intrinsics.cx)
    p, q = backproject(f.depth, f.intrinsics), backproject(g.depth, g.intrinsics)
    np.testing.assert_allclose(q[:, ::-1], p * np.array([-1, 1, 1], np.float32), atol=1e-6, equal_nan=True)
    c, d = _centroids(f), _centroids(g)
    for lab in _BLOBS:
        np.testing.assert_allclose(d[lab], c[lab] * [-1, 1, 1], atol=1e-6)
    v = flip(f, "vertical")
    assert v.intrinsics.cy == pytest.approx(f.shape[0] - 1 - f.intrinsics.cy)
    for lab, cen in _centroids(v).items():
        np.testing.assert_allclose(cen, c[lab] * [1, -1, 1], atol=1e-6)
    _same(flip(g), f)
    _same(flip(v, "vertical"), f)


@pytest.mark.parametrize("fy", [150.0, 135.0])
@pytest.mark.parametrize("angle", [25.0, -40.0])
def test_rotate_turns_label_centroids_about_the_optical_axis(angle, fy):
    f = _frame(fy=fy)
    g = rotate(f, angle)
    assert g.intrinsics == f.intrinsics and g.shape == f.shape
    c, d = _centroids(f), _centroids(g)
    for lab in _BLOBS:
        np.testing.assert_allclose(d[lab], _rz(angle) @ c[lab], atol=1e-3)  # 1 mm
        # nearest resampling: about the same number of pixels
        assert abs(int((g.labels == lab).sum()) - int((f.labels == lab).sum())) <= 0.08 * (f.labels == lab).sum()
    # a quarter turn about the principal point agrees with rotate90's 3D motion, up to nearest
    # resampling: with a fractional principal point every pixel takes a source up to half a
    # pixel off, the same offset for all
    q = _centroids(rotate(f, 90.0))
    for lab in _BLOBS:
        np.testing.assert_allclose(q[lab], [c[lab][1], -c[lab][0], c[lab][2]], atol=_HALF_PX)


def test_resampled_depth_is_never_interpolated_and_missing_stays_missing():
    f = _frame()
    for g in (rotate(f, 17.0), scale(f, 1.37, "resolution"), scale(f, 0.71, "resolution")):
        finite = g.depth[np.isfinite(g.depth)]
        assert np.isin(finite, f.depth[np.isfinite(f.depth)]).all()
        # the joint (label, ranks) values come from single source pixels
        src = {(int(a), *map(int, b)) for a, b in zip(f.labels.ravel(), f.ranks.reshape(-1, 7))}
        out = {(int(a), *map(int, b)) for a, b in zip(g.labels.ravel(), g.ranks.reshape(-1, 7))}
        assert out <= src | {(0,) + (0,) * 7}
    g = rotate(f, 17.0)
    assert np.isnan(g.depth).sum() > np.isnan(f.depth).sum()  # the hole and the corners turned in
    assert (g.labels[np.isnan(g.depth) & (g.rgb.sum(axis=-1) == 0)] == 0).all()


@pytest.mark.parametrize("s", [1.3, 0.75])
def test_scale_distance_moves_the_tool_along_the_axis(s):
    f = _frame()
    g = scale(f, s)  # default: the same camera, the tool nearer or farther
    assert g.shape == (round(f.shape[0] * s), round(f.shape[1] * s))
    assert (g.intrinsics.fx, g.intrinsics.fy) == (f.intrinsics.fx, f.intrinsics.fy)
    sx = g.shape[1] / f.shape[1]
    assert g.intrinsics.cx == pytest.approx((f.intrinsics.cx + 0.5) * sx - 0.5)
    z_ref = float(np.median(f.depth[(f.labels > 0) & np.isfinite(f.depth)]))
    dz = z_ref * (1 / math.sqrt(sx * g.shape[0] / f.shape[0]) - 1)
    c, d = _centroids(f), _centroids(g)
    for lab in _BLOBS:
        np.testing.assert_allclose(d[lab][:2], c[lab][:2], atol=_HALF_PX)  # physical size and position kept
        assert d[lab][2] == pytest.approx(c[lab][2] + dz, abs=1e-3)
        n0, n1 = int((f.labels == lab).sum()), int((g.labels == lab).sum())
        assert n1 == pytest.approx(n0 * sx * sx, rel=0.1)  # s times larger in pixels
    # relief kept: the bump is as deep as before
    np.testing.assert_allclose(np.nanmax(g.depth) - np.nanmin(g.depth), np.nanmax(f.depth) - np.nanmin(f.depth),
                               atol=2e-3)


def test_scale_resolution_keeps_every_point():
    f = _frame()
    g = scale(f, 1.5, "resolution")
    assert g.intrinsics.fx == pytest.approx(f.intrinsics.fx * 1.5)
    c, d = _centroids(f), _centroids(g)
    for lab in _BLOBS:
        np.testing.assert_allclose(d[lab], c[lab], atol=_HALF_PX)


def test_color_jitter_changes_colour_only():
    f = _frame()
    g = color_jitter(f, brightness=1.1, contrast=0.9, saturation=1.3, hue=0.05, white_balance=(1.05, 1.0, 0.9))
    assert g.intrinsics == f.intrinsics and not np.array_equal(g.rgb, f.rgb)
    np.testing.assert_array_equal(g.depth, f.depth)
    np.testing.assert_array_equal(g.labels, f.labels)
    np.testing.assert_array_equal(g.ranks, f.ranks)
    assert np.abs(color_jitter(f).rgb.astype(int) - f.rgb).max() <= 1  # identity up to rounding
    gray = color_jitter(f, saturation=0.0).rgb.astype(int)
    assert np.abs(gray[..., 0] - gray[..., 1]).max() <= 1


def test_random_augment_is_deterministic_and_keeps_the_tool():
    f = _frame()
    a, b = augment_frame(f, 3, seed=7), augment_frame(f, 3, seed=7)
    for x, y in zip(a, b):
        _same(x, y)
        assert x.id.tool == "mug_03" and x.id.frame == 7
    c = augment_frame(f, 3, seed=8)
    assert any(x.shape != y.shape or not np.array_equal(x.rgb, y.rgb) for x, y in zip(a, c))
    assert augment_frame(f, 0, seed=7) == []
    # a generator gives the same stream
    x = random_augment(f, np.random.default_rng(7))
    _same(x, a[0])
    # without flips and colour: the labels' 3D centroids move rigidly (turn about z, shift along z)
    cfg = Augmentation(flip=0.0, brightness=0, contrast=0, saturation=0, hue=0, white_balance=0, scale=(1, 1))
    g = random_augment(f, np.random.default_rng(1), cfg)
    c0, c1 = _centroids(f), _centroids(g)
    d01 = np.linalg.norm(c0[1] - c0[2])
    assert np.linalg.norm(c1[1] - c1[2]) == pytest.approx(d01, abs=1.5e-3)


@pytest.mark.filterwarnings("ignore:.*frames are not 640x480:UserWarning")
def test_real_crop_augments_consistently(real_sample_dir):
    from shmp.io import UMDDataset

    ds = UMDDataset(real_sample_dir)
    f = ds[0]
    for g in augment_frame(f, 3, seed=0):
        assert g.labels.shape == g.depth.shape == g.rgb.shape[:2] and g.ranks.shape[:2] == g.shape
        assert set(np.unique(g.labels)) <= set(np.unique(f.labels))
        assert np.isnan(g.depth).any() or np.isfinite(f.depth).all()


def test_bad_parameters_are_config_errors():
    f = _frame()
    with pytest.raises(ConfigError, match="flip"):
        Augmentation(flip=1.5)
    with pytest.raises(ConfigError, match="scale"):
        Augmentation(scale=(2.0, 1.0))
    with pytest.raises(ConfigError, match="rotation"):
        Augmentation(rotation=-1)
    with pytest.raises(ConfigError, match="scale_mode"):
        Augmentation(scale_mode="zoom")
    with pytest.raises(ConfigError, match="scale factor"):
        scale(f, -1.0)
    with pytest.raises(ConfigError, match="mode"):
        scale(f, 1.2, "zoom")
    with pytest.raises(ConfigError, match="angle"):
        rotate(f, float("nan"))
    with pytest.raises(ConfigError, match="axis"):
        flip(f, "diagonal")
    with pytest.raises(ConfigError, match="white_balance"):
        color_jitter(f, white_balance=(1, 1))
    with pytest.raises(ConfigError, match="copies"):
        augment_frame(f, -1)
