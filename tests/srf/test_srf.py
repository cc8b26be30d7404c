"""The structured random forest of thesis section 3.4 (:mod:`shmp.srf`)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from shmp.core.errors import ConfigError, DataError, FrameError, ModelFileError
from shmp.io import Frame, Intrinsics
from shmp.srf import SRFDetector
from shmp.srf import _kernels as K
from shmp.srf.features import feature_table, grid_means, label_cells, pool_cells
from shmp.srf.tree import grow_tree, structured_labels

SMALL = {"n_trees": 2, "max_depth": 6, "patch_size": 8, "shrink": 2, "grid": 2, "patches_per_frame": 120,
         "min_samples_leaf": 4, "stride": 2, "n_jobs": 1}


def _gini(y):
    if len(y) == 0:
        return 0.0
    p = np.bincount(y) / len(y)
    return 1.0 - float((p ** 2).sum())


def _brute_split(XT, idx, feats, y, min_leaf):
    """Every (feature, midpoint) pair, gain of eq. 3.2 by direct counting."""
    best = (-1, None, -1.0)
    h = _gini(y)
    for f in feats:
        v = XT[f, idx]
        u = np.unique(v)
        for a, b in itertools.pairwise(u):
            t = np.float32((np.float64(a) + np.float64(b)) / 2)
            t = b if t <= a else t
            left = v < t
            nl, nr = int(left.sum()), int((~left).sum())
            if nl < min_leaf or nr < min_leaf:
                continue
            g = h - (nl * _gini(y[left]) + nr * _gini(y[~left])) / len(y)
            if g > best[2] + 1e-12:
                best = (int(f), t, g)
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_split_search_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n, d = 60, 7
    XT = rng.normal(size=(d, n)).astype(np.float32)
    XT[3] = np.round(XT[3])  # ties
    idx = np.sort(rng.choice(n, 45, replace=False)).astype(np.int64)
    y = rng.integers(0, 4, size=len(idx)).astype(np.int64)
    y[XT[5, idx] > 0.3] = 1  # something to find
    feats = np.array([0, 3, 5, 6], dtype=np.int64)
    f, t, g = K.best_split_nb(XT, idx, feats, y, 4, 3)
    bf, bt, bg = _brute_split(XT, idx, feats, y, 3)
    assert f == bf and np.float32(t) == bt and g == pytest.approx(bg, abs=1e-12)
    assert K.best_split_np(XT, idx, feats, y, 4, 3) == pytest.approx((f, t, g))


def test_split_search_respects_min_leaf():
    XT = np.arange(10, dtype=np.float32)[None]
    y = np.array([1] + [0] * 9, dtype=np.int64)
    idx = np.arange(10, dtype=np.int64)
    f, t, g = K.best_split_nb(XT, idx, np.array([0]), y, 2, 1)
    assert t == pytest.approx(0.5) and g > 0
    f, t, g = K.best_split_nb(XT, idx, np.array([0]), y, 2, 5)
    assert t == pytest.approx(4.5)
    f, t, g = K.best_split_nb(XT, idx, np.array([0]), y, 2, 6)
    assert f == -1


def test_kmeans_matches_sklearn():
    from sklearn.cluster import KMeans

    rng = np.random.default_rng(0)
    centres = rng.normal(scale=4, size=(5, 6))
    Z = (centres[rng.integers(0, 5, 300)] + rng.normal(size=(300, 6))).astype(np.float32)
    init = K.kmeanspp_init_nb(Z, 5, rng.random(5))
    assert init.shape == (5, 6)
    cent, lab = K.kmeans_nb(Z, init, 100)
    ref = KMeans(5, init=init, n_init=1, max_iter=100, tol=0.0, algorithm="lloyd").fit(Z.astype(np.float64))
    np.testing.assert_array_equal(lab, ref.labels_)
    np.testing.assert_allclose(cent, ref.cluster_centers_, rtol=1e-6, atol=1e-6)
    c2, l2 = K.kmeans_np(Z, init, 100)
    np.testing.assert_array_equal(l2, lab)
    np.testing.assert_allclose(c2, cent, atol=1e-9)
    idx = np.arange(0, 300, 3, dtype=np.int64)
    np.testing.assert_array_equal(K.assign_nb(Z, idx, cent), K.assign_np(Z, idx, cent))


def test_kmeanspp_twin_and_identical_patches():
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(50, 4)).astype(np.float32)
    u = rng.random(6)
    np.testing.assert_allclose(K.kmeanspp_init_nb(Z, 6, u), K.kmeanspp_init_np(Z, 6, u))
    same = np.ones((20, 4), dtype=np.float32)
    assert len(K.kmeanspp_init_nb(same, 6, u)) == 1
    lab, k = structured_labels(same, np.arange(20), np.random.default_rng(0))
    assert k == 1 and np.all(lab == 0)


def test_pi_labels_are_kmeans_clusters_by_size():
    rng = np.random.default_rng(1)
    # label patches of three kinds: empty, left half, right half (sizes 30, 20, 10)
    Z = np.zeros((60, 16), dtype=np.float32)
    Z[30:50, :8] = 1
    Z[50:, 8:] = 1
    lab, k = structured_labels(Z, np.arange(60), rng, n_labels=3)
    assert k == 3
    np.testing.assert_array_equal(lab, [0] * 30 + [1] * 20 + [2] * 10)


def test_patch_features_twin():
    rng = np.random.default_rng(0)
    pooled = rng.normal(size=(3, 14, 15)).astype(np.float32)
    grid = grid_means(pooled, 2)
    ftab = feature_table(3, 8, 4)
    ys = np.array([0, 3, 6], dtype=np.int64)
    xs = np.array([1, 0, 7], dtype=np.int64)
    out = np.zeros((len(ftab), 3), dtype=np.float32)
    K.patch_features_nb(pooled, grid, ftab, ys, xs, out, 0)
    np.testing.assert_array_equal(out, K.patch_features_np(pooled, grid, ftab, ys, xs))
    assert len(ftab) == 3 * (64 + 120)
    # a pairwise difference is the difference of two 2x2 cell means
    row = np.flatnonzero((ftab[:, 0] == 1) & (ftab[:, 1] == 2))[5]
    _, c, y1, x1, y2, x2 = ftab[row]
    i, j = 3, 0
    want = pooled[c, i + y1:i + y1 + 2, j + x1:j + x1 + 2].mean() - pooled[c, i + y2:i + y2 + 2, j + x2:j + x2 + 2].mean()
    assert out[row, 1] == pytest.approx(want, abs=1e-5)


def test_cells_are_block_means():
    a = np.arange(5 * 6 * 2, dtype=np.float32).reshape(5, 6, 2)
    p = pool_cells(a, 2, 4)
    assert p.shape == (2, 3 + 4, 3 + 4)
    assert p[1, 2, 2 + 1] == pytest.approx(a[0:2, 2:4, 1].mean())
    lab = np.zeros((4, 4), dtype=np.uint8)
    lab[0, 0] = 3
    c = label_cells(lab, 2, 4)
    assert c[3, 2, 2] == 1 and c[0, 2, 2] == 3 and c.sum(0).max() == 4


def _planted_frames(n_frames=4, size=(48, 64), seed=0):
    """Frames whose label is a disc wherever the depth has a bump: depth alone predicts the label patch."""
    rng = np.random.default_rng(seed)
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w]
    frames = []
    for i in range(n_frames):
        depth = np.full(size, 1.0, dtype=np.float32)
        labels = np.zeros(size, dtype=np.uint8)
        for _ in range(3):
            cy, cx = rng.integers(8, h - 8), rng.integers(8, w - 8)
            r2 = (yy - cy) ** 2 + (xx - cx) ** 2
            depth -= (0.03 * np.exp(-r2 / 18.0)).astype(np.float32)
            labels[r2 <= 9] = 5  # pound
        rgb = np.zeros(size + (3,), dtype=np.uint8)
        frames.append(Frame(rgb, depth, Intrinsics.primesense(w, h), labels=labels))
    return frames


@pytest.fixture(scope="module")
def planted():
    train = _planted_frames(4, seed=0)
    test = _planted_frames(1, seed=9)[0]
    model = SRFDetector(features="depth", random_state=0, **SMALL).fit(train)
    return model, train, test


def test_planted_pattern_is_learned(planted):
    model, _, test = planted
    P = model.predict_proba(test)
    on = test.labels == 5
    assert P[on, 5].mean() > 0.5 > P[~on, 5].mean() + 0.3
    pred = model.predict(test)
    iou = np.logical_and(pred == 5, on).sum() / np.logical_or(pred == 5, on).sum()
    assert iou > 0.4


def test_predict_proba_contract(planted):
    model, _, test = planted
    P = model.predict_proba(test)
    assert P.shape == test.shape + (8,) and P.dtype == np.float32
    assert np.all(P >= 0)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-5)
    lab = model.predict(test)
    assert lab.dtype == np.uint8 and lab.shape == test.shape
    np.testing.assert_array_equal(lab, P.argmax(2))
    pred = model.predict_frame(test)
    np.testing.assert_array_equal(pred.proba, P)
    assert pred.points.shape == test.shape + (3,)


def test_dense_inference_twin(planted):
    from shmp.srf.features import frame_cells

    model, _, test = planted
    pooled, grid, (hc, wc) = frame_cells(test, model.kinds_, model.patch_size, model.shrink, model.grid)
    feature, threshold, child, leaves, roots, active = model._flat()
    assert 0 < active.mean() < 1  # some leaf channels are all zero and skipped
    ys = np.arange(0, hc, 3, dtype=np.int64)
    xs = np.arange(0, wc, 5, dtype=np.int64)
    args = (pooled, grid, model.feature_table_, feature, threshold, child, roots, leaves, model.tree_channels_, ys, xs, 8)
    for skip in (-1, 0):
        a = K.predict_dense_nb(*args, 3, active, skip)
        np.testing.assert_allclose(a, K.predict_dense_np(*args, 1, active, skip), atol=1e-5)
        np.testing.assert_array_equal(a, K.predict_dense_nb(*args, 3, active, skip))
        np.testing.assert_allclose(a, K.predict_dense_nb(*args, 1, active, skip), atol=1e-5)


def test_per_affordance_mode(planted):
    _, train, test = planted
    m = SRFDetector(features="depth", mode="per_affordance", random_state=0, **SMALL).fit(train)
    assert len(m.trees_) == 7 * SMALL["n_trees"]
    P = m.predict_proba(test)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-5)
    on = test.labels == 5
    assert P[on, 5].mean() > P[~on, 5].mean() + 0.3


def test_same_seed_same_trees(planted):
    model, train, _ = planted
    again = SRFDetector(features="depth", random_state=0, **{**SMALL, "n_jobs": 2}).fit(train)
    for a, b in zip(model.trees_, again.trees_):
        for name in ("feature", "threshold", "child", "leaves"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    other = SRFDetector(features="depth", random_state=1, **SMALL).fit(train)
    assert any(len(a.feature) != len(b.feature) or not np.array_equal(a.feature, b.feature)
               for a, b in zip(model.trees_, other.trees_))


def test_grow_tree_depth_and_leaves():
    rng = np.random.default_rng(0)
    XT = rng.normal(size=(5, 200)).astype(np.float32)
    Y = np.zeros((200, 1, 2, 2), dtype=np.uint8)
    Y[XT[2] > 0] = 4
    Z = Y.reshape(200, -1).astype(np.float32)
    t = grow_tree(XT, Y, Z, np.arange(200), np.random.default_rng(0), max_depth=3, min_samples_leaf=2,
                  max_features=5, cell_pixels=4)
    assert t.depth <= 3
    leaves = t.leaves[:, 0, 0, 0]
    assert set(np.round(leaves, 6)) <= {0.0, 1.0}  # the one informative feature separates them exactly
    assert t.depth == 1


def test_model_file_round_trip_and_flipped_byte(planted, tmp_path):
    from shmp.model import SHMP, load_estimator

    model, _, test = planted
    path = tmp_path / "srf.npz"
    digest = model.save(path)
    assert len(digest) == 64
    with pytest.raises(ModelFileError, match="not an SHMP model") as e:  # SHMP reads SHMP files only
        SHMP.load(path)
    assert e.value.path == str(path)
    for loaded in (SRFDetector.load(path), load_estimator(path)):  # shmp.srf registered its reader
        assert isinstance(loaded, SRFDetector)
        np.testing.assert_array_equal(loaded.predict_proba(test), model.predict_proba(test))
        assert loaded.get_params() == model.get_params()
    path2 = tmp_path / "again.npz"
    assert SRFDetector.load(path).save(path2) == digest
    assert path2.read_bytes() == path.read_bytes()
    data = bytearray(path.read_bytes())
    for pos in (len(data) // 2, len(data) - 40):
        bad = bytearray(data)
        bad[pos] ^= 0x01
        (tmp_path / "bad.npz").write_bytes(bytes(bad))
        with pytest.raises(ModelFileError):
            load_estimator(tmp_path / "bad.npz")


def test_model_file_refuses_bad_trees(planted, tmp_path):
    from shmp.io.modelfile import load_model, save_model

    model, _, _ = planted
    path = tmp_path / "srf.npz"
    model.save(path)
    arrays, meta = load_model(path)
    arrays["srf/child"] = arrays["srf/child"].copy()
    arrays["srf/child"][0] = 0  # the root points at itself: a walk that never ends
    save_model(tmp_path / "loop.npz", arrays, meta)
    with pytest.raises(ModelFileError, match="outside the tree"):
        SRFDetector.load(tmp_path / "loop.npz")


def test_bad_input_errors(planted):
    model, train, test = planted
    with pytest.raises(ConfigError, match="patch_size"):
        SRFDetector(patch_size=10).fit(train)
    with pytest.raises(ConfigError, match="stride"):
        SRFDetector(**{**SMALL, "stride": 3}).fit(train)
    with pytest.raises(ConfigError, match="mode"):
        SRFDetector(mode="both").fit(train)
    with pytest.raises(ConfigError, match="features"):
        SRFDetector(features="rgb").fit(train)
    with pytest.raises(DataError, match="no training frames"):
        SRFDetector(**SMALL).fit([])
    unlabelled = Frame(test.rgb, test.depth, test.intrinsics)
    with pytest.raises(DataError, match="no ground-truth labels"):
        SRFDetector(**SMALL).fit([unlabelled])
    background = Frame(test.rgb, test.depth, test.intrinsics, labels=np.zeros_like(test.labels))
    with pytest.raises(DataError, match="background"):
        SRFDetector(**SMALL).fit([background])
    with pytest.raises(ConfigError, match="frame_weight"):
        SRFDetector(**SMALL).fit(train, frame_weight=[1.0])
    with pytest.raises(FrameError, match="Frame"):
        model.predict_proba(np.zeros((4, 4)))
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        SRFDetector().predict_proba(test)


@pytest.mark.slow
def test_train_cli_srf_and_evaluate(tiny_dataset, tmp_path):
    from shmp.cli import main
    from shmp.experiments.evaluate import evaluate_model

    out = tmp_path / "srf.npz"
    rc = main(["train", "--method", "srf", "--data", str(tiny_dataset), "--split", "category_split", "--out",
               str(out), "--trees", "1", "--max-depth", "4", "--max-frames-per-tool", "1", "--quiet"])
    assert rc == 0
    model = SRFDetector.load(out)
    assert len(model.trees_) == 1 and model.data_manifest_["split"] == "category_split"
    ev, _, bad = evaluate_model(out, tiny_dataset, "category_split", max_frames=2, progress=False)
    assert not bad and ev.to_dict()["n_frames"] == 2
    rc = main(["train", "--method", "srf", "--data", str(tiny_dataset), "--split", "category_split", "--out",
               str(tmp_path / "x.npz"), "--features", "rgb", "--quiet"])
    assert rc == 2 and not (tmp_path / "x.npz").exists()
