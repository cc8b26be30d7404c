"""CRF of eqs. 2.3/2.4: alpha-expansion against brute force, ICM and analytic cases."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from shmp.core.errors import ConfigError
from shmp.crf import (
    alpha_expansion,
    brute_force_labels,
    crf_labels,
    energy,
    icm_labels,
    pairwise_weights,
    segment_distance,
    select_crf_weight,
)


def _random_problem(rng, n, L, p_edge=0.5):
    U = rng.random((n, L)) * 4.0
    E = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < p_edge],
                 dtype=np.int64).reshape(-1, 2)
    W = rng.random(len(E)) * 2.0
    return U, E, W


def test_energy_matches_definition():
    U = np.array([[0.0, 1.0], [2.0, 0.5], [1.0, 1.0]])
    E = np.array([[0, 1], [1, 2]])
    W = np.array([3.0, 5.0])
    # labels (0, 1, 1): unaries 0 + 0.5 + 1, one cut edge of weight 3
    assert energy([0, 1, 1], U, E, W, 2.0) == pytest.approx(1.5 + 2.0 * 3.0)
    assert energy([0, 0, 0], U, E, W, 2.0) == pytest.approx(3.0)


@pytest.mark.parametrize("seed", range(40))
def test_binary_expansion_is_exact(seed):
    # with two labels one expansion move is an exact s-t min cut
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    U, E, W = _random_problem(rng, n, 2)
    w = float(rng.choice([0.1, 0.5, 1.0, 3.0]))
    got = alpha_expansion(U, E, W, w)
    best = brute_force_labels(U, E, W, w)
    assert energy(got, U, E, W, w) == pytest.approx(energy(best, U, E, W, w), abs=1e-4)


@pytest.mark.parametrize("seed", range(30))
def test_multilabel_expansion_bounds(seed):
    rng = np.random.default_rng(100 + seed)
    n, L = int(rng.integers(2, 7)), 3
    U, E, W = _random_problem(rng, n, L)
    w = float(rng.choice([0.3, 1.0, 3.0]))
    got = alpha_expansion(U, E, W, w)
    e_got = energy(got, U, E, W, w)
    e_best = energy(brute_force_labels(U, E, W, w), U, E, W, w)
    e_init = energy(np.argmin(U, axis=1), U, E, W, w)
    assert e_best - 1e-9 <= e_got <= e_init + 1e-9
    # Potts alpha-expansion is within a factor 2 of the optimum (Boykov et al. 2001)
    assert e_got <= 2 * e_best + 1e-6
    # and is a local minimum for single-site moves: ICM started there cannot improve
    icm = icm_labels(U, E, W, w, init_labels=got)
    assert energy(icm, U, E, W, w) == pytest.approx(e_got, abs=1e-4)


@pytest.mark.parametrize("seed", range(10))
def test_never_increases_energy_and_beats_icm_on_grids(seed):
    rng = np.random.default_rng(200 + seed)
    h = w_ = 8
    n, L = h * w_, 5
    idx = np.arange(n).reshape(h, w_)
    E = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                        np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1)])
    W = rng.random(len(E)) * 3
    U = -np.log(rng.dirichlet(np.ones(L), size=n).clip(1e-6))
    for w in (0.1, 1.0, 10.0):
        got = alpha_expansion(U, E, W, w)
        e0 = energy(np.argmin(U, axis=1), U, E, W, w)
        assert energy(got, U, E, W, w) <= e0 + 1e-9
        icm = icm_labels(U, E, W, w)
        assert energy(got, U, E, W, w) <= energy(icm, U, E, W, w) + 1e-6


def test_removes_isolated_segment():
    # a ring of 6 segments, all confident of label 2, except segment 3 which
    # weakly prefers label 5: the CRF relabels it
    n, L = 6, 8
    U = np.full((n, L), 8.0)
    U[:, 2] = 0.1
    U[3, 2], U[3, 5] = 1.5, 1.0
    E = np.array([[i, (i + 1) % n] for i in range(n)])
    W = np.full(n, 1.0)
    assert np.argmin(U, axis=1)[3] == 5
    out = alpha_expansion(U, E, W, w=1.0)
    assert np.all(out == 2)
    # with w = 0 the CRF is the argmin
    assert np.array_equal(alpha_expansion(U, E, W, w=0.0), np.argmin(U, axis=1))
    # and a confident island stays
    U[3, 5] = 0.0
    U[3, 2] = 10.0
    assert alpha_expansion(U, E, W, w=1.0)[3] == 5


def test_int_cost_scaling_keeps_small_differences():
    # differences of 1e-4 relative to the largest term must survive rounding
    U = np.array([[0.0, 1e-4 * 13.8], [13.8, 0.0]])
    E = np.array([[0, 1]])
    W = np.array([1e-5])
    out = alpha_expansion(U, E, W, w=1.0)
    assert list(out) == [0, 1]


def test_segment_distance_eq_2_1():
    cen = np.array([[0.0, 0.0, 1.0], [0.03, 0.04, 1.0]])  # 5 cm apart
    lab = np.array([[50.0, 0.0, 0.0], [53.0, 4.0, 0.0]])  # 5 Lab units
    nrm = np.array([[0.0, 0.0, -1.0], [0.0, np.sin(0.25), -np.cos(0.25)]])  # 0.25 rad
    d = segment_distance(cen, lab, nrm, np.array([[0, 1]]), alpha=1.0, beta=0.05, gamma=0.125)
    assert d[0] == pytest.approx(np.sqrt(5.0**2 + 1.0**2 + 2.0**2))
    # missing depth drops the spatial and normal terms
    cen[1] = np.nan
    nrm[1] = np.nan
    d = segment_distance(cen, lab, nrm, np.array([[0, 1]]))
    assert d[0] == pytest.approx(5.0)


def test_pairwise_weights_and_crf_labels_on_graph():
    g = SimpleNamespace(edges=np.array([[0, 1], [1, 2]], np.int32), boundary_length=np.array([10.0, 4.0]),
                        centroid=np.zeros((3, 3)), mean_lab=np.array([[0, 0, 0], [3, 0, 0], [3, 0, 0.0]]),
                        mean_normal=np.tile([0.0, 0.0, -1.0], (3, 1)))
    wts = pairwise_weights(g)
    assert np.allclose(wts, [10.0 / 4.0, 4.0 / 1.0])
    U = np.array([[0.0, 5.0], [1.0, 0.9], [5.0, 0.0]])
    lab = crf_labels(U, g, w=1.0)
    assert np.array_equal(lab, brute_force_labels(U, g.edges, wts, 1.0))


def test_select_crf_weight_prefers_smoothing_on_noisy_unaries():
    rng = np.random.default_rng(0)
    unaries, graphs, segs, labels, groups = [], [], [], [], []
    for f in range(6):
        h, w_ = 4, 6
        seg = np.arange(h * w_).reshape(h, w_)
        gt_seg = (np.arange(w_)[None, :] >= 3).astype(np.uint8).repeat(h, 0).ravel() * 2  # labels 0 | 2
        P = np.full((h * w_, 8), 0.01)
        P[np.arange(h * w_), gt_seg] = 0.6
        flip = rng.random(h * w_) < 0.25  # noisy segments prefer the wrong label
        P[flip, gt_seg[flip]] = 0.2
        P[flip, 2 - gt_seg[flip]] = 0.6
        P /= P.sum(1, keepdims=True)
        idx = seg
        E = np.concatenate([np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], 1),
                            np.stack([idx[:-1].ravel(), idx[1:].ravel()], 1)])
        graphs.append(SimpleNamespace(edges=E))
        unaries.append(-np.log(P))
        segs.append(seg)
        labels.append(gt_seg.reshape(h, w_).astype(np.uint8))
        groups.append(f"tool{f // 2}")
    weights = [np.ones(len(g.edges)) for g in graphs]
    best, scores = select_crf_weight(unaries, graphs, segs, labels, groups, grid=(0.0, 0.5, 100.0),
                                     n_splits=3, weights=weights)
    assert scores.shape == (3, 3)
    assert best == 0.5
    # w = 0 reproduces the argmin labelling's accuracy
    assert np.all(scores[1] >= scores[0] - 1e-12)


def test_bad_problems_are_config_errors():
    from shmp.core.errors import ConfigError

    U = np.zeros((3, 2))
    E = np.array([[0, 1], [1, 2]])
    with pytest.raises(ConfigError, match="weights"):
        alpha_expansion(U, E, np.ones(3), 1.0)
    with pytest.raises(ConfigError, match="out of range"):
        alpha_expansion(U, np.array([[0, 5]]), np.ones(1), 1.0)
    with pytest.raises(ConfigError, match="w must be"):
        alpha_expansion(U, E, np.ones(2), -1.0)
    with pytest.raises(ConfigError, match="finite"):
        energy([0, 0, 0], np.full((3, 2), np.inf), E, np.ones(2), 1.0)
    with pytest.raises(ConfigError, match="no frames"):
        select_crf_weight([], [], [], [], [])
    with pytest.raises(ConfigError, match="grid"):
        select_crf_weight([U], [SimpleNamespace(edges=E)], [np.zeros((1, 3), int)], [np.zeros((1, 3), np.uint8)],
                          ["a"], grid=(-1.0,))


# ---------------------------------------------------------------- marginals
def _chain(n=5, L=3, seed=0):
    rng = np.random.default_rng(seed)
    U = rng.random((n, L)) * 3
    E = np.array([[i, i + 1] for i in range(n - 1)] + [[0, n - 1]])
    W = rng.random(len(E)) + 0.2
    return U, E, W


def test_marginals_without_coupling_are_the_svm_probabilities():
    from shmp.crf import brute_force_marginals, crf_marginals

    U, E, W = _chain()
    P = np.exp(-U) / np.exp(-U).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(crf_marginals(U, E, W, 0.0), P)
    np.testing.assert_allclose(brute_force_marginals(U, E, W, 0.0), P)


@pytest.mark.parametrize("w", [0.05, 0.2])
def test_mean_field_is_close_to_exact_marginals_at_weak_coupling(w):
    from shmp.crf import brute_force_marginals, crf_marginals

    U, E, W = _chain(seed=1)
    q = crf_marginals(U, E, W, w, n_iter=200)
    exact = brute_force_marginals(U, E, W, w)
    np.testing.assert_allclose(q, exact, atol=0.1 * w)   # mean-field error grows with the coupling


def test_mean_field_reaches_its_fixed_point():
    from shmp.crf import crf_marginals

    U, E, W = _chain(n=6, seed=2)
    w = 0.7
    Q = crf_marginals(U, E, W, w, n_iter=300)
    A = np.zeros((len(U), len(U)))
    A[E[:, 0], E[:, 1]] = W
    A[E[:, 1], E[:, 0]] = W
    logits = -U + w * A @ Q
    new = np.exp(logits - logits.max(axis=1, keepdims=True))
    np.testing.assert_allclose(Q, new / new.sum(axis=1, keepdims=True), atol=1e-8)
    np.testing.assert_allclose(Q.sum(axis=1), 1.0)


def test_strong_coupling_sharpens_towards_the_neighbours_consensus():
    from shmp.crf import crf_marginals

    # four segments lean to label 0, one is unsure between 0 and 1
    P = np.array([[0.7, 0.3], [0.7, 0.3], [0.7, 0.3], [0.7, 0.3], [0.45, 0.55]])
    U = -np.log(P)
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]])
    Q = crf_marginals(U, E, np.ones(len(E)), 2.0)
    assert np.all(Q[:, 0] > P[:, 0])
    assert Q[4, 0] > 0.5


def test_marginals_reject_bad_arguments():
    from shmp.crf import crf_marginals

    U, E, W = _chain()
    with pytest.raises(ConfigError, match="w must"):
        crf_marginals(U, E, W, -1.0)
    with pytest.raises(ConfigError, match="damping"):
        crf_marginals(U, E, W, 1.0, damping=1.0)
    with pytest.raises(ConfigError, match="init"):
        crf_marginals(U, E, W, 1.0, init=np.ones((2, 2)))
