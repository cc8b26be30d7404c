"""Tests of RGB-D SLIC (eq. 2.1) and the region adjacency graph (eq. 2.4 terms)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shmp import geometry as g
from shmp import superpixels as sp
from shmp.core.errors import ConfigError, FrameError
from shmp.geometry.color import rgb_to_lab
from shmp.io.frame import Intrinsics
from shmp.io.umd import read_frame
from shmp.superpixels import _kernels as sk
from shmp.superpixels import slic
from shmp.synthetic import analytic

W, H = 96, 72
K = Intrinsics.primesense(W, H)


def crease_scene(colour=(120, 120, 120), noise_rgb=0.0, seed=0):
    """A roof: two planes of one colour meeting at a vertical crease at column 41.

    ``Z = z0 + t |X - X0|`` with the planes tilted 35 degrees either way:
    position is continuous across the crease and only the normal changes.
    Column 41 is off the seed grid's cell boundaries.
    """
    rng = np.random.default_rng(seed)
    u, _ = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    x = (u - K.cx) / K.fx
    t = np.tan(np.radians(35))
    z0 = 0.8
    xc = (41 - K.cx) / K.fx
    X0 = xc * z0
    depth = np.where(x >= xc, (z0 - t * X0) / (1 - t * x), (z0 + t * X0) / (1 + t * x)).astype(np.float32)
    rgb = np.empty((H, W, 3), np.float64)
    rgb[...] = colour
    if noise_rgb:
        rgb += rng.normal(0, noise_rgb, rgb.shape)
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    points = g.backproject(depth, K)
    normals = g.surface_normals(points, window=5)
    return rgb, points, normals, u < 41


def real_frame(real_sample_dir, tool="mug_03"):
    path = min((real_sample_dir / "tools" / tool).glob("*_rgb.jpg"))
    fr = read_frame(path)
    filled, _ = g.clean_depth(fr.depth)
    points = g.backproject(filled, fr.intrinsics)
    return fr, points, g.surface_normals(points)


def test_acos_approx_twin():
    """The arccos that assign_nb inlines (through its twin, which assign_np uses)."""
    x = np.linspace(-1, 1, 20001, dtype=np.float32)
    assert np.max(np.abs(sk.acos_approx_np(x) - np.arccos(x.astype(np.float64)))) < 1e-4


@pytest.mark.slow
def test_assign_kernel_matches_twin(real_sample_dir):
    fr, p, n = real_frame(real_sample_dir)
    p = p.copy()
    p[10:30, 10:50] = np.nan  # pixels without depth use the image-plane rule
    n[40:60, 60:90] = np.nan  # and pixels without a normal drop the normal term
    feat = sp.slic_features(fr.rgb, p, n, 1.0, 0.05)
    ref = sk.features_np(rgb_to_lab(fr.rgb), p, n, np.float32(1.0), np.float32(20.0))
    # the fused kernel's CIELAB is shmp.geometry.color's, to the bit
    np.testing.assert_array_equal(feat, ref)
    np.testing.assert_array_equal(sp.slic_features(fr.rgb, p, n, 1.0, 0.05, lab=rgb_to_lab(fr.rgb)), ref)
    vs, us, S, labels = slic._grid_centres(feat, 60, 0.125)
    mpp = (np.float32(1 / 570.3), np.float32(1 / 570.3), np.float32(18.0))
    cen = slic._centres_from_pixels(feat, vs, us, mpp)
    inv_g2 = np.float32(64.0)
    acc = np.zeros((2, len(cen), sk.N_ACC))
    sk.accumulate_nb(feat, labels, acc)
    np.testing.assert_allclose(acc.sum(0), sk.accumulate_np(feat, labels, len(cen)), rtol=1e-9, atol=1e-6)
    sums = np.zeros((len(cen), sk.N_ACC))
    for it in range(4):  # a few iterations so that centres have moved off the grid
        lab_np = sk.assign_np(feat, cen, np.float32(S), inv_g2, labels)
        acc[...] = 0.0
        sk.assign_nb(feat, cen, np.float32(S), inv_g2, labels, acc, it == 0)
        # fastmath rounding may flip exact near-ties only
        assert np.mean(labels == lab_np) > 0.999
        # acc holds the sums (first iteration), then their change: the pixels that moved, old centre to new
        sums += acc.sum(0)
        np.testing.assert_allclose(sums, sk.accumulate_np(feat, labels, len(cen)), rtol=1e-9, atol=1e-6)
        cen = slic._centres_from_sums(sums, cen, mpp)


def test_smoothing_and_seed_kernels_match_twins(real_sample_dir):
    fr, p, n = real_frame(real_sample_dir, "trowel_01")
    feat = sp.slic_features(fr.rgb, p, n, 1.0, 0.05)
    for sigma in (0.7, 2.0, 3.5):
        w = sk.gaussian_weights(sigma)
        assert len(w) == 2 * int(3 * sigma + 0.5) + 1 and abs(w.sum() - 1) < 1e-6
        got = feat.copy()
        sk.smooth_colour_nb(got, w)
        np.testing.assert_allclose(got, sk.smooth_colour_np(feat, w), rtol=0, atol=2e-4)
        np.testing.assert_array_equal(got[3:], feat[3:])  # geometry planes untouched
    # against scipy's own Gaussian (same radius rule when truncate = 3)
    ref = ndimage.gaussian_filter(feat[0].astype(np.float64), 2.0, mode="nearest", truncate=3.0)
    got = feat.copy()
    sk.smooth_colour_nb(got, sk.gaussian_weights(2.0))
    np.testing.assert_allclose(got[0], ref, atol=2e-4)
    h, w_ = feat.shape[1:]
    V, U = np.meshgrid(np.arange(0, h, 7), np.arange(0, w_, 9), indexing="ij")
    for inv_gamma in (8.0, 1e-3):
        a = sk.move_seeds_nb(feat, V.ravel(), U.ravel(), inv_gamma)
        b = sk.move_seeds_np(feat, V.ravel(), U.ravel(), inv_gamma)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_connectivity_kernel_matches_twin():
    rng = np.random.default_rng(0)
    for _ in range(40):  # small random maps: many runs, U shapes joined from below, merges
        h, w = rng.integers(1, 25, 2)
        small = rng.integers(0, rng.integers(1, 5), (h, w)).astype(np.int32)
        for m in (1, 3, 8):
            np.testing.assert_array_equal(sk.enforce_connectivity_nb(small, m), sk.enforce_connectivity_np(small, m))
    lab = ndimage.zoom(rng.integers(0, 6, (8, 10)), 4, order=0).astype(np.int32)
    lab[rng.random(lab.shape) < 0.05] = 7  # specks
    a = sk.enforce_connectivity_nb(lab, 6)
    b = sk.enforce_connectivity_np(lab, 6)
    np.testing.assert_array_equal(a, b)
    # every output segment is one 4-connected component
    for k in range(a.max() + 1):
        assert ndimage.label(a == k)[1] == 1
    assert np.array_equal(np.unique(a), np.arange(a.max() + 1))


def test_segments_contiguous_count_and_deterministic(real_sample_dir):
    fr, p, n = real_frame(real_sample_dir, "trowel_01")
    labels = sp.rgbd_slic(fr.rgb, p, n, n_segments=150)
    assert labels.dtype == np.int32 and labels.shape == fr.shape
    k = labels.max() + 1
    assert np.array_equal(np.unique(labels), np.arange(k))
    assert 0.5 * 150 <= k <= 1.5 * 150
    for i in range(k):
        assert ndimage.label(labels == i)[1] == 1
    # fragments below min_size_factor * N / K are merged (segment 0, the first
    # one visited, is never merged); the seed grid has at most 1.2 x 150 cells
    sizes = np.bincount(labels.ravel())
    assert sizes[1:].min() >= int(0.25 * labels.size / (1.2 * 150))
    np.testing.assert_array_equal(labels, sp.rgbd_slic(fr.rgb, p, n, n_segments=150))
    np.testing.assert_array_equal(labels, sp.rgbd_slic(fr.rgb, p, n, n_segments=150, n_threads=1))
    # a precomputed CIELAB (the model's path) gives the same segments as the fused conversion
    np.testing.assert_array_equal(labels, sp.rgbd_slic(fr.rgb, p, n, n_segments=150, lab=rgb_to_lab(fr.rgb)))
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ConfigError, match="n_threads"):
            sp.rgbd_slic(fr.rgb, p, n, n_segments=150, n_threads=bad)


def test_crease_splits_on_normals():
    """Same colour, continuous position: only the normals can find the crease."""
    rgb, p, n, left = crease_scene()
    labels = sp.rgbd_slic(rgb, p, n, n_segments=24)
    # purity: each segment lies (almost) on one side of the crease
    pure = [max(np.mean(left[labels == k]), 1 - np.mean(left[labels == k])) for k in range(labels.max() + 1)]
    sizes = np.bincount(labels.ravel())
    assert np.average(pure, weights=sizes) > 0.97
    # without the normal term (gamma huge) the grid ignores the crease
    no_n = sp.rgbd_slic(rgb, p, n, n_segments=24, gamma=1e6)
    pure_no = [max(np.mean(left[no_n == k]), 1 - np.mean(left[no_n == k])) for k in range(no_n.max() + 1)]
    assert np.average(pure, weights=sizes) > np.average(pure_no, weights=np.bincount(no_n.ravel())) + 0.05


def step_scene(noise_rgb=0.0, seed=0):
    """Two fronto-parallel planes of one colour, 0.8 m and 0.9 m, with a depth step at column 41."""
    rng = np.random.default_rng(seed)
    u = np.broadcast_to(np.arange(W), (H, W))
    depth = np.where(u < 41, 0.8, 0.9).astype(np.float32)
    rgb = np.clip(120 + rng.normal(0, noise_rgb, (H, W, 3)), 0, 255).astype(np.uint8)
    points = g.backproject(depth, K)
    return rgb, points, g.surface_normals(points, window=5), u < 41


def plane_and_sphere(noise_rgb, seed=0, h=480, w=640):
    """:func:`shmp.synthetic.analytic.plane_and_sphere` as (rgb, points, normals, sphere, intrinsics)."""
    fr = analytic.plane_and_sphere(noise_rgb, seed, h, w)
    points = g.backproject(fr.depth, fr.intrinsics)
    return fr.rgb, points, g.surface_normals(points), fr.labels.astype(bool), fr.intrinsics


def _purity(labels, mask):
    """Pixel-weighted share of each segment on its majority side of ``mask``."""
    sizes = np.bincount(labels.ravel())
    inside = np.bincount(labels.ravel(), mask.ravel().astype(np.float64)) / np.maximum(sizes, 1)
    return float(np.average(np.maximum(inside, 1 - inside), weights=sizes))


def test_segment_count_under_colour_noise():
    """Kinect-like colour noise must not collapse the segmentation (default sigma)."""
    for noise in (2, 4, 8):
        rgb, p, n, sphere, k = plane_and_sphere(noise)
        labels = sp.rgbd_slic(rgb, p, n, n_segments=300, intrinsics=k)
        assert 0.7 * 300 <= labels.max() + 1 <= 1.3 * 300, noise
        assert _purity(labels, sphere) > 0.99, noise  # segments still stop at the sphere's outline
    # the unsmoothed colour (sigma=0, the behaviour before) fragments and merges into a few segments
    labels = sp.rgbd_slic(rgb, p, n, n_segments=300, intrinsics=k, sigma=0)
    assert labels.max() + 1 < 0.5 * 300


@pytest.mark.parametrize("scene", [crease_scene, step_scene])
def test_noisy_colour_still_splits_at_depth_and_normal_edges(scene):
    """A crease (normals only) and a step (depth only) under colour noise of sigma 8 (uint8)."""
    rgb, p, n, left = scene(noise_rgb=8.0)
    labels = sp.rgbd_slic(rgb, p, n, n_segments=24)
    assert 0.7 * 24 <= labels.max() + 1 <= 1.3 * 24
    assert _purity(labels, left) > 0.97
    raw = sp.rgbd_slic(rgb, p, n, n_segments=24, sigma=0)  # unsmoothed: a handful of noisy segments
    assert raw.max() + 1 < 0.5 * 24


def test_missing_depth_still_segmented(real_sample_dir):
    fr, p, n = real_frame(real_sample_dir)
    p = p.copy()
    p[:, : fr.shape[1] // 3] = np.nan  # a third of the frame without depth
    labels = sp.rgbd_slic(fr.rgb, p, n, n_segments=80)
    assert labels.min() == 0
    sizes = np.bincount(labels[:, : fr.shape[1] // 3].ravel())
    assert np.count_nonzero(sizes) >= 10  # the depth-less third has its own segments


def test_region_adjacency_matches_loops():
    rng = np.random.default_rng(1)
    lab = ndimage.zoom(rng.integers(0, 5, (4, 5)), (3, 3), order=0)
    lab = sk.enforce_connectivity_np(lab.astype(np.int32), 1)
    h, w = lab.shape
    pts = rng.normal(size=(h, w, 3)).astype(np.float32)
    pts[0, 0] = np.nan
    labc = rng.normal(size=(h, w, 3)).astype(np.float32)
    nrm = rng.normal(size=(h, w, 3))
    nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
    rg = sp.region_adjacency(lab, points=pts, lab=labc, normals=nrm)
    n = lab.max() + 1
    ref = {}
    for v in range(h):
        for u in range(w):
            for vv, uu in ((v, u + 1), (v + 1, u)):
                if vv < h and uu < w and lab[v, u] != lab[vv, uu]:
                    key = (min(lab[v, u], lab[vv, uu]), max(lab[v, u], lab[vv, uu]))
                    ref[key] = ref.get(key, 0) + 1
    keys = sorted(ref)
    np.testing.assert_array_equal(rg.edges, np.array(keys, dtype=np.int32).reshape(-1, 2))
    np.testing.assert_array_equal(rg.boundary_length, [ref[k] for k in keys])
    assert rg.edges.dtype == np.int32 and np.all(rg.edges[:, 0] < rg.edges[:, 1])
    for k in range(n):
        m = lab == k
        assert rg.n_pixels[k] == m.sum()
        ok = m & np.isfinite(pts[..., 0])
        np.testing.assert_allclose(rg.centroid[k], pts[ok].mean(0), rtol=1e-5)
        np.testing.assert_allclose(rg.mean_lab[k], labc[m].mean(0), rtol=1e-5, atol=1e-6)
        mn = nrm[m].mean(0)
        np.testing.assert_allclose(rg.mean_normal[k], mn / np.linalg.norm(mn), rtol=1e-6)
    with pytest.raises(AttributeError):
        rg.edges = None  # frozen


def test_bad_input_raises():
    rgb, p, n, _ = crease_scene()
    with pytest.raises(FrameError):
        sp.rgbd_slic(rgb, p[:10], n)
    with pytest.raises(ConfigError):
        sp.rgbd_slic(rgb, p, n, n_segments=0)
    with pytest.raises(ConfigError):
        sp.rgbd_slic(rgb, p, n, beta=-1)
    for bad in (-1.0, np.nan, np.inf):
        with pytest.raises(ConfigError, match="sigma"):
            sp.rgbd_slic(rgb, p, n, sigma=bad)
    with pytest.raises(FrameError):
        sp.region_adjacency(np.zeros((3, 3), np.float32))


def test_segment_sums_kernel_matches_bincount():
    rng = np.random.default_rng(3)
    lab = rng.integers(0, 17, 500)
    vals = rng.normal(size=(500, 3)).astype(np.float32)
    vals[rng.random(500) < 0.1, rng.integers(0, 3)] = np.nan  # rows with a NaN are left out
    for v in (vals, vals.astype(np.float64)):
        c1, s1 = sk.segment_sums_nb(lab, v, 20)
        c2, s2 = sk.segment_sums_np(lab, v, 20)
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_allclose(s1, s2, rtol=1e-12, atol=1e-12)


def test_segment_count_keeps_the_reference_superpixel_size():
    assert sp.segments_for_shape((480, 640)) == 300
    assert sp.segments_for_shape((240, 320)) == 75           # a quarter of the area, a quarter of the segments
    assert sp.segments_for_shape((120, 120, 3), 300) == 14   # round(300 * 14400 / 307200)
    assert sp.segments_for_shape((5, 5)) == 1                # never zero
    assert sp.segments_for_shape((120, 160), 60, reference_shape=(120, 160)) == 60
    assert sp.segments_for_shape((120, 120), 300, reference_shape=None) == 300
    with pytest.raises(ConfigError, match="n_segments"):
        sp.segments_for_shape((480, 640), 0)
    with pytest.raises(ConfigError, match="reference_shape"):
        sp.segments_for_shape((480, 640), 300, reference_shape=(480,))


def test_centre_update_kernel_matches_twin():
    rng = np.random.default_rng(5)
    k = 40
    sums = rng.normal(size=(k, sk.N_ACC)) * 50
    sums[:, 0] = rng.integers(0, 30, k)       # some centres without pixels
    sums[:, 4] = np.minimum(sums[:, 0], rng.integers(0, 30, k))
    sums[:, 8] = np.minimum(sums[:, 4], rng.integers(0, 30, k))
    sums[3, 9:12] = 0.0                       # a zero normal sum
    cen = rng.normal(size=(k, sk.N_CEN)).astype(np.float32)
    mpp = np.array([1 / 570.3, 1 / 570.3, 18.0], np.float32)
    got = sk.update_centres_nb(sums, cen, mpp)
    np.testing.assert_array_equal(got, sk.update_centres_np(sums, cen, mpp))
    live = sums[:, 0] > 0
    np.testing.assert_allclose(got[live, 0:3], sums[live, 1:4] / sums[live, 0:1], rtol=1e-6)
    np.testing.assert_array_equal(got[~live, :13], cen[~live, :13])  # no pixels: unchanged
