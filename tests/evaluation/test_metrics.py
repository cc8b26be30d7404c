"""Tests of shmp.evaluation.metrics against analytic cases, plain re-implementations,
py_sod_metrics, scipy.stats.kendalltau and scikit-learn."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats
from sklearn import metrics as skm

from shmp.core.errors import ConfigError
from shmp.core.labels import N_AFFORDANCES, N_CLASSES
from shmp.evaluation.metrics import (
    EPS,
    class_accuracy,
    class_accuracy_from_confusion,
    confusion_matrix,
    kendall_tau,
    per_class_accuracy,
    pixel_kendall_tau,
    rank_weighted_fmeasure,
    rank_weights,
    weighted_fmeasure,
    weighted_fmeasure_maps,
)


def _square(h=24, w=30, r0=8, r1=16, c0=9, c1=19):
    gt = np.zeros((h, w), bool)
    gt[r0:r1, c0:c1] = True
    return gt


def _fspecial_center():
    """Centre weight of MATLAB fspecial('gaussian', 7, 5), from its 2-D definition."""
    y, x = np.mgrid[-3:4, -3:4]
    h = np.exp(-(x ** 2 + y ** 2) / 50.0)
    return h[3, 3] / h.sum()


def _wfb_bruteforce(fg, gt, beta=1.0):
    """Plain-loop WFb.m: brute-force nearest GT pixel, explicit zero-padded 7x7 correlation."""
    H, W = gt.shape
    y, x = np.mgrid[-3:4, -3:4]
    K = np.exp(-(x ** 2 + y ** 2) / 50.0)
    K /= K.sum()
    E = np.abs(fg - gt.astype(float))
    gy, gx = np.nonzero(gt)
    dst = np.zeros((H, W))
    Et = E.copy()
    for i in range(H):
        for j in range(W):
            if not gt[i, j]:
                d2 = (gy - i) ** 2 + (gx - j) ** 2
                n = np.argmin(d2)
                dst[i, j] = np.sqrt(d2[n])
                Et[i, j] = E[gy[n], gx[n]]
    pad = np.zeros((H + 6, W + 6))
    pad[3:-3, 3:-3] = Et
    EA = np.zeros((H, W))
    for i in range(H):
        for j in range(W):
            EA[i, j] = (pad[i:i + 7, j:j + 7] * K).sum()
    M = E.copy()
    sel = gt & (EA < E)
    M[sel] = EA[sel]
    B = np.ones((H, W))
    B[~gt] = 2 - np.exp(np.log(0.5) / 5 * dst[~gt])
    Ew = M * B
    TPw = gt.sum() - Ew[gt].sum()
    FPw = Ew[~gt].sum()
    R = 1 - Ew[gt].mean()
    P = TPw / (EPS + TPw + FPw)
    b2 = beta * beta
    return (1 + b2) * R * P / (EPS + R + b2 * P)


# ----------------------------------------------------------------- F^w

def test_eps_is_matlab_eps():
    assert EPS == 2.0 ** -52


def test_fw_perfect_prediction_is_one():
    gt = _square()
    assert weighted_fmeasure(gt.astype(float), gt) == pytest.approx(1.0, abs=1e-12)
    # also when the mask touches the image border (zero padding cannot matter: E = 0)
    gt2 = np.zeros((10, 12), bool)
    gt2[:4, :5] = True
    assert weighted_fmeasure(gt2.astype(np.float32), gt2) == pytest.approx(1.0, abs=1e-12)


def test_fw_all_zero_prediction_is_zero():
    gt = _square()  # at least 3 px from every border
    assert weighted_fmeasure(np.zeros(gt.shape), gt) == 0.0


def test_fw_all_zero_prediction_at_border_matches_wfb_quirk():
    # The zero padding of imfilter lowers the smoothed error near the border,
    # so WFb.m gives a small positive score; the brute-force port agrees.
    gt = np.zeros((12, 12), bool)
    gt[0:5, 0:5] = True
    fg = np.zeros(gt.shape)
    v = weighted_fmeasure(fg, gt)
    assert v > 0
    assert v == pytest.approx(_wfb_bruteforce(fg, gt), rel=1e-12)


@pytest.mark.parametrize("c", [0.25, 0.5, 0.9])
def test_fw_constant_inside_square(c):
    # pred = c on the square, 0 elsewhere, square far from the border:
    # E = 1 - c on GT, Et = 1 - c everywhere, EA = 1 - c on GT  ->  R = c,
    # TPw = n c, FPw = 0, P = n c / (eps + n c), F = 2 R P / (eps + R + P).
    gt = _square()
    n = gt.sum()
    fg = np.where(gt, c, 0.0)
    P = n * c / (EPS + n * c)
    expected = 2 * c * P / (EPS + c + P)
    assert weighted_fmeasure(fg, gt) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(2 * c / (1 + c), rel=1e-9)


@pytest.mark.parametrize("d", [1, 3, 6])
def test_fw_false_positive_weighted_by_distance(d):
    # perfect on the square plus one false positive of value v at distance d
    # on the square's row: Et = 0 everywhere, FPw = v (2 - 0.5^(d/5)), R = 1.
    gt = _square(h=24, w=40, c0=5, c1=15)
    v = 0.8
    fg = gt.astype(float)
    fg[10, 14 + d] = v
    n = gt.sum()
    fpw = v * (2 - 0.5 ** (d / 5))
    P = n / (EPS + n + fpw)
    expected = 2 * P / (EPS + 1 + P)
    assert weighted_fmeasure(fg, gt) == pytest.approx(expected, rel=1e-12)


def test_fw_single_missed_pixel_is_smoothed():
    # one GT pixel predicted 0 deep inside: only the Gaussian's centre weight
    # of its error survives the min(E, EA) step.
    gt = _square(h=30, w=30, r0=5, r1=25, c0=5, c1=25)
    fg = gt.astype(float)
    fg[15, 15] = 0.0
    n = gt.sum()
    g = _fspecial_center()
    R = 1 - g / n
    P = (n - g) / (EPS + n - g)
    expected = 2 * R * P / (EPS + R + P)
    assert weighted_fmeasure(fg, gt) == pytest.approx(expected, rel=1e-12)


def test_fw_against_bruteforce_port():
    rng = np.random.default_rng(3)
    for _ in range(4):
        gt = np.zeros((17, 21), bool)
        for _ in range(2):
            r, c = rng.integers(0, 14), rng.integers(0, 18)
            gt[r:r + rng.integers(2, 7), c:c + rng.integers(2, 7)] = True
        # constant error on GT, so the choice among equidistant nearest GT
        # pixels cannot matter; random values off GT
        fg = np.where(gt, rng.uniform(0.3, 1.0), rng.random(gt.shape) * 0.7)
        for beta in (1.0, 0.5):
            assert weighted_fmeasure(fg, gt, beta=beta) == pytest.approx(_wfb_bruteforce(fg, gt, beta), rel=1e-10)


def test_fw_against_py_sod_metrics():
    psm = pytest.importorskip("py_sod_metrics")
    rng = np.random.default_rng(0)
    for t in range(12):
        h, w = rng.integers(20, 70, size=2)
        gt = np.zeros((h, w), bool)
        for _ in range(rng.integers(1, 4)):
            r, c = rng.integers(0, h), rng.integers(0, w)
            gt[r:r + rng.integers(2, h // 2 + 2), c:c + rng.integers(2, w // 2 + 2)] = True
        if t % 3 == 0:
            gt ^= rng.random((h, w)) < 0.05  # ragged masks
        if not gt.any():
            gt[0, 0] = True
        fg = rng.random((h, w))
        if t % 2:
            fg = np.clip(gt * 0.7 + fg * 0.4, 0, 1)
        ref = psm.WeightedFmeasure(beta=1)
        ref.step(fg, gt, normalize=False)
        assert weighted_fmeasure(fg, gt) == pytest.approx(ref.get_results()["wfm"], rel=1e-6, abs=1e-12)
        # py_sod_metrics' beta is our beta squared: (1 + b) R P / (R + b P)
        ref2 = psm.WeightedFmeasure(beta=0.3 ** 2)
        ref2.step(fg, gt, normalize=False)
        assert weighted_fmeasure(fg, gt, beta=0.3) == pytest.approx(ref2.get_results()["wfm"], rel=1e-6, abs=1e-12)


def test_fw_empty_gt_is_nan():
    assert np.isnan(weighted_fmeasure(np.full((5, 5), 0.5), np.zeros((5, 5), bool)))


def test_fw_bounds_and_monotone_in_noise():
    rng = np.random.default_rng(1)
    gt = _square(40, 40, 10, 30, 10, 30)
    prev = 1.01
    for s in (0.0, 0.2, 0.5, 0.9):
        fg = np.clip(gt + s * rng.random(gt.shape) * np.where(gt, -1, 1), 0, 1)
        v = weighted_fmeasure(fg, gt)
        assert 0 <= v <= 1 and v < prev
        prev = v


@pytest.mark.parametrize("pred, gt", [
    (np.full((4, 4), 1.5), np.ones((4, 4), bool)),
    (np.full((4, 4), -0.1), np.ones((4, 4), bool)),
    (np.full((4, 4), np.nan), np.ones((4, 4), bool)),
    (np.full((4, 4), 200, np.uint8), np.ones((4, 4), bool)),
    (np.zeros((4, 4)), np.ones((4, 5), bool)),
    (np.zeros((4, 4)), np.ones((4, 4), np.uint8)),
    (np.zeros((4, 4, 2)), np.ones((4, 4, 2), bool)),
])
def test_fw_rejects_bad_input(pred, gt):
    with pytest.raises(ConfigError):
        weighted_fmeasure(pred, gt)


def test_fw_of_several_maps_equals_one_at_a_time_and_takes_a_generator():
    rng = np.random.default_rng(3)
    gt = _square()
    maps = [gt.astype(float), np.zeros(gt.shape), rng.random(gt.shape), np.clip(gt + 0.3 * rng.random(gt.shape), 0, 1)]
    got = weighted_fmeasure_maps((m for m in maps), gt)
    np.testing.assert_array_equal(got, [weighted_fmeasure(m, gt) for m in maps])
    assert got[0] == pytest.approx(1.0) and got[1] == 0.0
    np.testing.assert_array_equal(weighted_fmeasure_maps(np.stack(maps), gt, beta=0.5),
                                  [weighted_fmeasure(m, gt, beta=0.5) for m in maps])
    assert np.isnan(weighted_fmeasure_maps(maps, np.zeros(gt.shape, bool))).all()
    assert weighted_fmeasure_maps([], gt).shape == (0,)
    with pytest.raises(ConfigError, match=r"preds\[1\]"):
        weighted_fmeasure_maps([maps[0], maps[0] + 2.0], gt)
    with pytest.raises(ConfigError, match="boolean"):
        weighted_fmeasure_maps(maps, gt.astype(np.uint8))


def test_fw_rejects_bad_beta():
    gt = _square()
    with pytest.raises(ConfigError):
        weighted_fmeasure(gt.astype(float), gt, beta=0)


# ----------------------------------------------------------------- R^w

def test_rank_weights():
    w = rank_weights()
    expected = np.array([2.0 ** -(r - 1) for r in range(1, 10)]) / (2 - 2.0 ** -8)
    np.testing.assert_allclose(w, expected, rtol=1e-15)
    assert w.sum() == pytest.approx(1.0)


def test_rw_perfect_on_single_rank():
    gt = _square()
    ranks = gt.astype(np.uint8)  # rank 1 on the square, background 0
    expected = 1.0 / (2 - 2.0 ** -8)  # w_1 x F^w = w_1 x 1
    assert rank_weighted_fmeasure(gt.astype(float), ranks) == pytest.approx(expected, rel=1e-12)


def test_rw_sums_ranks_and_skips_empty_ones():
    gt1 = _square(30, 40, 5, 12, 5, 15)
    gt2 = _square(30, 40, 16, 25, 20, 32)
    gt9 = _square(30, 40, 5, 12, 25, 35)
    ranks = np.zeros(gt1.shape, np.int64)
    ranks[gt1], ranks[gt2], ranks[gt9] = 1, 2, 9
    rng = np.random.default_rng(5)
    fg = np.clip(0.9 * gt1 + 0.5 * gt2 + 0.2 * rng.random(gt1.shape), 0, 1)
    w = {r: 2.0 ** -(r - 1) / (2 - 2.0 ** -8) for r in (1, 2, 9)}
    expected = sum(w[r] * weighted_fmeasure(fg, m) for r, m in ((1, gt1), (2, gt2), (9, gt9)))
    assert rank_weighted_fmeasure(fg, ranks) == pytest.approx(expected, rel=1e-12)
    # with no ranked pixel at all, every rank counts 0
    assert rank_weighted_fmeasure(fg, np.zeros_like(ranks)) == 0.0


def test_rw_rejects_bad_ranks():
    with pytest.raises(ConfigError):
        rank_weighted_fmeasure(np.zeros((4, 4)), np.full((4, 4), 10))
    with pytest.raises(ConfigError):
        rank_weighted_fmeasure(np.zeros((4, 4)), np.zeros((4, 4), float))


# ----------------------------------------------------------------- tau

def _random_rank_maps(rng, h=6, w=7):
    ranks = rng.choice([1, 2, 3, 9], size=(h, w, N_AFFORDANCES), p=[0.2, 0.15, 0.1, 0.55]).astype(np.uint8)
    ranks[0, :3] = 0  # background pixels
    return ranks


def test_tau_perfect_and_reversed():
    rng = np.random.default_rng(0)
    ranks = _random_rank_maps(rng)
    ranks[1, 1] = [1, 2, 3, 4, 5, 6, 7]
    scores = 10.0 - ranks  # same order, same ties
    assert kendall_tau(scores, ranks) == pytest.approx(1.0)
    assert kendall_tau(ranks.astype(float), ranks) == pytest.approx(-1.0)


def test_tau_all_items_against_scipy_with_ties():
    rng = np.random.default_rng(7)
    ranks = _random_rank_maps(rng, 9, 11)
    scores = rng.integers(0, 4, size=ranks.shape).astype(np.float32) / 4  # many ties
    scores[2, 2] = 0.5  # all scores tied: undefined
    tau, mask = pixel_kendall_tau(scores, ranks, items="all")
    np.testing.assert_array_equal(mask, (ranks != 0).any(axis=-1))
    ref = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, j in zip(*np.nonzero(mask)):
            ref.append(stats.kendalltau(scores[i, j], -ranks[i, j].astype(int)).statistic)
    ref = np.array(ref)
    np.testing.assert_allclose(tau, ref, rtol=1e-12, equal_nan=True)
    assert np.isnan(tau).sum() >= 1
    assert kendall_tau(scores, ranks, items="all") == pytest.approx(np.nanmean(ref), rel=1e-12)


# The rank patterns of the real UMD frames (shmp/resources/real_sample): one, two or
# three ranked affordances per pixel, every other one 9 ("does not apply").
_UMD_PATTERNS = np.array([
    [1, 9, 9, 9, 9, 9, 9], [9, 1, 9, 9, 9, 9, 9], [9, 9, 2, 1, 9, 9, 9], [2, 9, 9, 9, 9, 9, 1],
    [2, 9, 9, 9, 1, 9, 9], [1, 9, 9, 9, 9, 9, 2], [9, 9, 1, 2, 9, 3, 9], [9, 1, 3, 9, 9, 2, 9],
    [9, 9, 2, 9, 9, 1, 9], [9, 9, 2, 3, 9, 1, 9]], np.uint8)


def _umd_like_ranks(rng, h=12, w=15):
    ranks = _UMD_PATTERNS[rng.integers(0, len(_UMD_PATTERNS), size=(h, w))]
    ranks[:2] = 0  # background rows
    return ranks


def _perfect_scores(rng, ranks):
    """Continuous scores (no ties) ordered as the ranks; 'does not apply' below every ranked one."""
    r = ranks.astype(np.float64)
    return (10.0 - r) / 10.0 + 0.01 * rng.random(ranks.shape) * (r == 9)


def test_tau_ranked_perfect_is_one_and_reversed_minus_one_on_umd_ranks():
    rng = np.random.default_rng(3)
    ranks = _umd_like_ranks(rng)
    perfect = _perfect_scores(rng, ranks)
    assert kendall_tau(perfect, ranks) == 1.0
    # reversed: the ranked affordances in the opposite order (what is not ranked does not count)
    reversed_ = np.where((ranks >= 1) & (ranks <= 8), ranks / 10.0, rng.random(ranks.shape))
    assert kendall_tau(reversed_, ranks) == -1.0
    tau, mask = pixel_kendall_tau(perfect, ranks)
    n_ranked = ((ranks >= 1) & (ranks <= 8)).sum(-1)[mask]
    # every pixel with two or more ranked affordances scores exactly 1; one ranked: undefined
    np.testing.assert_array_equal(tau[n_ranked >= 2], 1.0)
    assert np.isnan(tau[n_ranked == 1]).all() and (n_ranked == 1).any()


def test_tau_all_items_ceiling_below_one_on_umd_ranks():
    """items="all": a perfect order tops out at sqrt((21 - tied NA pairs) / 21)."""
    rng = np.random.default_rng(4)
    ranks = _umd_like_ranks(rng)
    tau, mask = pixel_kendall_tau(_perfect_scores(rng, ranks), ranks, items="all")
    n = ((ranks >= 1) & (ranks <= 8)).sum(-1)[mask]
    na_pairs = (7 - n) * (6 - n) // 2
    np.testing.assert_allclose(tau, np.sqrt((21 - na_pairs) / 21), rtol=1e-12)
    assert tau[n == 1] == pytest.approx(6 / np.sqrt(21 * 6))  # 0.53
    assert kendall_tau(_perfect_scores(rng, ranks), ranks, items="all") < 0.85


def test_tau_ranked_against_scipy_on_the_ranked_subset():
    rng = np.random.default_rng(8)
    ranks = rng.choice([1, 2, 3, 4, 9], size=(10, 12, N_AFFORDANCES), p=[0.2, 0.2, 0.15, 0.1, 0.35]).astype(np.uint8)
    ranks[0] = 0
    scores = rng.integers(0, 5, size=ranks.shape) / 5.0  # ties in the scores too
    tau, mask = pixel_kendall_tau(scores, ranks)
    ref = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i, j in zip(*np.nonzero(mask)):
            keep = (ranks[i, j] >= 1) & (ranks[i, j] <= 8)
            if keep.sum() < 2:
                ref.append(np.nan)
            else:
                ref.append(stats.kendalltau(scores[i, j][keep], -ranks[i, j][keep].astype(int)).statistic)
    ref = np.array(ref)
    np.testing.assert_allclose(tau, ref, rtol=1e-12, equal_nan=True)
    assert np.isfinite(ref).sum() > 50 and np.isnan(ref).any()
    assert kendall_tau(scores, ranks) == pytest.approx(np.nanmean(ref), rel=1e-12)


def test_tau_ranked_leaves_out_zero_entries_on_labelled_pixels():
    """A rank map that marks inapplicable affordances 0 instead of 9 gives the same tau."""
    rng = np.random.default_rng(5)
    ranks = _umd_like_ranks(rng)
    scores = rng.random(ranks.shape)
    zeros = np.where(ranks == 9, 0, ranks).astype(np.uint8)
    a, ma = pixel_kendall_tau(scores, ranks)
    b, mb = pixel_kendall_tau(scores, zeros)
    np.testing.assert_array_equal(ma, mb)
    np.testing.assert_array_equal(a, b)


def _tau_b_pairs(x, y, pairs):
    """tau-b over the listed item pairs, by its definition (plain loops)."""
    sx = [np.sign(x[i] - x[j]) for i, j in pairs]
    sy = [np.sign(y[i] - y[j]) for i, j in pairs]
    n0 = len(pairs)
    s = sum(a * b for a, b in zip(sx, sy))
    den = np.sqrt((n0 - sx.count(0)) * (n0 - sy.count(0))) if n0 else 0.0
    return s / den if den > 0 else np.nan


def test_tau_ranked_vs_rest_against_its_definition():
    rng = np.random.default_rng(9)
    ranks = _umd_like_ranks(rng, 8, 9)
    ranks[3, 3] = [1, 1, 2, 9, 9, 9, 9]  # a tie in the ranking
    scores = rng.integers(0, 6, size=ranks.shape) / 6.0
    tau, mask = pixel_kendall_tau(scores, ranks, items="ranked_vs_rest")
    ref = []
    for i, j in zip(*np.nonzero(mask)):
        r = ranks[i, j].astype(int)
        ranked = (r >= 1) & (r <= 8)
        g = np.where(ranked, -r, -9)
        pairs = [(a, b) for a in range(7) for b in range(a + 1, 7) if ranked[a] or ranked[b]]
        ref.append(_tau_b_pairs(scores[i, j], g, pairs))
    np.testing.assert_allclose(tau, ref, rtol=1e-12, equal_nan=True)
    # a perfect order scores 1, single-ranked pixels included
    perfect = _perfect_scores(rng, ranks)
    perfect[3, 3] = [0.9, 0.9, 0.5, 0.1, 0.1, 0.1, 0.1]
    t, _ = pixel_kendall_tau(perfect, ranks, items="ranked_vs_rest")
    np.testing.assert_array_equal(t, 1.0)


def test_tau_rejects_unknown_items():
    with pytest.raises(ConfigError, match="items"):
        kendall_tau(np.zeros((2, 2, 7)), np.ones((2, 2, 7), np.uint8), items="present")


def test_tau_chunking_does_not_change_result():
    rng = np.random.default_rng(2)
    ranks = _random_rank_maps(rng, 10, 10)
    scores = rng.random(ranks.shape)
    a, _ = pixel_kendall_tau(scores, ranks)
    b, _ = pixel_kendall_tau(scores, ranks, chunk=7)
    np.testing.assert_array_equal(a, b)


def test_tau_no_labelled_pixel_is_nan():
    assert np.isnan(kendall_tau(np.zeros((3, 3, 7)), np.zeros((3, 3, 7), np.uint8)))


def test_tau_rejects_bad_input():
    with pytest.raises(ConfigError):
        kendall_tau(np.zeros((3, 3, 7)), np.zeros((3, 3, 6), np.uint8))
    with pytest.raises(ConfigError):
        kendall_tau(np.zeros((3, 3, 7)), np.full((3, 3, 7), 11))


# ----------------------------------------------------------------- class accuracy

def _random_labels(rng, n=4000, absent=(5,)):
    gt = rng.integers(0, N_CLASSES, n)
    for a in absent:
        gt[gt == a] = 0
    pred = np.where(rng.random(n) < 0.6, gt, rng.integers(0, N_CLASSES, n))
    return pred, gt


def test_confusion_matrix_matches_sklearn():
    rng = np.random.default_rng(0)
    pred, gt = _random_labels(rng)
    ref = skm.confusion_matrix(gt, pred, labels=np.arange(N_CLASSES))
    np.testing.assert_array_equal(confusion_matrix(pred.reshape(40, 100), gt.reshape(40, 100)), ref)


def test_class_accuracy_matches_sklearn_recall():
    rng = np.random.default_rng(1)
    pred, gt = _random_labels(rng, absent=(5,))
    present_aff = [k for k in range(1, N_CLASSES) if (gt == k).any()]
    present_all = [k for k in range(N_CLASSES) if (gt == k).any()]
    assert 5 not in present_aff
    assert class_accuracy(pred, gt) == pytest.approx(
        skm.recall_score(gt, pred, labels=present_aff, average="macro", zero_division=0), rel=1e-12)
    assert class_accuracy(pred, gt, include_background=True) == pytest.approx(
        skm.recall_score(gt, pred, labels=present_all, average="macro", zero_division=0), rel=1e-12)
    assert class_accuracy(pred, gt, labels=[2, 3]) == pytest.approx(
        skm.recall_score(gt, pred, labels=[2, 3], average="macro"), rel=1e-12)
    per = per_class_accuracy(pred, gt)
    ref = skm.recall_score(gt, pred, labels=np.arange(N_CLASSES), average=None, zero_division=0)
    assert np.isnan(per[5])
    np.testing.assert_allclose(np.delete(per, 5), np.delete(ref, 5), rtol=1e-12)


def test_pooled_confusion_equals_concatenated_pixels():
    rng = np.random.default_rng(2)
    parts = [_random_labels(rng, n) for n in (300, 800, 50)]
    cm = sum(confusion_matrix(p, g) for p, g in parts)
    pred = np.concatenate([p for p, _ in parts])
    gt = np.concatenate([g for _, g in parts])
    assert class_accuracy_from_confusion(cm) == pytest.approx(class_accuracy(pred, gt), rel=1e-12)


def test_class_accuracy_perfect_and_bad_input():
    gt = np.array([[0, 1, 2], [3, 3, 7]])
    assert class_accuracy(gt, gt) == 1.0
    assert np.isnan(class_accuracy(np.zeros((2, 2), int), np.zeros((2, 2), int)))
    with pytest.raises(ConfigError):
        class_accuracy(gt, gt[:, :2])
    with pytest.raises(ConfigError):
        class_accuracy(gt + 1, gt)
    with pytest.raises(ConfigError):
        class_accuracy(gt.astype(float), gt)
