"""Batch-OMP against scikit-learn and numpy twins; K-SVD behaviour."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.linear_model import orthogonal_mp_gram

from shmp.core.errors import ConfigError
from shmp.sparse import (
    KSVD,
    Reservoir,
    _ksvd_kernels,
    _omp_kernels,
    batch_omp,
    batch_omp_compact,
    ksvd,
    residual_sq_norms,
)


def _dict(rng, k, p, dtype=np.float64):
    D = rng.standard_normal((k, p))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return D.astype(dtype)


def _sklearn_codes(X, D, T, tol=None):
    X64, D64 = X.astype(np.float64), D.astype(np.float64)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Orthogonal matching pursuit ended prematurely", RuntimeWarning)
        return orthogonal_mp_gram(D64 @ D64.T, (X64 @ D64.T).T, n_nonzero_coefs=T, tol=tol,
                                  norms_squared=np.sum(X64**2, axis=1)).T


@pytest.mark.slow
@pytest.mark.parametrize("p,k,T", [(25, 75, 5), (120, 60, 8)])  # kernel-side and BLAS-side correlations
def test_matches_sklearn_float64(p, k, T):
    rng = np.random.default_rng(1)
    D = _dict(rng, k, p)
    X = rng.standard_normal((300, p))
    codes = batch_omp(X, D, T)
    ref = _sklearn_codes(X, D, T)
    assert codes.dtype == np.float64 and codes.shape == (300, k)
    np.testing.assert_array_equal(codes != 0, ref != 0)
    np.testing.assert_allclose(codes, ref, atol=1e-10)


@pytest.mark.parametrize("p,k,T", [(25, 75, 4), (100, 50, 6)])
def test_matches_sklearn_float32(p, k, T):
    rng = np.random.default_rng(2)
    D = _dict(rng, k, p, np.float32)
    X = rng.standard_normal((300, p)).astype(np.float32)
    codes = batch_omp(X, D, T)
    ref = _sklearn_codes(X, D, T)
    assert codes.dtype == np.float32
    same = np.all((codes != 0) == (ref != 0), axis=1)
    assert same.mean() > 0.98  # float32 rounding may flip a near-tie
    np.testing.assert_allclose(codes[same], ref[same], atol=2e-4, rtol=1e-3)


def test_tol_matches_sklearn():
    rng = np.random.default_rng(3)
    D = _dict(rng, 40, 20)
    X = rng.standard_normal((100, 20))
    tol = 0.3 * np.mean(np.sum(X**2, axis=1))
    codes = batch_omp(X, D, None, tol=tol)
    ref = _sklearn_codes(X, D, None, tol=tol)
    np.testing.assert_allclose(codes, ref, atol=1e-10)
    res2 = np.sum((X - codes @ D) ** 2, axis=1)
    assert np.all(res2 <= tol + 1e-9)


def test_zero_signals_give_zero_codes():
    rng = np.random.default_rng(5)
    D = _dict(rng, 20, 10)
    X = rng.standard_normal((6, 10))
    X[[0, 3]] = 0.0
    codes = batch_omp(X, D, 4)
    assert not codes[[0, 3]].any()
    assert np.count_nonzero(codes[1]) == 4


def test_sparsity_above_rank_stops_at_exact_fit():
    rng = np.random.default_rng(6)
    # 20 atoms spanning a 5-dimensional subspace of R^10
    B = np.linalg.qr(rng.standard_normal((10, 5)))[0]
    D = rng.standard_normal((20, 5)) @ B.T
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    X = rng.standard_normal((30, 5)) @ B.T
    codes = batch_omp(X, D, 15)
    assert np.all(np.count_nonzero(codes, axis=1) <= 5)
    np.testing.assert_allclose(codes @ D, X, atol=1e-8)


def test_sparsity_above_n_atoms_is_least_squares():
    rng = np.random.default_rng(7)
    D = _dict(rng, 6, 10)
    X = rng.standard_normal((5, 10))
    codes = batch_omp(X, D, 50)
    ls = np.linalg.lstsq(D.T, X.T, rcond=None)[0].T
    np.testing.assert_allclose(codes, ls, atol=1e-10)


def test_near_duplicate_atoms():
    rng = np.random.default_rng(8)
    D = _dict(rng, 12, 8)
    D[1] = D[0]  # exact duplicate: never selected together
    v = D[2] + 0.01 * rng.standard_normal(8)
    D[3] = v / np.linalg.norm(v)  # near duplicate of atom 2 (cos ~ 0.9999)
    X = np.vstack([3.0 * D[0], rng.standard_normal((40, 8))])
    codes = batch_omp(X, D, 8)
    assert np.count_nonzero(codes[0]) == 1
    np.testing.assert_allclose(codes[0] @ D, X[0], atol=1e-10)
    assert not np.any((codes[:, 0] != 0) & (codes[:, 1] != 0))
    # the near duplicate is still a valid, independent atom: same as sklearn
    ref = _sklearn_codes(X[1:], np.delete(D, 1, axis=0), 6)
    np.testing.assert_allclose(batch_omp(X[1:], np.delete(D, 1, axis=0), 6), ref, atol=1e-8)


def test_precomputed_gram_and_compact_form():
    rng = np.random.default_rng(9)
    D = _dict(rng, 16, 10)
    X = rng.standard_normal((20, 10))
    idx, coef = batch_omp_compact(X, D, 3, gram=D @ D.T)
    dense = batch_omp(X, D, 3)
    assert idx.shape == (20, 3) and idx.dtype == np.int32
    np.testing.assert_allclose(_omp_kernels.compact_to_dense(idx, coef, 16), dense)
    # selection order: the first atom has the largest |correlation|
    np.testing.assert_array_equal(idx[:, 0], np.argmax(np.abs(X @ D.T), axis=1))


def test_bad_input_raises():
    rng = np.random.default_rng(10)
    D = _dict(rng, 8, 5)
    X = rng.standard_normal((3, 5))
    with pytest.raises(ConfigError):
        batch_omp(X, 2 * D, 2)
    with pytest.raises(ConfigError):
        batch_omp(X[:, :4], D, 2)
    with pytest.raises(ConfigError):
        batch_omp(X, D, 0)
    with pytest.raises(ConfigError):
        batch_omp(np.full((2, 5), np.nan), D, 2)
    with pytest.raises(ConfigError):
        batch_omp(X, D, 2, n_jobs=0)


# --------------------------------------------------------------------- K-SVD
def _planted(seed, n=3000, p=16, k=32, T=3, noise=0.01):
    rng = np.random.default_rng(seed)
    D0 = _dict(rng, k, p)
    C = np.zeros((n, k))
    for i in range(n):
        s = rng.choice(k, T, replace=False)
        C[i, s] = rng.choice([-1, 1], T) * rng.uniform(0.5, 1.5, T)
    return C @ D0 + noise * rng.standard_normal((n, p)), D0


@pytest.mark.slow
def test_ksvd_recovers_planted_dictionary_and_error_decreases():
    X, D0 = _planted(0)
    D, err = ksvd(X, 32, 3, n_iter=25, random_state=0)
    assert D.shape == (32, 16)
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1.0, atol=1e-6)
    recovered = (np.abs(D @ D0.T).max(axis=0) > 0.99).mean()
    assert recovered >= 0.85
    assert err[-1] < 0.5 * err[0]
    assert err[-1] < err[5]


def test_ksvd_deterministic():
    X, _ = _planted(1, n=500)
    a, ea = ksvd(X.astype(np.float32), 32, 3, n_iter=3, random_state=7)
    b, eb = ksvd(X.astype(np.float32), 32, 3, n_iter=3, random_state=7)
    c, _ = ksvd(X.astype(np.float32), 32, 3, n_iter=3, random_state=8)
    assert a.dtype == np.float32
    assert a.tobytes() == b.tobytes() and ea.tobytes() == eb.tobytes()
    assert not np.array_equal(a, c)


def test_ksvd_replaces_unused_and_duplicate_atoms():
    rng = np.random.default_rng(2)
    B = np.linalg.qr(rng.standard_normal((8, 4)))[0]  # data in a 4-D subspace
    X = rng.standard_normal((400, 4)) @ B.T
    init = _dict(rng, 6, 4) @ B.T
    init /= np.linalg.norm(init, axis=1, keepdims=True)
    out = rng.standard_normal(8)
    out -= B @ (B.T @ out)
    init[4] = out / np.linalg.norm(out)  # orthogonal to all data: never used
    init[5] = init[0]  # duplicate
    D, _ = ksvd(X, 6, 2, n_iter=1, init=init, random_state=0)
    # after one iteration every atom lies in the data subspace and no two are near-identical
    np.testing.assert_allclose(np.linalg.norm(D @ B, axis=1), 1.0, atol=1e-6)
    C = np.abs(D @ D.T)
    np.fill_diagonal(C, 0)
    assert C.max() < 0.99


@pytest.mark.slow
def test_ksvd_atom_update_matches_numpy_twin():
    X, _ = _planted(3, n=300)
    D = _dict(np.random.default_rng(0), 32, 16)
    idx, coef = batch_omp_compact(X, D, 3)
    idx[7] = -1  # a signal with no atoms
    coef[7] = 0
    order = np.random.default_rng(1).permutation(32)
    D1, c1, D2, c2 = D.copy(), coef.copy(), D.copy(), coef.copy()
    u1 = _ksvd_kernels.ksvd_update_atoms(X, D1, idx, c1, order)
    u2 = _ksvd_kernels.ksvd_update_atoms_np(X, D2, idx, c2, order)
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_allclose(D1, D2, atol=1e-12)
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    np.testing.assert_allclose(residual_sq_norms(X, D1, idx, c1),
                               _omp_kernels.residual_sq_norms_np(X, D1, idx, c1), atol=1e-10)
    with pytest.raises(ConfigError):
        residual_sq_norms(X[:, :5], D1, idx, c1)


def test_ksvd_estimator_streams():
    X, _ = _planted(4, n=2000)
    X = X.astype(np.float32)
    batches = [X[i:i + 250] for i in range(0, 2000, 250)]
    m = KSVD(32, 3, n_iter=4, max_samples=800, random_state=0).fit(b for b in batches)
    assert m.components_.shape == (32, 16) and m.n_samples_seen_ == 2000
    assert m.error_.shape == (4,)
    m2 = KSVD(32, 3, n_iter=4, max_samples=800, random_state=0).fit(
        lambda n, g: X[g.integers(0, len(X), n)])
    assert m2.n_samples_seen_ == 800 and m2.components_.shape == (32, 16)
    m3 = KSVD(32, 3, random_state=0).partial_fit(X[:500]).partial_fit(X[500:1000])
    assert m3.n_iter_ == 2 and m3.error_[1] < m3.error_[0]
    codes = m.transform(X[:10])
    assert codes.shape == (10, 32) and np.all(np.count_nonzero(codes, axis=1) <= 3)
    with pytest.raises(ConfigError):
        KSVD(0, 3).fit(X)


def test_reservoir_is_uniform_and_bounded():
    counts = np.zeros(1000)
    for seed in range(60):
        r = Reservoir(100, seed)
        for lo in range(0, 1000, 137):
            rows = np.arange(lo, min(lo + 137, 1000), dtype=np.float64)[:, None]
            r.offer(rows)
        s = r.sample()
        assert s.shape == (100, 1) and len(np.unique(s)) == 100
        counts[s[:, 0].astype(int)] += 1
    # each row kept with probability 0.1: 6 expected of 60 draws, early and late alike
    assert abs(counts[:500].mean() - 6) < 1.0 and abs(counts[500:].mean() - 6) < 1.0


@pytest.mark.parametrize("p,k,T", [(90, 40, 5), (12, 30, 6)])  # long and short signals
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_blas_block_kernel_matches_numpy_twin(dtype, p, k, T):
    rng = np.random.default_rng(7)
    D = _dict(rng, k, p, dtype)
    X = rng.standard_normal((700, p)).astype(dtype)
    X[5] = 0.0
    i1, c1, xn = _omp_kernels.omp_blas_compact(X, D, D @ D.T, T, return_norms=True)
    i2, c2 = _omp_kernels.omp_compact_np(X @ D.T, D @ D.T, np.sum(X.astype(np.float64) ** 2, 1), T)
    same = np.all(i1 == i2, axis=1)
    assert same.mean() > 0.98 and np.all(i1[5] == -1)
    np.testing.assert_allclose(c1[same], c2[same], atol=1e-4 if dtype == np.float32 else 1e-10)
    np.testing.assert_allclose(xn, np.sum(X.astype(np.float64) ** 2, 1), rtol=1e-6)
    np.testing.assert_allclose(_omp_kernels.compact_to_dense(i1, c1, k), batch_omp(X, D, T),
                               atol=1e-4 if dtype == np.float32 else 1e-10)


# ------------------------------------------- K-SVD kernels, mini-batches, stopping
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_code_residuals_matches_numpy_twin(dtype):
    X, _ = _planted(11, n=900)
    X = X.astype(dtype)
    X[4] = 0.0
    D = _dict(np.random.default_rng(3), 32, 16)
    i1, c1, n1, R1 = _ksvd_kernels.code_residuals(X, D, 3)
    i2, c2, n2, R2 = _ksvd_kernels.code_residuals_np(X, D, 3)
    same = np.all(i1 == i2, axis=1)
    assert same.mean() > 0.98 and np.all(i1[4] == -1)
    atol = 1e-4 if dtype == np.float32 else 1e-10
    np.testing.assert_allclose(c1[same], c2[same], atol=atol)
    np.testing.assert_allclose(n1, n2, rtol=1e-6)
    assert R1.dtype == dtype
    np.testing.assert_allclose(R1[same], R2[same], atol=atol)
    # R is the residual of the codes the kernel returned (float64 atoms)
    ref = X.astype(np.float64) - _omp_kernels.compact_to_dense(i1, c1.astype(np.float64), 32) @ D
    np.testing.assert_allclose(R1, ref, atol=1e-5 if dtype == np.float32 else 1e-12)


def test_code_residuals_parallel_blocks_are_exact_and_deterministic():
    # enough signals for the multi-threaded path (omp_work above SERIAL_WORK)
    X, _ = _planted(18, n=12000)
    X = X.astype(np.float32)
    D = _dict(np.random.default_rng(8), 32, 16)
    assert _omp_kernels.omp_work(len(X), 16, 32, 3) > _omp_kernels.SERIAL_WORK
    i1, c1, _, R1 = _ksvd_kernels.code_residuals(X, D, 3)
    ref = X.astype(np.float64) - _omp_kernels.compact_to_dense(i1, c1.astype(np.float64), 32) @ D
    np.testing.assert_allclose(R1, ref, atol=1e-5)
    i2, c2, _, R2 = _ksvd_kernels.code_residuals(X, D, 3)
    assert i1.tobytes() == i2.tobytes() and c1.tobytes() == c2.tobytes() and R1.tobytes() == R2.tobytes()
    a, _ = ksvd(X, 32, 3, n_iter=3, random_state=2)
    b, _ = ksvd(X, 32, 3, n_iter=3, random_state=2)
    assert a.tobytes() == b.tobytes()


def test_update_atoms_returns_residual_norms():
    X, _ = _planted(12, n=400)
    D = _dict(np.random.default_rng(4), 32, 16)
    idx, coef, _, R = _ksvd_kernels.code_residuals(X, D, 3)
    order = np.random.default_rng(5).permutation(32)
    D1, c1, D2, c2 = D.copy(), coef.copy(), D.copy(), coef.copy()
    u1, r2 = _ksvd_kernels.update_atoms(R, D1, idx, c1, order)
    u2 = _ksvd_kernels.ksvd_update_atoms_np(X, D2, idx, c2, order)
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_allclose(D1, D2, atol=1e-12)
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    np.testing.assert_allclose(r2, _omp_kernels.residual_sq_norms_np(X, D1, idx, c1), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(R, X - _omp_kernels.compact_to_dense(idx, c1, 32) @ D1, atol=1e-12)


def _exact_ksvd_update(X, D, idx, coef, order):
    """K-SVD atom update by the SVD of E_I (Aharon et al. 2006), numpy."""
    for j in order:
        rows, slots = np.nonzero(idx == j)
        if rows.size == 0:
            continue
        dense = _omp_kernels.compact_to_dense(idx[rows], coef[rows], D.shape[0])
        E = X[rows] - dense @ D + np.outer(coef[rows, slots], D[j])
        U, s, Vt = np.linalg.svd(E, full_matrices=False)
        D[j] = Vt[0]
        coef[rows, slots] = s[0] * U[:, 0]


def test_approximate_update_close_to_exact_svd_update():
    X, _ = _planted(13, n=2000, noise=0.05)
    D0 = _dict(np.random.default_rng(6), 32, 16)
    err = {}
    for name in ("approx", "exact"):
        D = D0.copy()
        rng = np.random.default_rng(7)
        for _ in range(8):
            idx, coef = batch_omp_compact(X, D, 3)
            order = rng.permutation(32)
            if name == "approx":
                _ksvd_kernels.ksvd_update_atoms(X, D, idx, coef, order)
            else:
                _exact_ksvd_update(X, D, idx, coef, order)
            r2 = residual_sq_norms(X, D, idx, coef)
        err[name] = np.sqrt(r2.sum() / np.sum(X**2))
    # one power step per atom instead of an SVD: within 2 % of the exact update's error
    assert err["approx"] <= 1.02 * err["exact"]
    assert err["exact"] < 0.5 and err["approx"] < 0.5


def test_ksvd_subsample_deterministic_and_full_when_large():
    X, _ = _planted(14, n=1200)
    X = X.astype(np.float32)
    a, ea = ksvd(X, 32, 3, n_iter=6, subsample=300, random_state=3)
    b, eb = ksvd(X, 32, 3, n_iter=6, subsample=300, random_state=3)
    c, _ = ksvd(X, 32, 3, n_iter=6, subsample=300, random_state=4)
    assert a.tobytes() == b.tobytes() and ea.tobytes() == eb.tobytes()
    assert not np.array_equal(a, c)
    full, ef = ksvd(X, 32, 3, n_iter=3, random_state=3)
    same, es = ksvd(X, 32, 3, n_iter=3, subsample=len(X), random_state=3)
    assert full.tobytes() == same.tobytes() and ef.tobytes() == es.tobytes()


def test_batches_cover_every_row_once_per_epoch():
    from shmp.sparse.ksvd import _Batches

    b = _Batches(1000, 300, np.random.RandomState(0))
    epoch = np.concatenate([b.next() for _ in range(3)])  # 900 rows, then a new permutation
    assert len(np.unique(epoch)) == 900
    nxt = b.next()
    assert len(nxt) == 300 and len(np.unique(nxt)) == 300 and np.all(np.diff(nxt) > 0)


def test_ksvd_subsample_recovers_planted_dictionary():
    X, D0 = _planted(15, n=6000)
    D, err = ksvd(X, 32, 3, n_iter=60, subsample=1000, random_state=0)
    assert err.shape == (60,)
    recovered = (np.abs(D @ D0.T).max(axis=0) > 0.99).mean()
    assert recovered >= 0.85
    # scored on all signals by the same coder, as good as full-batch K-SVD of equal cost
    Dfull, _ = ksvd(X, 32, 3, n_iter=10, random_state=0)

    def score(Dx):
        idx, coef = batch_omp_compact(X, Dx, 3)
        return np.sqrt(residual_sq_norms(X, Dx, idx, coef).sum() / np.sum(X**2))

    assert score(D) <= 1.05 * score(Dfull)


def test_ksvd_tol_stops_early():
    X, _ = _planted(16, n=1500)
    _, err = ksvd(X, 32, 3, n_iter=50, tol=0.05, random_state=0)
    assert 2 <= err.shape[0] < 50
    # stopped at the first iteration whose relative decrease fell below tol
    dec = (err[:-1] - err[1:]) / err[:-1]
    assert dec[-1] < 0.05 and np.all(dec[:-1] >= 0.05)
    m = KSVD(32, 3, n_iter=50, tol=0.05, random_state=0).fit(X)
    assert m.n_iter_ == m.error_.shape[0] < 50
    _, err_sub = ksvd(X, 32, 3, n_iter=200, subsample=300, tol=0.01, random_state=0)
    assert 10 <= err_sub.shape[0] < 200  # windows of 5 batches
    with pytest.raises(ConfigError):
        ksvd(X, 32, 3, subsample=0)
    with pytest.raises(ConfigError):
        ksvd(X, 32, 3, tol=-1.0)
    with pytest.raises(ConfigError):
        KSVD(32, 3, subsample=2.5).fit(X)


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("K", [7, 75, 128, 150, 200, 1000])
def test_argmax_abs_matches_numpy(dtype, K):
    from numba import njit

    f = njit(lambda a: _omp_kernels._argmax_abs(a))
    rng = np.random.default_rng(K)
    A = rng.standard_normal((60, K)).astype(dtype)
    A[1, :] = 0.0  # all equal: the first index
    A[2, [3, K - 1]] = 50.0  # a tie: the first index
    A[3, K - 1] = -50.0  # the maximum in the tail of the last block
    A[4, [K // 2, K - 1]] = [-60.0, 60.0]  # a tie between a block and the tail
    for a in A:
        best, k = f(a)
        assert k == int(np.argmax(np.abs(a))) and best == np.abs(a).max()


def test_batch_omp_many_atoms_matches_sklearn():
    rng = np.random.default_rng(17)
    D = _dict(rng, 300, 40)  # long correlation vectors: block argmax
    X = rng.standard_normal((200, 40))
    codes = batch_omp(X, D, 6)
    np.testing.assert_allclose(codes, _sklearn_codes(X, D, 6), atol=1e-9)
