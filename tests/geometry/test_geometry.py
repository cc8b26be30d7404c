"""Tests of shmp.geometry on analytic surfaces rendered through the camera model.

Depth maps of a plane, a sphere, a cylinder and a bowl (the inside of a
sphere) are made by ray casting through ``Intrinsics.primesense(w, h)``;
normals and curvatures are compared with their closed forms at stated
tolerances, and each numba kernel with its numpy twin. The colour
conversions the package re-exports are tested in ``test_color.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
import skimage.color

from shmp import geometry as g
from shmp.core import features
from shmp.core.errors import ConfigError, FrameError, ShmpError
from shmp.geometry import _curvature_kernels as ck
from shmp.geometry import _depth_kernels as dk
from shmp.geometry import _normal_kernels as nk
from shmp.geometry import _quadric_kernels as qk
from shmp.geometry import _roi_kernels as rk
from shmp.geometry import color
from shmp.geometry import roi as roi_module
from shmp.geometry.normals import _box_moments
from shmp.io.frame import Frame, Intrinsics
from shmp.io.umd import read_frame

W, H = 96, 80
K = Intrinsics.primesense(W, H)
#: curvature methods: the fast normal-field fit (default) and the quadric reference
METHODS = ("weingarten", "quadric")


def rays(intr=K, w=W, h=H):
    """Ray directions (H, W, 3) with z = 1, so the ray parameter is the depth."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    return np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)


def render_plane(normal, offset):
    """Depth of the plane ``n . X = offset``."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    d = rays()
    return (offset / (d @ n)).astype(np.float32), n


def render_sphere(centre, r, inside=False):
    """Depth of a sphere: near side, or far side (``inside``: a bowl seen from inside)."""
    d = rays()
    c = np.asarray(centre, float)
    a = np.sum(d * d, -1)
    b = -2.0 * (d @ c)
    cc = c @ c - r * r
    disc = b * b - 4 * a * cc
    sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
    t = (-b + (sq if inside else -sq)) / (2 * a)
    return t.astype(np.float32)


def render_cylinder(x0, z0, r):
    """Depth of a vertical cylinder (axis parallel to y through (x0, *, z0)), near side."""
    d = rays()
    a = d[..., 0] ** 2 + d[..., 2] ** 2
    b = -2.0 * (d[..., 0] * x0 + d[..., 2] * z0)
    cc = x0 * x0 + z0 * z0 - r * r
    disc = b * b - 4 * a * cc
    t = (-b - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
    return t.astype(np.float32)


def degrade(depth, rng, noise=0.0, holes=0.0):
    """Gaussian noise (metres) and random single-pixel holes."""
    d = depth + rng.normal(0, noise, depth.shape).astype(np.float32) if noise else depth.copy()
    if holes:
        d[rng.random(d.shape) < holes] = np.nan
    return d


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


def interior(mask, margin):
    """Pixels of ``mask`` at least ``margin`` pixels from its outside (and the border)."""
    from scipy import ndimage

    m = np.pad(mask, 1)
    return ndimage.binary_erosion(m, iterations=margin)[1:-1, 1:-1]


def geometry_of(depth, noise):
    if noise:
        depth, _ = g.clean_depth(depth)
    p = g.backproject(depth, K)
    n = g.surface_normals(p)
    return p, n


# --------------------------------------------------------------------------
# back-projection and depth clean-up
# --------------------------------------------------------------------------
def test_backproject_formula_and_nan():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 1.5, (H, W)).astype(np.float32)
    d[3, 5] = np.nan
    p = g.backproject(d, K)
    assert p.dtype == np.float32 and p.shape == (H, W, 3)
    v, u = 7, 11
    np.testing.assert_allclose(p[v, u], [(u - K.cx) * d[v, u] / K.fx, (v - K.cy) * d[v, u] / K.fy, d[v, u]],
                               rtol=1e-6)
    assert np.all(np.isnan(p[3, 5]))
    assert np.isfinite(p).sum() == 3 * (H * W - 1)


def test_clean_depth_fill_twin_and_mask():
    rng = np.random.default_rng(1)
    d, _ = render_plane((0.1, -0.3, -1.0), -0.9)
    d = degrade(d, rng, holes=0.2)
    d[10:14, 20:40] = np.nan  # a 4-row hole: filled along columns only
    d[40:70, 50:90] = np.nan  # too wide to fill
    nb = dk.fill_holes_nb(d, 5, 0.02)
    np_ = dk.fill_holes_np(d, 5, 0.02)
    np.testing.assert_allclose(nb, np_, rtol=1e-6, equal_nan=True)
    filled, measured = g.clean_depth(d, max_gap=5, smooth_sigma=0)
    np.testing.assert_array_equal(measured, np.isfinite(d))
    np.testing.assert_array_equal(filled[measured], d[measured])
    # holes in a plane are filled close to the plane (linear interpolation of Z
    # over at most 5 px of a plane at 0.9 m: error well below 1 mm)
    truth, _ = render_plane((0.1, -0.3, -1.0), -0.9)
    ok = np.isfinite(filled) & ~measured
    assert ok.sum() > 0.15 * H * W
    assert np.max(np.abs(filled[ok] - truth[ok])) < 5e-4
    assert np.all(np.isnan(filled[50:60, 65:75]))  # the middle of the wide hole stays NaN


def test_clean_depth_never_bridges_a_discontinuity():
    d = np.full((H, W), 0.8, np.float32)
    d[:, W // 2:] = 1.0  # a 20 cm step
    d[:, W // 2 - 2:W // 2 + 2] = np.nan  # hole on the step
    d[20, 10:13] = np.nan  # hole inside the near side
    filled, _measured = g.clean_depth(d, max_gap=8, edge_threshold=0.02, smooth_sigma=1.5)
    assert np.all(np.isnan(filled[:, W // 2 - 2:W // 2 + 2]))
    np.testing.assert_allclose(filled[20, 10:13], 0.8, atol=1e-6)
    # smoothing keeps each side exactly at its value
    np.testing.assert_allclose(filled[:, :W // 2 - 2], 0.8, atol=1e-6)
    np.testing.assert_allclose(filled[:, W // 2 + 2:], 1.0, atol=1e-6)


def test_smooth_twin_and_noise_reduction():
    rng = np.random.default_rng(2)
    truth, _ = render_plane((0.0, -0.5, -1.0), -0.8)
    d = degrade(truth, rng, noise=0.002, holes=0.05)
    nb = dk.smooth_depth_nb(d, 2, 1.0, 0.02)
    np_ = dk.smooth_depth_np(d, 2, 1.0, 0.02)
    np.testing.assert_allclose(nb, np_, rtol=1e-5, atol=1e-7, equal_nan=True)
    ok = np.isfinite(nb)
    assert np.std((nb - truth)[ok]) < 0.5 * np.std((d - truth)[ok])


# --------------------------------------------------------------------------
# normals
# --------------------------------------------------------------------------
def test_eigvec_closed_form_matches_eigh():
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.normal(size=(3, 3))
        c = a @ a.T * rng.uniform(1e-6, 1)
        x = np.array(nk.smallest_eigvec_sym3(c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2]))
        e = np.linalg.eigh(c)[1][:, 0]
        assert abs(abs(x @ e) - 1) < 1e-6


@pytest.mark.parametrize("noise,holes", [(0.0, 0.0), (0.001, 0.05)])
def test_normals_plane(noise, holes):
    rng = np.random.default_rng(4)
    depth, n_true = render_plane((0.2, -0.4, -1.0), -0.9)
    n_true = n_true if n_true @ [0, 0, 1] < 0 else -n_true  # facing the camera
    p, n = geometry_of(degrade(depth, rng, noise, holes), noise)
    ok = np.isfinite(n[..., 0])
    assert ok.mean() > 0.9
    np.testing.assert_allclose(np.linalg.norm(n[ok], axis=1), 1.0, atol=1e-5)
    assert np.all(np.sum(n[ok] * p[ok], axis=1) < 0)
    ang = angle_deg(n[ok], n_true)
    if noise == 0:
        assert ang.max() < 0.05  # exact up to float32
    else:
        assert np.median(ang) < 2.0 and np.percentile(ang, 95) < 5.0


def test_normals_kernel_matches_twin():
    rng = np.random.default_rng(5)
    d = degrade(render_sphere((0.01, 0.0, 0.7), 0.08), rng, 0.001, 0.05)
    p = g.backproject(d, K)
    nb = g.surface_normals(p, window=7)
    np_ = nk.normals_pca_np(p, 3, 0.01, 3)
    both = np.isfinite(nb[..., 0]) & np.isfinite(np_[..., 0])
    assert np.array_equal(np.isfinite(nb[..., 0]), np.isfinite(np_[..., 0]))
    assert angle_deg(nb[both], np_[both]).max() < 0.05


def test_normals_sphere_and_gating():
    r, c = 0.08, np.array([0.0, 0.0, 0.7])
    d = render_sphere(c, r)
    p = g.backproject(d, K)
    n = g.surface_normals(p)
    truth = (p - c) / r  # outward = camera-facing on the near side
    ok = interior(np.isfinite(d), 6) & np.isfinite(n[..., 0])
    assert np.median(angle_deg(n[ok], truth[ok])) < 1.0
    # a window straddling a 10 cm step: the gate keeps the far side out
    step = np.full((H, W), 0.8, np.float32)
    step[:, W // 2:] = 0.9
    ns = g.surface_normals(g.backproject(step, K))
    assert np.all(angle_deg(ns.reshape(-1, 3), [0, 0, -1]) < 0.05)


def test_normals_box_matches_pca_on_smooth_surfaces():
    for depth in (render_plane((0.2, -0.4, -1.0), -0.9)[0], render_cylinder(0.0, 0.9, 0.4)):
        p = g.backproject(depth, K)
        a = g.surface_normals(p, window=5, range_tol=0.05)
        b = g.surface_normals(p, window=5, method="box")
        ok = interior(np.isfinite(depth), 3)
        assert angle_deg(a[ok], b[ok]).max() < 0.1


# --------------------------------------------------------------------------
# curvature, shape index, curvedness
# --------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("noise,holes", [(0.0, 0.0), (0.0005, 0.03)])
@pytest.mark.parametrize("method", METHODS)
def test_curvature_plane(noise, holes, method):
    rng = np.random.default_rng(6)
    depth, _ = render_plane((0.1, -0.5, -1.0), -0.8)
    p, n = geometry_of(degrade(depth, rng, noise, holes), noise)
    # 0.5 mm noise: a 15 px window (about 2 cm here); noise-free: the default 11
    k1, k2 = g.principal_curvatures(p, n, window=15 if noise else 11, method=method)
    ok = np.isfinite(k1)
    assert ok.mean() > 0.9
    assert np.all(k1[ok] >= k2[ok])
    # 1/m: flat beyond a 1 km radius without noise; with noise below 1.5 1/m,
    # against 10 1/m for the 10 cm sphere below
    tol = 1e-3 if noise == 0 else 1.5
    assert np.median(np.abs(k1[ok])) < tol and np.median(np.abs(k2[ok])) < tol


@pytest.mark.parametrize("noise,holes", [(0.0, 0.0), (0.0005, 0.03)])
@pytest.mark.parametrize("method", METHODS)
def test_curvature_sphere_convex(noise, holes, method):
    rng = np.random.default_rng(7)
    r = 0.1
    d = render_sphere((0.0, 0.0, 0.75), r)
    p, n = geometry_of(degrade(d, rng, noise, holes), noise)
    k1, k2 = g.principal_curvatures(p, n, window=15 if noise else 11, method=method)
    ok = interior(np.isfinite(d), 8) & np.isfinite(k1)
    # noise spreads k1 up and k2 down (they are sorted); their mean stays unbiased
    rel = 0.03 if noise == 0 else 0.2
    assert abs(np.median(k1[ok]) * r - 1) < rel and abs(np.median(k2[ok]) * r - 1) < rel
    assert abs(np.median(k1[ok] + k2[ok]) * r / 2 - 1) < 0.03
    si = g.shape_index(k1[ok], k2[ok])
    assert np.median(si) < (-0.98 if noise == 0 else -0.85)  # convex umbilic: the -1 extreme
    np.testing.assert_allclose(np.median(g.curvedness(k1[ok], k2[ok])), 1 / r, rtol=rel)


@pytest.mark.parametrize("method", METHODS)
def test_curvature_bowl_concave(method):
    r = 0.3
    d = render_sphere((0.0, 0.0, 0.6), r, inside=True)  # far side: the inside of a bowl
    p, n = geometry_of(d, 0)
    k1, k2 = g.principal_curvatures(p, n, method=method)
    ok = interior(np.isfinite(d), 8) & np.isfinite(k1)
    np.testing.assert_allclose(np.median(k1[ok]), -1 / r, rtol=0.03)
    np.testing.assert_allclose(np.median(k2[ok]), -1 / r, rtol=0.03)
    assert np.median(g.shape_index(k1[ok], k2[ok])) > 0.9


@pytest.mark.parametrize("noise,holes", [(0.0, 0.0), (0.0005, 0.03)])
@pytest.mark.parametrize("method", METHODS)
def test_curvature_cylinder(noise, holes, method):
    rng = np.random.default_rng(8)
    r = 0.1
    d = render_cylinder(0.0, 0.75, r)
    p, n = geometry_of(degrade(d, rng, noise, holes), noise)
    k1, k2 = g.principal_curvatures(p, n, window=15 if noise else 11, method=method)
    ok = interior(np.isfinite(d), 8) & np.isfinite(k1)
    rel = 0.03 if noise == 0 else 0.05
    assert abs(np.median(k1[ok]) * r - 1) < rel
    assert abs(np.median(k2[ok]) * r) < rel
    si = g.shape_index(k1[ok], k2[ok])
    assert abs(np.median(si) + 0.5) < (0.02 if noise == 0 else 0.05)


def test_curvature_kernel_matches_twin():
    rng = np.random.default_rng(9)
    d = degrade(render_sphere((0.0, 0.0, 0.7), 0.1), rng, 0.0005, 0.05)
    p = g.backproject(d, K)
    n = g.surface_normals(p, window=7)
    sl = (slice(30, 46), slice(40, 60))
    ps, ns = np.ascontiguousarray(p[sl]), np.ascontiguousarray(n[sl])
    a1, a2 = g.principal_curvatures(ps, ns, window=7, method="quadric")
    b1, b2 = qk.curvatures_quadric_np(ps, ns, 3, 0.01, 6)
    assert np.array_equal(np.isfinite(a1), np.isfinite(b1))
    ok = np.isfinite(a1)
    assert ok.sum() > 100
    np.testing.assert_allclose(a1[ok], b1[ok], rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(a2[ok], b2[ok], rtol=1e-3, atol=1e-3)


def test_curvature_weingarten_kernel_matches_twin():
    rng = np.random.default_rng(12)
    d = degrade(render_sphere((0.0, 0.0, 0.7), 0.1), rng, 0.0005, 0.05)
    d[20:24, 30:36] = np.nan  # a hole the window must skip
    p = g.backproject(d, K)
    n = g.surface_normals(p, window=7)
    n[40:43, 50:52] = np.nan  # points without a normal are left out of the fit
    for step in (1, 2):
        a1, a2 = g.principal_curvatures(p, n, window=7, step=step)
        b1, b2 = ck.curvatures_weingarten_np(p, n, 3, 0.01, 6, step)
        _compare_weingarten(a1, a2, b1, b2)


def _compare_weingarten(a1, a2, b1, b2):
    assert np.array_equal(np.isfinite(a1), np.isfinite(b1))
    ok = np.isfinite(a1)
    assert ok.sum() > 1000
    assert np.all(a1[ok] >= a2[ok])
    # float32 window sums against float64: 1/m against curvatures of about 10 1/m
    np.testing.assert_allclose(a1[ok], b1[ok], rtol=1e-3, atol=2e-2)
    np.testing.assert_allclose(a2[ok], b2[ok], rtol=1e-3, atol=2e-2)


def render_saddle(z0, ra, rb):
    """Depth of ``Z = z0 + X^2 / (2 ra) - Y^2 / (2 rb)`` (solved along each ray)."""
    d = rays()
    a = d[..., 0] ** 2 / (2 * ra) - d[..., 1] ** 2 / (2 * rb)
    # a t^2 - t + z0 = 0, the root near z0
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(np.abs(a) > 1e-12, (1 - np.sqrt(1 - 4 * a * z0)) / (2 * a), z0)
    return t.astype(np.float32)


def test_curvature_fast_matches_quadric_on_smooth_surfaces():
    """Weingarten fit against the quadric fit on smooth noise-free surfaces."""
    surfaces = (render_sphere((0.02, -0.01, 0.7), 0.12), render_cylinder(0.01, 0.8, 0.15),
                render_saddle(0.8, 0.2, 0.3), render_sphere((0.0, 0.0, 0.55), 0.25, inside=True))
    for d in surfaces:
        p, n = geometry_of(d, 0)
        f1, f2 = g.principal_curvatures(p, n)
        q1, q2 = g.principal_curvatures(p, n, method="quadric")
        # the fast fit reads normals up to 5 + 5 px away: compare where both
        # windows are whole (nearer the border the truncated normal windows
        # bias it by up to about 6 % of the curvature scale)
        ok = interior(np.isfinite(d), 11) & np.isfinite(f1) & np.isfinite(q1)
        assert ok.mean() > 0.5
        scale = np.median(np.abs(q1[ok]) + np.abs(q2[ok]))  # about 2 / r
        # every pixel within 2 % of the curvature scale, the median within 0.5 %
        for f, q in ((f1, q1), (f2, q2)):
            err = np.abs(f[ok] - q[ok]) / scale
            assert np.median(err) < 0.005 and err.max() < 0.02


def test_shape_index_and_curvedness_closed_forms():
    k1 = np.array([1.0, 1.0, 2.0, 0.0, -1.0, 0.0, 3.0, np.nan])
    k2 = np.array([1.0, 0.0, -2.0, 0.0, -1.0, -1.0, 1.0, 0.0])
    si = g.shape_index(k1, k2)
    expected = -(2 / np.pi) * np.arctan(np.divide(k1 + k2, k1 - k2, where=k1 != k2, out=np.zeros(8)))
    expected[[0, 3, 4]] = [-1.0, 0.0, 1.0]  # the umbilic limits
    np.testing.assert_allclose(si[:7], expected[:7], atol=1e-6)
    assert np.isnan(si[7])
    np.testing.assert_allclose(g.curvedness(k1, k2)[:7], np.sqrt((k1 ** 2 + k2 ** 2) / 2)[:7], rtol=1e-6)
    assert np.all(np.abs(si[:7]) <= 1)
    with pytest.raises(ConfigError):
        g.shape_index(np.array([0.0]), np.array([1.0]))


# --------------------------------------------------------------------------
# HoG-depth, appearance, raw maps
# --------------------------------------------------------------------------
def test_hog_depth_orientation_bins():
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    for depth, b in (((0.8 + 0.001 * u).astype(np.float32), 0), ((0.8 + 0.001 * v).astype(np.float32), 2),
                     ((0.8 + 0.001 * (u + v)).astype(np.float32), 1)):
        h = g.hog_depth(depth, n_orientations=4, cell=5)
        assert h.shape == (H, W, 4) and h.dtype == np.float32 and np.all(np.isfinite(h))
        inner = h[5:-5, 5:-5]
        assert np.all(np.argmax(inner, axis=2) == b)
        np.testing.assert_allclose(inner[..., b], 1.0, atol=1e-3)


def test_reexports_are_the_shared_homes():
    """Feature kinds come from shmp.core.features and colour from shmp.geometry.color, not copies."""
    assert g.RAW_FEATURE_KINDS is features.RAW_FEATURE_KINDS
    assert g.RAW_FEATURE_CHANNELS is features.RAW_FEATURE_CHANNELS
    assert g.rgb_to_lab is color.rgb_to_lab and g.rgb_to_gray is color.rgb_to_gray


def test_raw_feature_maps_on_real_frame(real_sample_dir):
    path = min((real_sample_dir / "tools" / "mug_03").glob("*_rgb.jpg"))
    frame = read_frame(path)
    depth = frame.depth.copy()
    depth[5:15, 5:40] = np.nan  # a hole clean-up cannot fill
    frame = Frame(frame.rgb, depth, frame.intrinsics)
    maps = g.raw_feature_maps(frame)
    assert tuple(maps) == g.RAW_FEATURE_KINDS
    for kind, m in maps.items():
        assert m.dtype == np.float32 and m.shape == frame.shape + (g.RAW_FEATURE_CHANNELS[kind],)
        assert np.all(np.isfinite(m)), kind
    filled, _ = g.clean_depth(depth)
    ok = np.isfinite(filled)
    np.testing.assert_array_equal(maps["depth"][ok, 0], filled[ok])
    np.testing.assert_allclose(np.linalg.norm(maps["normal"], axis=2), 1.0, atol=1e-5)
    assert np.all(np.abs(maps["curvature"]) < 1)
    assert np.all(maps["curvature"][..., 0] >= maps["curvature"][..., 1])
    np.testing.assert_allclose(maps["gray"][..., 0], skimage.color.rgb2gray(frame.rgb), atol=1e-6)
    sub = g.raw_feature_maps(frame, kinds=("gray", "normal"))
    assert tuple(sub) == ("gray", "normal")
    np.testing.assert_array_equal(sub["normal"], maps["normal"])
    # geometry given once (as the pipeline shares it with the superpixels): same maps
    p = g.backproject(filled, frame.intrinsics)
    given = g.raw_feature_maps(frame, points=p, normals=g.surface_normals(p))
    for kind in g.RAW_FEATURE_KINDS:
        np.testing.assert_array_equal(given[kind], maps[kind])


def test_sicv_map_on_sphere_cylinder_and_plane():
    """The ``sicv`` raw map is eq. 3.1's shape index and tanh(curvedness * s):
    -1 on the outside of a sphere, -1/2 on a cylinder, 0 (undefined) on a plane."""
    for depth, si_ref, cv_ref in ((render_sphere((0.0, 0.0, 0.75), 0.1), -1.0, 10.0),
                                  (render_cylinder(0.0, 0.8, 0.1), -0.5, 10.0 / np.sqrt(2.0)),
                                  (np.full((H, W), 0.8, np.float32), 0.0, 0.0)):
        frame = Frame(np.zeros((H, W, 3), np.uint8), depth, K)
        m = g.raw_feature_maps(frame, kinds=("sicv", "curvature"))
        assert m["sicv"].shape == (H, W, 2) and np.all(np.isfinite(m["sicv"]))
        ok = interior(np.isfinite(depth), 10)
        assert abs(np.median(m["sicv"][ok, 0]) - si_ref) < 0.05
        np.testing.assert_allclose(np.median(m["sicv"][ok, 1]), np.tanh(cv_ref * g.CURVATURE_SCALE), atol=0.01)
        # the same principal curvatures as the ``curvature`` map
        k1 = np.arctanh(m["curvature"][ok, 0]) / g.CURVATURE_SCALE
        k2 = np.arctanh(m["curvature"][ok, 1]) / g.CURVATURE_SCALE
        np.testing.assert_allclose(m["sicv"][ok, 1], np.tanh(g.curvedness(k1, k2) * g.CURVATURE_SCALE), atol=1e-4)
    assert features.resolve_features("chapter3") == ("depth", "normal", "curvature", "sicv")
    assert features.feature_family("sicv") == "geometry"


def test_support_plane_roi_finds_the_object_on_a_tilted_table():
    """RANSAC finds a tilted table under noise and holes; the ROI is the sphere
    standing on it (dilated), not the table; no dominant plane keeps everything."""
    rng = np.random.default_rng(5)
    table, n_true = render_plane((0.0, -0.5, -1.0), -0.9)   # n . X = -0.9, n towards the camera
    r = 0.015  # about 15 % of the 96x80 frame at f = 570 px
    x0 = np.array([0.005, 0.0, 0.0])
    x0[2] = (-0.9 - n_true @ x0) / n_true[2]                 # a point of the table
    c = x0 + r * n_true                                       # a ball resting on it
    sphere = render_sphere(c, r)
    depth = np.where(np.isfinite(sphere) & (sphere < table), sphere, table).astype(np.float32)
    depth = degrade(depth, rng, 0.001, 0.02)
    p = g.backproject(depth, K)
    n, off, frac = g.fit_support_plane(p, random_state=0)
    assert frac > 0.6 and abs(abs(n @ n_true) - 1) < 1e-3
    assert off > 0  # the camera on the positive side
    on_sphere = np.isfinite(sphere) & (sphere < table - 0.01)
    roi = g.support_plane_roi(p, dilate=2, random_state=0)
    assert roi[on_sphere].mean() > 0.97
    assert roi[~on_sphere].mean() < 0.05
    # seeded: same result again
    np.testing.assert_array_equal(roi, g.support_plane_roi(p, dilate=2, random_state=0))
    # a scene of two perpendicular walls has no plane with 60 % of the points: all kept
    walls = np.where(np.arange(W)[None, :] < W // 2, render_plane((1.0, 0, -1.0), -0.6)[0],
                     render_plane((-1.0, 0, -1.0), -0.6)[0]).astype(np.float32)
    assert g.support_plane_roi(g.backproject(walls, K), min_plane=0.6).all()
    seg = (np.arange(H)[:, None] // 20 * 100 + np.arange(W)[None, :] // 20)
    seg = np.unique(seg, return_inverse=True)[1].reshape(H, W)
    keep = g.segments_in_roi(seg, roi)
    assert keep[np.unique(seg[on_sphere])].mean() > 0.9 and keep.mean() < 0.3
    with pytest.raises(ConfigError):
        g.segments_in_roi(seg, roi[:-1])


def _ransac_reference(P, tol, n_draws, rng):
    """Plain RANSAC on every point (three-point draws, inliers counted on all points), then least squares."""
    best, best_n = None, -1
    for _ in range(n_draws):
        a, b, c = P[rng.choice(len(P), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        k = int(np.sum(np.abs((P - a) @ n) < tol))
        if k > best_n:
            best, best_n = (n, a), k
    n, a = best
    inl = P[np.abs((P - a) @ n) < tol]
    c = inl.mean(axis=0)
    n = np.linalg.svd(inl - c)[2][-1]
    off = -n @ c
    return (n, off) if off > 0 else (-n, -off)


@pytest.mark.parametrize("grid", [False, True])
def test_fit_support_plane_matches_plain_ransac_on_a_plane_with_outliers(grid):
    """The grid-subsampled RANSAC recovers the analytic plane under noise and 35 % outliers, as a plain
    RANSAC + least squares on every point does; same seed, same plane."""
    rng = np.random.default_rng(3)
    n_true = np.array([0.1, -0.6, -0.8]) / np.linalg.norm([0.1, -0.6, -0.8])
    off_true = 0.7                                                # n . p + 0.7 = 0 on the plane
    h, w = 200, 260
    u, v = np.meshgrid(np.linspace(-0.3, 0.3, w), np.linspace(-0.25, 0.25, h))
    e1 = np.cross(n_true, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_true, e1)
    P = -off_true * n_true + u[..., None] * e1 + v[..., None] * e2
    P = P + rng.normal(0, 0.001, P.shape) * n_true                 # 1 mm noise along the normal
    out = rng.random((h, w)) < 0.35
    P[out] += rng.uniform(0.02, 0.3, (out.sum(), 1)) * n_true + rng.normal(0, 0.05, (out.sum(), 3))
    P[rng.random((h, w)) < 0.05] = np.nan
    pts = P.astype(np.float32) if grid else P.reshape(-1, 3)
    n, off, frac = g.fit_support_plane(pts, random_state=0)
    assert abs(n @ n_true) > 1 - 1e-4 and abs(off - off_true) < 1e-3
    assert 0.55 < frac < 0.7                                      # about 65 % of the valid points
    Pv = P.reshape(-1, 3)[np.isfinite(P.reshape(-1, 3)).all(axis=1)]
    n_ref, off_ref = _ransac_reference(Pv[::7], 0.006, 200, np.random.default_rng(0))
    assert abs(n @ n_ref) > 1 - 1e-4 and abs(off - off_ref) < 1e-3
    again = g.fit_support_plane(pts, random_state=0)
    np.testing.assert_array_equal(n, again[0])
    assert off == again[1]
    with pytest.raises(ConfigError):
        g.fit_support_plane(pts, inlier_tol=0.0)
    with pytest.raises(ConfigError):
        g.fit_support_plane(np.full((5, 3), np.nan))


def test_roi_kernels_match_numpy_twins():
    rng = np.random.default_rng(8)
    S = rng.normal(size=(500, 3))
    N = rng.normal(size=(40, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    d = rng.normal(size=40) * 0.1
    np.testing.assert_array_equal(rk.ransac_counts_nb(S, N, d, 0.3), rk.ransac_counts_np(S, N, d, 0.3))
    for r in (1, 2, 6):
        a = (rng.random((37, 53)) < 0.4).astype(np.float32) * rng.random((37, 53)).astype(np.float32)
        np.testing.assert_allclose(rk.box_sum_nb(a, r), rk.box_sum_np(a, r), atol=1e-4)
    # box sums against scipy (zero padding): uniform_filter times the window area
    from scipy import ndimage
    np.testing.assert_allclose(rk.box_sum_nb(a, 2), 25 * ndimage.uniform_filter(a.astype(np.float64), 5,
                                                                                mode="constant"), atol=1e-4)
    pts = rng.normal(size=(30, 40, 3)).astype(np.float32)
    pts[rng.random((30, 40)) < 0.1] = np.nan
    rgb = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    n = np.array([0.0, 0.6, -0.8])
    basis = np.array([[1.0, 0.0], [0.0, 0.8], [0.0, 0.6]])
    eq = np.array([[1.0, 0.0, -1.5], [-1.0, 0.0, -1.5], [0.0, 1.0, -1.5], [0.0, -1.0, -1.5]])  # |a|, |b| <= 1.5
    ci = np.linalg.inv(np.diag([400.0, 300.0, 500.0]))
    for c in (rgb, np.zeros((0, 0, 3), np.uint8)):
        dn, cn = rk.roi_pass_nb(pts, n, 0.1, 0.2, 1.5, -0.3, basis, eq, c, np.full(3, 128.0), ci, 3.0)
        dp, cp = rk.roi_pass_np(pts, n, 0.1, 0.2, 1.5, -0.3, basis, eq, c, np.full(3, 128.0), ci, 3.0)
        np.testing.assert_allclose(dn, dp, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(cn, cp)
        assert len(np.unique(cn)) >= 3                             # the bits are exercised
    mask = rng.random((40, 50)) < 0.3
    mask[10:20, 10:30] = True
    mask[14:16, 14:16] = False                                     # a hole
    from shmp.geometry.roi import _fill_holes
    np.testing.assert_array_equal(_fill_holes(mask), ndimage.binary_fill_holes(mask))


def _table_scene(box_height, rng, handle=False, w=320, h=240):
    """A tilted table with a flat box (``box_height`` metres thick) lying on it, at 640x480-like scale.

    ``handle``: a 2 cm high block at the box's end (the raised part of a tool) and, far from it, a stain
    of the box's colour on the table. Returns points, the box, the stain, the rgb with the table's colour
    everywhere and the rgb with the box (and stain) coloured.
    """
    intr = Intrinsics.primesense(w, h)
    n_true = np.array([0.0, -0.6, -0.8])
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ray = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    table = -0.6 / (ray @ n_true)                                 # n . X = -0.6
    box = (np.abs(u - w * 0.5) < w * 0.12) & (np.abs(v - h * 0.6) < h * 0.03)   # a knife-like slab
    top = (-0.6 + box_height) / (ray @ n_true)                    # box_height above the table (towards the camera)
    depth = np.where(box, top, table)
    stain = np.zeros_like(box)
    if handle:
        block = (np.abs(u - w * 0.68) < w * 0.06) & (np.abs(v - h * 0.6) < h * 0.04)
        depth = np.where(block, (-0.6 + 0.02) / (ray @ n_true), depth)
        stain = (np.abs(u - w * 0.2) < w * 0.05) & (np.abs(v - h * 0.25) < h * 0.05)
    depth = depth.astype(np.float32) + rng.normal(0, 0.0005, depth.shape).astype(np.float32)
    rgb = np.zeros((h, w, 3), np.uint8) + np.array([150, 120, 90], np.uint8)
    rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
    rgb_tool = rgb.copy()
    rgb_tool[box | stain] = (60, 60, 70)
    return g.backproject(depth, intr), box, stain, rgb, rgb_tool


def test_support_plane_roi_keeps_a_flat_box_just_above_the_table():
    """A slab 2.5 mm thick (below the 4 mm ``height``) is found by its smoothed height; one 0.5 mm thick
    (within the noise) next to a raised block by its colour; neither without those tests; the table and
    a stain of the slab's colour away from the block are left out."""
    from scipy import ndimage

    rng = np.random.default_rng(2)
    p, box, _, rgb, rgb_tool = _table_scene(0.0025, rng)
    near = ndimage.binary_dilation(box, iterations=8)               # the box and the default dilation
    assert g.support_plane_roi(p, flat_height=None, colour_tol=None)[box].mean() < 0.2  # plain height misses it
    roi = g.support_plane_roi(p)
    assert roi[box].mean() > 0.98 and roi[~near].mean() < 0.005
    np.testing.assert_array_equal(roi, g.support_plane_roi(p, random_state=0))  # seeded
    p, box, stain, rgb, rgb_tool = _table_scene(0.0005, rng, handle=True)
    assert g.support_plane_roi(p, rgb_tool, colour_tol=None)[box].mean() < 0.5
    roi = g.support_plane_roi(p, rgb_tool)
    assert roi[box].mean() > 0.98 and roi[stain].mean() < 0.02
    assert roi[~ndimage.binary_dilation(box, iterations=40)].mean() < 0.005
    assert g.support_plane_roi(p, rgb)[box].mean() < 0.5             # same colour as the table: not found
    with pytest.raises(FrameError):
        g.support_plane_roi(p, rgb[:-1])
    with pytest.raises(ConfigError):
        g.support_plane_roi(p, colour_tol=0)


def _tilted_table(w=320, h=240):
    """``(intrinsics, u, v, depth_at)`` of a camera looking down at a table: ``depth_at(height)`` is the
    depth of each pixel's ray where it meets the plane ``height`` metres (an array or a number) above it."""
    intr = Intrinsics.primesense(w, h)
    n_true = np.array([0.0, -0.6, -0.8])
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ray = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    return intr, u, v, lambda height: (-0.6 + height) / (ray @ n_true)


def test_support_plane_roi_drops_a_board_but_not_a_flat_tool_blade():
    """A board under the tool becomes the support (the board is left out); a spatula's blade, a slab with
    about as much on it as its own area, is not mistaken for a board (it stays in the region)."""
    rng = np.random.default_rng(4)
    w, h = 320, 240
    intr, u, v, at = _tilted_table(w, h)

    def scene(layers):
        depth = at(0.0)
        for mask, height in layers:
            depth = np.where(mask, at(height), depth)
        depth = depth.astype(np.float32) + rng.normal(0, 0.0005, depth.shape).astype(np.float32)
        return g.backproject(depth, intr)

    board = (np.abs(u - w / 2) < w * 0.3) & (np.abs(v - h * 0.55) < h * 0.25)
    tool = (np.abs(u - w / 2) < w * 0.06) & (np.abs(v - h * 0.55) < h * 0.06)
    roi = g.support_plane_roi(scene([(board, 0.02), (tool, 0.05)]), dilate=0)
    assert roi[tool].mean() > 0.95 and roi[board & ~tool].mean() < 0.02
    blade = (np.abs(u - w * 0.45) < w * 0.1) & (np.abs(v - h * 0.55) < h * 0.08)
    handle = (np.abs(u - w * 0.45) < w * 0.08) & (np.abs(v - h * 0.55) < h * 0.025)  # rising from the blade
    roi = g.support_plane_roi(scene([(blade, 0.008), (handle, 0.03)]), dilate=0)
    assert roi[blade].mean() > 0.95 and roi[~blade].mean() < 0.01
    # without ``board_ratio`` and ``board_width`` (both 0) the rule takes the blade for a board and loses it
    bare = g.support_plane_roi(scene([(blade, 0.008), (handle, 0.03)]), dilate=0, board_ratio=0.0, board_width=0.0)
    assert bare[blade].mean() < 0.5
    # a flat handle with a small knob on it: far more handle than knob, but too narrow for a board
    flat = (np.abs(u - w * 0.45) < w * 0.25) & (np.abs(v - h * 0.55) < h * 0.04)
    knob = (np.abs(u - w * 0.65) < w * 0.03) & (np.abs(v - h * 0.55) < h * 0.03)
    roi = g.support_plane_roi(scene([(flat, 0.01), (knob, 0.04)]), dilate=0)
    assert roi[flat].mean() > 0.95
    assert g.support_plane_roi(scene([(flat, 0.01), (knob, 0.04)]), dilate=0, board_width=0.0)[flat & ~knob].mean() < 0.5


def test_support_plane_roi_hull_ignores_a_far_surface_crossing_the_plane(monkeypatch):
    """A surface behind the table (a wall, apart from it in the image) crosses the table's plane: its points
    near that line are inliers too, but they do not stretch the support's hull over the wall."""
    rng = np.random.default_rng(6)
    w, h = 320, 240
    intr, u, v, at = _tilted_table(w, h)
    height = np.where(v < 50, -0.06 + 0.12 * u / w, 0.0)                     # the wall rises across the frame
    tool = (np.abs(u - w / 2) < 20) & (np.abs(v - 170) < 15)
    height = np.where(tool, 0.03, height)
    depth = at(height).astype(np.float32) + rng.normal(0, 0.0005, u.shape).astype(np.float32)
    depth[(v >= 50) & (v < 80)] = np.nan                                      # the table's far edge: no depth
    p = g.backproject(depth, intr)
    wall_above = (v < 50) & (height > 0.01)
    roi = g.support_plane_roi(p, dilate=0)
    assert roi[tool].mean() > 0.95 and roi[wall_above].mean() < 0.01
    # with every inlier in the hull (the rule before), the wall's crossing drags part of the wall in
    monkeypatch.setattr(roi_module, "_support_components", lambda on, min_share=0.25: on)
    assert g.support_plane_roi(p, dilate=0)[wall_above].mean() > 0.05


def test_bad_input_raises():
    with pytest.raises(FrameError):
        g.backproject(np.zeros((4, 4, 2)), K)
    with pytest.raises(FrameError):
        g.clean_depth(-np.ones((4, 4), np.float32))
    with pytest.raises(ConfigError):
        g.backproject(np.ones((4, 4), np.float32), (570.3, 570.3, 1, 1))
    with pytest.raises(ConfigError):
        g.surface_normals(np.ones((4, 4, 3), np.float32), window=4)
    with pytest.raises(ConfigError):
        g.surface_normals(np.ones((4, 4, 3), np.float32), method="svd")
    with pytest.raises(ShmpError):
        g.raw_feature_maps(np.zeros((4, 4)))
    with pytest.raises(ConfigError):
        g.raw_feature_maps(Frame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), K), kinds=("hha",))
    p = g.backproject(np.ones((8, 8), np.float32), K)
    n = g.surface_normals(p, window=3)
    with pytest.raises(ConfigError):
        g.principal_curvatures(p, n, method="monge")
    with pytest.raises(ConfigError):
        g.principal_curvatures(p, n, window=5, step=3)
    with pytest.raises(FrameError):
        g.raw_feature_maps(Frame(np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), K), points=p)


def test_nearest_valid_kernel_matches_scipy_edt():
    rng = np.random.default_rng(13)
    for density in (0.01, 0.3, 0.95):
        valid = rng.random((37, 53)) < density
        valid[5:20, 10:40] = False  # a wide hole
        valid[0, 0] = True
        iv, iu = dk.nearest_valid_nb(valid)
        jv, ju = dk.nearest_valid_np(valid)
        assert np.all(valid[iv, iu])
        vv, uu = np.mgrid[:37, :53]
        # the same (exact Euclidean) distance; the pixel itself may differ on ties
        np.testing.assert_array_equal((iv - vv) ** 2 + (iu - uu) ** 2, (jv - vv) ** 2 + (ju - uu) ** 2)


def test_normals_box_kernel_matches_eigh():
    rng = np.random.default_rng(11)
    p = g.backproject(degrade(render_sphere((0.0, 0.0, 0.7), 0.1), rng, 0.001, 0.05), K)
    a = g.surface_normals(p, window=5, min_points=3, method="box")
    np.testing.assert_array_equal(a, nk.normals_from_moments_nb(*_box_moments(p, 5), p, 3.0))
    b = nk.normals_from_moments_np(*_box_moments(p, 5), p, 3)
    assert np.array_equal(np.isfinite(a[..., 0]), np.isfinite(b[..., 0]))
    ok = np.isfinite(a[..., 0])
    assert ok.sum() > 1000 and angle_deg(a[ok], b[ok]).max() < 0.05
    assert np.all(np.sum(a[ok] * p[ok], axis=1) < 0)


def test_region_of_interest_auto_uses_the_support_plane_only_where_it_serves():
    """``auto``: the support plane's region for an object on a table (the same mask as
    :func:`support_plane_roi`); the whole frame (None) for a table with nothing on it, for a frame
    that is all object (the region off the plane over 60 % of it) and for points on no plane;
    ``support-plane`` keeps the big region."""
    rng = np.random.default_rng(4)
    table, n_true = render_plane((0.0, -0.5, -1.0), -0.9)
    x0 = np.array([0.005, 0.0, 0.0])
    x0[2] = (-0.9 - n_true @ x0) / n_true[2]

    def on_table(r):
        sphere = render_sphere(x0 + r * n_true, r)
        return g.backproject(np.where(np.isfinite(sphere) & (sphere < table), sphere, table).astype(np.float32), K)

    p = on_table(0.015)
    roi, choice = g.region_of_interest(p, mode="auto")
    assert choice == "support-plane" and 0 < roi.mean() < 0.6
    np.testing.assert_array_equal(roi, g.support_plane_roi(p))
    assert g.region_of_interest(g.backproject(table.astype(np.float32), K)) == (None, "whole-frame")
    big = on_table(0.06)                      # a ball filling most of the frame, table around it
    assert g.support_plane_roi(big).mean() > 0.6
    assert g.region_of_interest(big, mode="auto") == (None, "whole-frame")
    roi, choice = g.region_of_interest(big, mode="support-plane")
    assert choice == "support-plane" and roi.mean() > 0.6
    noise = g.backproject(rng.uniform(0.5, 1.5, (H, W)).astype(np.float32), K)   # no plane at all
    assert g.region_of_interest(noise) == (None, "whole-frame")
    assert g.region_of_interest(np.full((H, W, 3), np.nan, np.float32)) == (None, "whole-frame")
    with pytest.raises(ConfigError, match="mode"):
        g.region_of_interest(p, mode="table")
    with pytest.raises(ConfigError, match="share"):
        g.region_of_interest(p, min_share=0.7)


@pytest.mark.parametrize("tool,view", [("knife_01", 0), ("mug_03", 37), ("ladle_02", 296), ("turner_03", 148),
                                       ("shears_01", 218)])
def test_region_of_interest_on_synthetic_whole_frames_keeps_the_tool_not_the_board(tool, view, whole_synthetic_frame):
    """On whole 640x480 synthetic frames (a tool on a board with markers, on a table, a wall behind) the
    ``auto`` region holds the whole tool and none of the board's side faces, of the table, rim, wall or
    floor, and almost none of the board's top (its markers) away from the tool."""
    import cv2

    from shmp.synthetic.render import SCENE_PARTS

    frame, part = whole_synthetic_frame(tool, view)
    intr = frame.intrinsics
    roi, choice = g.region_of_interest(g.backproject(g.clean_depth(frame.depth)[0], intr), frame.rgb)
    assert choice == "support-plane"
    assert roi[frame.labels > 0].mean() > 0.99
    near_tool = cv2.dilate((part >= len(SCENE_PARTS)).astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
    side = part == SCENE_PARTS.index("board_side")
    assert not side.any() or roi[side].mean() < 0.01
    assert roi[(part == SCENE_PARTS.index("board")) & ~near_tool].mean() < 0.03
    assert roi[(part >= 0) & (part < SCENE_PARTS.index("board_side"))].mean() < 0.01


def test_grow_to_labels_keeps_the_labelled_regions_touching_the_region_whole():
    """A handle in the region and a blade joined to it outside: the blade is kept; a separate blob (a marker)
    is not; with no label the region is unchanged; shapes must agree."""
    labels = np.zeros((40, 60), np.uint8)
    labels[10:14, 5:20] = 1            # handle
    labels[11:13, 20:50] = 2           # blade, 8-connected to the handle, different affordance
    labels[30:34, 50:55] = 2           # a marker, apart
    roi = np.zeros_like(labels, dtype=bool)
    roi[8:16, 3:22] = True
    out = g.grow_to_labels(roi, labels)
    assert out[roi].all() and out[11:13, 20:50].all()
    assert not out[30:34, 50:55].any()
    assert out.sum() == roi.sum() + int(((labels > 0) & ~roi)[:20].sum())
    np.testing.assert_array_equal(g.grow_to_labels(roi, np.zeros_like(labels)), roi)
    with pytest.raises(ConfigError):
        g.grow_to_labels(roi, labels[:-1])
