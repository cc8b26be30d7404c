"""Superpixel SVM: targets, agreement with scikit-learn, calibration, state export."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning
from sklearn.preprocessing import StandardScaler
from sklearn.svm import LinearSVC

from shmp.classify import P_MIN, SuperpixelClassifier, segment_targets, unaries_from_proba
from shmp.core.errors import ConfigError


def test_segment_targets_matches_loop():
    rng = np.random.default_rng(0)
    seg = rng.integers(0, 7, size=(20, 30))
    lab = rng.integers(0, 8, size=(20, 30)).astype(np.uint8)
    lab[seg == 2] = 5  # a pure segment
    y, purity, npx = segment_targets(lab, seg, n_segments=8)
    for s in range(8):
        vals = lab[seg == s]
        assert npx[s] == vals.size
        if vals.size == 0:
            assert purity[s] == 0
            continue
        counts = np.bincount(vals, minlength=8)
        assert y[s] == np.argmax(counts)  # first maximum = smallest id on ties
        assert purity[s] == pytest.approx(counts.max() / vals.size)
    assert y[2] == 5 and purity[2] == 1.0


def _blobs(rng, n_per, centers, scale=1.0):
    X = np.concatenate([rng.normal(c, scale, size=(n_per, len(c))) for c in centers])
    y = np.repeat(np.arange(len(centers)), n_per)
    return X, y


def test_final_svm_is_sklearn_linearsvc_on_standardised_features():
    rng = np.random.default_rng(1)
    X, y = _blobs(rng, 40, [[0, 0, 0], [3, 0, 1], [0, 3, -1], [3, 3, 0]])
    y = np.array([0, 1, 4, 6])[y]  # labels with gaps
    clf = SuperpixelClassifier(C=0.5, class_weight="balanced", random_state=0).fit(X, y)
    Xs = StandardScaler().fit_transform(X)
    # the exact optimum (primal Newton, tight tolerance); ours runs dual coordinate descent to tol 1e-3
    ref = LinearSVC(C=0.5, class_weight="balanced", dual=False, max_iter=10000, tol=1e-10).fit(Xs, y)
    d, r = clf.decision_function(X), ref.decision_function(Xs)
    assert np.abs(d - r).max() < 0.05 * np.abs(r).max()
    assert (np.argmax(d, 1) == np.argmax(r, 1)).mean() > 0.98
    assert np.array_equal(clf.classes_, [0, 1, 4, 6])


def test_proba_columns_unseen_classes_and_unaries():
    rng = np.random.default_rng(2)
    X, y = _blobs(rng, 30, [[0, 0], [4, 0], [0, 4]])
    y = np.array([0, 3, 7])[y]
    clf = SuperpixelClassifier(random_state=0).fit(X, y)
    P = clf.predict_proba(X)
    assert P.shape == (len(X), 8)
    assert np.allclose(P.sum(1), 1.0)
    assert np.all(P[:, [1, 2, 4, 5, 6]] == 0)
    assert np.array_equal(np.argmax(P, 1), clf.classes_[np.argmax(clf.decision_function(X), 1)])
    U = clf.unaries(X)
    assert np.allclose(U, -np.log(np.maximum(P, P_MIN)))
    assert np.all(U[:, 1] == pytest.approx(-np.log(1e-6)))
    assert (clf.predict(X) == y).mean() > 0.95


def test_binary_problem_matches_sklearn_and_sigmoid():
    rng = np.random.default_rng(3)
    X, y = _blobs(rng, 50, [[0.0], [2.0]])
    y = np.where(y == 1, 2, 0)
    clf = SuperpixelClassifier(C=1.0, random_state=0).fit(X, y)
    Xs = StandardScaler().fit_transform(X)
    ref = LinearSVC(C=1.0, class_weight="balanced", dual=False, max_iter=10000, tol=1e-10).fit(Xs, y)
    dd = clf.decision_function(X)
    d = dd[:, 1] - dd[:, 0]  # the binary SVM's decision value, split as -d/2, +d/2
    assert np.allclose(d, ref.decision_function(Xs), atol=0.05 * np.abs(ref.decision_function(Xs)).max())
    P = clf.predict_proba(X)
    assert np.allclose(P[:, 2], 1 / (1 + np.exp(-d / clf.temperature_)), atol=1e-9)
    assert (clf.predict(X) == ref.predict(Xs)).mean() > 0.98


def test_temperature_calibration_recovers_true_posterior():
    # two 1-D Gaussians of unit variance at -1 and +1: P(y=1|x) = sigmoid(2x)
    rng = np.random.default_rng(4)
    n = 3000
    y = rng.integers(0, 2, n)
    x = rng.normal(np.where(y == 1, 1.0, -1.0), 1.0)[:, None]
    groups = np.arange(n) % 10
    clf = SuperpixelClassifier(C=1.0, class_weight=None, random_state=0).fit(x, y, groups=groups)
    grid = np.linspace(-2, 2, 41)[:, None]
    p = clf.predict_proba(grid)[:, 1]
    true = 1 / (1 + np.exp(-2 * grid[:, 0]))
    assert np.max(np.abs(p - true)) < 0.08
    raw = SuperpixelClassifier(C=1.0, class_weight=None, calibration="none", random_state=0).fit(x, y)
    assert raw.temperature_ == 1.0


def test_single_class_and_sample_weight_zero():
    X = np.random.default_rng(5).normal(size=(10, 3))
    clf = SuperpixelClassifier().fit(X, np.full(10, 4))
    P = clf.predict_proba(X)
    assert np.all(P[:, 4] == 1.0) and P.sum() == 10
    # samples of weight 0 are left out entirely (class 1 then never seen)
    y = np.array([0] * 5 + [1] * 5)
    clf = SuperpixelClassifier().fit(X, y, sample_weight=np.r_[np.ones(5), np.zeros(5)])
    assert list(clf.classes_) == [0]


def test_state_roundtrip_and_determinism():
    rng = np.random.default_rng(6)
    X, y = _blobs(rng, 25, [[0, 0, 0, 0], [2, 2, 0, 0], [0, 0, 2, 2]])
    groups = np.arange(len(y)) % 4
    a = SuperpixelClassifier(random_state=3).fit(X, y, groups=groups)
    b = SuperpixelClassifier(random_state=3).fit(X, y, groups=groups)
    assert np.array_equal(a.coef_, b.coef_) and a.temperature_ == b.temperature_
    arrays, meta = a.get_state()
    assert all(isinstance(v, np.ndarray) and v.dtype.kind in "fiu" for v in arrays.values())
    import json

    json.dumps(meta)
    c = SuperpixelClassifier.from_state(arrays, json.loads(json.dumps(meta)))
    assert np.array_equal(c.predict_proba(X), a.predict_proba(X))


@pytest.mark.slow
def test_parallel_fits_give_the_same_classifier():
    """n_jobs fits the folds' and the final SVM in parallel processes; the result is the same."""
    rng = np.random.default_rng(7)
    X, y = _blobs(rng, 40, [[0, 0, 0, 0], [1.5, 1.5, 0, 0], [0, 0, 1.5, 1.5], [1, 0, 1, 0]])
    groups = np.arange(len(y)) % 5
    a = SuperpixelClassifier(random_state=2, cv=4).fit(X, y, groups=groups)
    b = SuperpixelClassifier(random_state=2, cv=4, n_jobs=2).fit(X, y, groups=groups)
    assert a.temperature_ != 1.0
    assert np.array_equal(a.coef_, b.coef_) and np.array_equal(a.intercept_, b.intercept_)
    assert a.temperature_ == b.temperature_
    with pytest.raises(ConfigError, match="n_jobs"):
        SuperpixelClassifier(n_jobs=0).fit(X, y)
    # a worker's warning reaches the caller, as in a serial fit
    with pytest.warns(ConvergenceWarning):
        SuperpixelClassifier(random_state=2, cv=4, max_iter=1, n_jobs=2).fit(X, y, groups=groups)


def test_bad_input():
    X = np.zeros((4, 2))
    with pytest.raises(ConfigError, match="labels"):
        SuperpixelClassifier().fit(X, [0, 1, 2, 9])
    with pytest.raises(ConfigError, match="NaN"):
        SuperpixelClassifier().fit(np.full((4, 2), np.nan), [0, 1, 0, 1])
    with pytest.raises(ConfigError):
        SuperpixelClassifier(C=-1).fit(X, [0, 1, 0, 1])
    clf = SuperpixelClassifier().fit(np.eye(4)[:, :2], [0, 1, 0, 1])
    with pytest.raises(ConfigError, match="features"):
        clf.predict_proba(np.zeros((2, 3)))
    with pytest.raises(ValueError):  # ConfigError is a ValueError for callers that catch those
        segment_targets(np.zeros((2, 2), np.uint8), np.zeros((3, 2), int))


def test_unaries_are_minus_log_clipped_probabilities():
    P = np.array([[0.5, 0.5, 0.0], [1.0, 1e-9, 0.2]])
    U = unaries_from_proba(P)
    assert U[0, 2] == -np.log(P_MIN) and U[1, 1] == -np.log(P_MIN) and U[1, 0] == 0.0
    np.testing.assert_array_equal(U[:, :1], -np.log(P[:, :1]))
