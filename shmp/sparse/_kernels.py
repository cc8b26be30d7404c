"""Numba kernels of Batch-OMP and K-SVD, each with a plain numpy twin.

The kernels receive contiguous arrays of one float dtype (float32 or float64)
and do only the loops; the public functions in :mod:`shmp.sparse.omp` and
:mod:`shmp.sparse.ksvd` validate input and call them. Every ``*_numpy``
function computes the same thing with numpy/scipy one signal at a time and is
the reference the tests use.

Sparse codes travel in a *compact* form: ``idx`` (n, T) int32 atom indices in
the order OMP selected them (``-1`` pads unused slots) and ``coef`` (n, T) of
the signal dtype.
"""

from __future__ import annotations

from contextlib import contextmanager

import numba
import numpy as np
from numba import njit, prange
from scipy.linalg import solve_triangular

__all__ = [
    "omp_gram_compact",
    "omp_gram_compact_numpy",
    "omp_direct_compact",
    "omp_blas_compact",
    "blas_single_thread",
    "compact_to_dense",
    "residual_sq_norms",
    "residual_sq_norms_numpy",
    "ksvd_update_atoms",
    "ksvd_update_atoms_numpy",
]


def _eps(dtype):
    return float(np.finfo(dtype).eps)


# --------------------------------------------------------------------------- OMP
#: below this many multiply-adds a call runs on one thread: waking the numba
#: thread pool (and waiting for it at the barrier on a loaded machine) costs
#: more than it saves
SERIAL_WORK = 4_000_000
#: signals per block of the parallel loops (blocks are handed out dynamically)
_BLOCK = 256


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _argmax_abs(a):
    """(max |a_k|, first k attaining it), by four independent chains."""
    K = a.shape[0]
    b0 = abs(a[0])
    b1 = b0
    b2 = b0
    b3 = b0
    i0 = 0
    i1 = 0
    i2 = 0
    i3 = 0
    k = 1
    while k + 4 <= K:
        v0 = abs(a[k])
        v1 = abs(a[k + 1])
        v2 = abs(a[k + 2])
        v3 = abs(a[k + 3])
        if v0 > b0:
            b0 = v0
            i0 = k
        if v1 > b1:
            b1 = v1
            i1 = k + 1
        if v2 > b2:
            b2 = v2
            i2 = k + 2
        if v3 > b3:
            b3 = v3
            i3 = k + 3
        k += 4
    while k < K:
        v0 = abs(a[k])
        if v0 > b0:
            b0 = v0
            i0 = k
        k += 1
    # merge: largest value, ties to the smallest index
    if b1 > b0 or (b1 == b0 and i1 < i0):
        b0 = b1
        i0 = i1
    if b2 > b0 or (b2 == b0 and i2 < i0):
        b0 = b2
        i0 = i2
    if b3 > b0 or (b3 == b0 and i3 < i0):
        b0 = b3
        i0 = i3
    return b0, i0


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _omp_one(a0, G, xnorm2, T, tol, eps, piv_tol, alpha, W, Lc, L, invd, rhs, gamma, I,
             idx_out, coef_out):
    """Batch-OMP for one signal (Rubinstein et al. 2008, Algorithm 3).

    ``a0`` = D x (the correlations), ``G`` = D D^T. No residual vector is
    formed. With ``L`` the Cholesky factor of ``G_II`` (grown one row per
    atom), ``u = L^-1 alpha0_I`` (grown one entry per atom) and
    ``W = G_:I L^-T`` (grown one row per atom), the correlations of the
    residual are ``alpha = alpha0 - W u``: each new atom costs one row of
    ``W`` and one rank-1 update of ``alpha``; the coefficients
    ``gamma = L^-T u`` are solved once at the end (and per step only when a
    residual tolerance asks for ``||x||^2 - gamma . alpha0_I``).
    """
    K = a0.shape[0]
    for k in range(K):
        alpha[k] = a0[k]
    n = 0
    thr = eps * xnorm2
    if tol >= 0.0 and xnorm2 <= tol:
        T = 0
    while n < T:
        # atom selection: largest |correlation| (selected atoms hold alpha = 0)
        best, lam = _argmax_abs(alpha)
        if not float(best) * float(best) > thr:
            break  # residual ~ 0 (or zero signal)
        dup = False
        for j in range(n):
            if I[j] == lam:
                dup = True
        if dup:
            break
        # progressive Cholesky: solve L w = G[I, lam], pivot = G[lam,lam] - |w|^2
        glam = G[lam]
        w2 = 0.0
        for j in range(n):
            s = float(glam[I[j]])
            for m in range(j):
                s -= L[j, m] * L[n, m]
            s *= invd[j]
            L[n, j] = s
            w2 += s * s
        gll = float(glam[lam])
        piv = gll - w2
        if not piv > piv_tol * gll:
            break  # new atom linearly dependent on the selected ones
        d = np.sqrt(piv)
        L[n, n] = d
        invd[n] = 1.0 / d
        s = float(a0[lam])
        for m in range(n):
            s -= L[n, m] * rhs[m]
        rhs[n] = s * invd[n]
        I[n] = lam
        n += 1
        if n == T:
            break
        if tol >= 0.0:
            for j in range(n - 1, -1, -1):
                s = rhs[j]
                for m in range(j + 1, n):
                    s -= L[m, j] * gamma[m]
                gamma[j] = s * invd[j]
            res2 = xnorm2
            for j in range(n):
                res2 -= gamma[j] * float(a0[I[j]])
            if res2 <= tol:
                break
        # new row of W and rank-1 update of the correlations, in the signal
        # dtype (Lc holds the float64 scalars cast to it)
        r = n - 1
        for j in range(r):
            Lc[j] = L[r, j]
        Lc[r] = invd[r]
        Lc[r + 1] = rhs[r]
        sc = Lc[r]
        u = Lc[r + 1]
        wr = W[r]
        for k in range(K):
            wr[k] = glam[k]
        for j in range(r):
            c = Lc[j]
            wj = W[j]
            for k in range(K):
                wr[k] -= c * wj[k]
        for k in range(K):
            v = wr[k] * sc
            wr[k] = v
            alpha[k] -= u * v
        for j in range(n):
            alpha[I[j]] = 0.0
    # gamma = L^-T u
    for j in range(n - 1, -1, -1):
        s = rhs[j]
        for m in range(j + 1, n):
            s -= L[m, j] * gamma[m]
        gamma[j] = s * invd[j]
    for j in range(n):
        idx_out[j] = I[j]
        coef_out[j] = gamma[j]
    for j in range(n, idx_out.shape[0]):
        idx_out[j] = -1
        coef_out[j] = 0.0
    return n


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _workspace(K, T, dtype):
    """Per-thread buffers of :func:`_omp_one`."""
    alpha = np.empty(K, dtype=dtype)
    W = np.empty((max(T, 1), K), dtype=dtype)
    Lc = np.empty(max(T, 1) + 2, dtype=dtype)
    L = np.zeros((max(T, 1), max(T, 1)), dtype=np.float64)
    invd = np.zeros(max(T, 1), dtype=np.float64)
    rhs = np.zeros(max(T, 1), dtype=np.float64)
    gamma = np.zeros(max(T, 1), dtype=np.float64)
    I = np.full(max(T, 1), -1, dtype=np.int32)
    return alpha, W, Lc, L, invd, rhs, gamma, I


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _correlate(x, DT, a0):
    """a0 = D x and ||x||^2 (float64) for one short signal; DT is (p, Kp), Kp >= K."""
    Kp = DT.shape[1]
    for k in range(Kp):
        a0[k] = 0.0
    xn = 0.0
    for f in range(x.shape[0]):
        v = x[f]
        xn += float(v) * float(v)
        row = DT[f]
        for k in range(Kp):
            a0[k] += v * row[k]
    return xn


def padded_dt(D):
    """``D.T`` as a C-contiguous (p, Kp) array, Kp = K rounded up to 8 (zero columns)."""
    K, p = D.shape
    DT = np.zeros((p, -(-K // 8) * 8), dtype=D.dtype)
    DT[:, :K] = D.T
    return DT


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _sq_norm(x):
    s = 0.0
    for f in range(x.shape[0]):
        s += float(x[f]) * float(x[f])
    return s


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _gram_block(lo, hi, alpha0, X, G, xnorm2, T, tol, eps, piv_tol, idx_out, coef_out):
    alpha, W, Lc, L, invd, rhs, gamma, I = _workspace(alpha0.shape[1], T, alpha0.dtype)
    for i in range(lo, hi):
        if X.shape[0]:
            xnorm2[i] = _sq_norm(X[i])
        _omp_one(alpha0[i], G, xnorm2[i], T, tol, eps, piv_tol, alpha, W, Lc, L, invd,
                 rhs, gamma, I, idx_out[i], coef_out[i])


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _omp_gram_compact_par(alpha0, X, G, xnorm2, T, tol, eps, piv_tol, idx_out, coef_out):
    n_sig = alpha0.shape[0]
    for b in prange((n_sig + _BLOCK - 1) // _BLOCK):
        _gram_block(b * _BLOCK, min(n_sig, (b + 1) * _BLOCK), alpha0, X, G, xnorm2, T, tol,
                    eps, piv_tol, idx_out, coef_out)


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _direct_block(lo, hi, X, DT, G, T, tol, eps, piv_tol, xnorm2, idx_out, coef_out):
    K = G.shape[0]
    a0p = np.zeros(DT.shape[1], dtype=X.dtype)
    a0 = a0p[:K]
    alpha, W, Lc, L, invd, rhs, gamma, I = _workspace(K, T, X.dtype)
    for i in range(lo, hi):
        xn = _correlate(X[i], DT, a0p)
        xnorm2[i] = xn
        _omp_one(a0, G, xn, T, tol, eps, piv_tol, alpha, W, Lc, L, invd, rhs, gamma, I,
                 idx_out[i], coef_out[i])


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _omp_direct_compact_par(X, DT, G, T, tol, eps, piv_tol, xnorm2, idx_out, coef_out):
    """Batch-OMP computing alpha0 = D x and ||x||^2 in the kernel (small n_features).

    For short signals (layer-1 patches, 25-75 values) the product X D^T is
    memory-bound; computing each signal's correlations just before coding it
    keeps them in cache and avoids writing and re-reading an (n, K) array.
    """
    n_sig = X.shape[0]
    for b in prange((n_sig + _BLOCK - 1) // _BLOCK):
        _direct_block(b * _BLOCK, min(n_sig, (b + 1) * _BLOCK), X, DT, G, T, tol, eps, piv_tol,
                      xnorm2, idx_out, coef_out)


def omp_work(n_signals, n_features, n_atoms, n_nonzero):
    """Rough multiply-add count of coding ``n_signals`` (chooses serial/parallel)."""
    return n_signals * (n_features * n_atoms + n_nonzero * (n_nonzero + 4) * n_atoms)


def _run(kernel, work, *args):
    """Run a parallel kernel, on one thread when ``work`` is small.

    (A parfor kernel on one thread beats a plain serial one: its outlined
    loop body gets no-alias arguments.) Blocks are handed out dynamically so a
    thread slowed by other load does not hold the others back.
    """
    if work < SERIAL_WORK:
        old = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            kernel(*args)
        finally:
            numba.set_num_threads(old)
    else:
        with numba.parallel_chunksize(1):
            kernel(*args)


def _compact_setup(n, n_nonzero, dtype, piv_tol):
    """``(T, eps, piv_tol, idx, coef)`` of the compact drivers.

    ``idx`` (n, T) int32 and ``coef`` (n, T) of ``dtype`` are left
    uninitialised for the kernels to fill, or already hold the empty codes
    (-1, 0) when there is nothing to code (``n == 0`` or ``T == 0``).
    """
    T = int(n_nonzero)
    eps = _eps(dtype)
    piv_tol = 100.0 * eps if piv_tol is None else float(piv_tol)
    idx = np.empty((n, T), dtype=np.int32)
    coef = np.empty((n, T), dtype=dtype)
    if n == 0 or T == 0:
        idx.fill(-1)
        coef.fill(0)
    return T, eps, piv_tol, idx, coef


def omp_direct_compact(X, D, G, n_nonzero, tol=None, piv_tol=None, return_norms=False):
    """Batch-OMP of the rows of ``X`` on ``D`` (correlations formed in the kernel).

    Same result as ``omp_gram_compact(X @ D.T, G, ||X||^2, ...)``; meant for
    signals of a few dozen features. With ``return_norms`` also returns the
    squared norms of the rows (float64), computed on the way.
    """
    n, p = X.shape
    T, eps, piv_tol, idx, coef = _compact_setup(n, n_nonzero, X.dtype, piv_tol)
    xnorm2 = np.zeros(n, dtype=np.float64)
    if n and T:
        _run(_omp_direct_compact_par, omp_work(n, p, D.shape[0], T),
             X, padded_dt(D), G, T, -1.0 if tol is None else float(tol), eps,
             piv_tol, xnorm2, idx, coef)
    return (idx, coef, xnorm2) if return_norms else (idx, coef)


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _omp_blas_par(X, DT, G, T, tol, eps, piv_tol, B, xnorm2, idx_out, coef_out):
    """Batch-OMP by blocks of ``B`` signals: one (single-threaded) BLAS product each.

    Each block's correlations ``X_b D^T`` are computed into a block-local
    buffer by ``np.dot`` (BLAS sgemm/dgemm) and coded while still in cache;
    the blocks run on the numba threads, so the BLAS library must be held to
    one thread of its own meanwhile (see :func:`blas_single_thread`).
    """
    n_sig = X.shape[0]
    K = G.shape[0]
    for b in prange((n_sig + B - 1) // B):
        lo = b * B
        hi = min(n_sig, lo + B)
        A = np.empty((hi - lo, K), dtype=X.dtype)
        np.dot(X[lo:hi], DT, A)
        alpha, W, Lc, L, invd, rhs, gamma, I = _workspace(K, T, X.dtype)
        for i in range(lo, hi):
            xn = _sq_norm(X[i])
            xnorm2[i] = xn
            _omp_one(A[i - lo], G, xn, T, tol, eps, piv_tol, alpha, W, Lc, L, invd, rhs, gamma,
                     I, idx_out[i], coef_out[i])


_BLAS_CONTROLLER = None


@contextmanager
def blas_single_thread():
    """Hold the BLAS libraries to one thread each (threadpoolctl) inside the block."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        from scipy.linalg.blas import sgemm
        from threadpoolctl import ThreadpoolController

        # OpenBLAS runs single-threaded products about 2x slower until it has
        # run one threaded product (its buffers and thread server start then):
        # do one in numpy's BLAS and one in scipy's (numba's np.dot uses it).
        a = np.ones((256, 256), dtype=np.float32)
        a @ a
        sgemm(1.0, a, a)
        _BLAS_CONTROLLER = ThreadpoolController()
    with _BLAS_CONTROLLER.limit(limits=1, user_api="blas"):
        yield


def block_rows(n_signals, n_atoms, itemsize=4):
    """Signals per block of the BLAS-block kernels.

    About 8 MB of correlations per block (large blocks keep the per-thread
    BLAS product efficient), 256 to 4096 rows, and at least four blocks per
    thread where the signals allow it (dynamic load balance).
    """
    B = (8 << 20) // max(1, n_atoms * itemsize)
    B = min(B, -(-n_signals // (4 * numba.get_num_threads())))
    return int(min(4096, max(256, B)))


def omp_blas_compact(X, D, G, n_nonzero, tol=None, piv_tol=None, return_norms=False):
    """Batch-OMP of the rows of ``X`` on ``D``, correlations by one BLAS product per block.

    Same result as ``omp_gram_compact(X @ D.T, G, ||X||^2, ...)`` (to the
    rounding of the products) without ever holding all the correlations:
    blocks of signals are correlated and coded on the numba threads, BLAS held
    to one thread. With ``return_norms`` also returns the squared row norms
    (float64).
    """
    n, p = X.shape
    T, eps, piv_tol, idx, coef = _compact_setup(n, n_nonzero, X.dtype, piv_tol)
    xnorm2 = np.zeros(n, dtype=np.float64)
    if n and T:
        with blas_single_thread():
            _run(_omp_blas_par, omp_work(n, p, D.shape[0], T), X, np.ascontiguousarray(D.T), G,
                 T, -1.0 if tol is None else float(tol), eps, piv_tol,
                 block_rows(n, D.shape[0], X.itemsize), xnorm2, idx, coef)
    return (idx, coef, xnorm2) if return_norms else (idx, coef)


def omp_gram_compact(alpha0, G, xnorm2, n_nonzero, tol=None, piv_tol=None, X=None):
    """Batch-OMP from correlations ``alpha0 = X D^T`` and Gram ``G = D D^T``.

    Parameters
    ----------
    alpha0 : ndarray (n, K), float32 or float64, C-contiguous
    G : ndarray (K, K), same dtype
    xnorm2 : ndarray (n,) float64, squared norms of the signals (with ``X``
        given: an output array the kernel fills with them)
    n_nonzero : int, at most this many atoms per signal (T)
    tol : float or None, stop once the squared residual norm is <= tol
    piv_tol : float or None, relative Cholesky pivot under which a new atom
        counts as linearly dependent (default ``100 * eps`` of the dtype)
    X : ndarray (n, p), optional, the signals: their squared norms are then
        computed in the kernel into ``xnorm2``

    Returns
    -------
    idx : ndarray (n, T) int32, selected atoms in selection order, -1 padded
    coef : ndarray (n, T) of the dtype of ``alpha0``
    """
    n, K = alpha0.shape
    T, eps, piv_tol, idx, coef = _compact_setup(n, n_nonzero, alpha0.dtype, piv_tol)
    if n == 0 or T == 0:
        return idx, coef
    if X is None:
        Xa = np.empty((0, 1), dtype=alpha0.dtype)
        xnorm2 = np.ascontiguousarray(xnorm2, dtype=np.float64)
    else:
        Xa = X
    _run(_omp_gram_compact_par, omp_work(n, 0, K, T),
         alpha0, Xa, G, xnorm2, T, -1.0 if tol is None else float(tol), eps, piv_tol, idx, coef)
    return idx, coef


def omp_gram_compact_numpy(alpha0, G, xnorm2, n_nonzero, tol=None, piv_tol=None):
    """Plain numpy/scipy twin of :func:`omp_gram_compact` (one signal at a time).

    Same stopping rules; the Cholesky factor is rebuilt from scratch with
    ``numpy.linalg.cholesky`` and the coefficients solved with scipy's
    triangular solver, so it shares no arithmetic code with the kernel.
    """
    n, K = alpha0.shape
    T = int(n_nonzero)
    eps = _eps(alpha0.dtype)
    piv_tol = 100.0 * eps if piv_tol is None else float(piv_tol)
    idx = np.full((n, T), -1, dtype=np.int32)
    coef = np.zeros((n, T), dtype=alpha0.dtype)
    G64 = G.astype(np.float64)
    for i in range(n):
        a0 = alpha0[i].astype(np.float64)
        alpha = a0.copy()
        sel: list[int] = []
        gamma = np.zeros(0)
        while len(sel) < T:
            if tol is not None and xnorm2[i] - gamma @ a0[sel] <= tol:
                break
            masked = np.abs(alpha)
            masked[sel] = -1.0
            lam = int(np.argmax(masked))
            if masked[lam] ** 2 <= eps * xnorm2[i]:
                break
            trial = sel + [lam]
            Gs = G64[np.ix_(trial, trial)]
            if len(sel):
                w = solve_triangular(np.linalg.cholesky(G64[np.ix_(sel, sel)]),
                                     G64[sel, lam], lower=True)
                if G64[lam, lam] - w @ w <= piv_tol * G64[lam, lam]:
                    break
            Lc = np.linalg.cholesky(Gs)
            gamma = solve_triangular(Lc.T, solve_triangular(Lc, a0[trial], lower=True))
            sel = trial
            alpha = a0 - G64[:, sel] @ gamma
        idx[i, : len(sel)] = sel
        coef[i, : len(sel)] = gamma
    return idx, coef


@njit(cache=True, parallel=True)
def _compact_to_dense_nb(idx, coef, out):
    for i in prange(idx.shape[0]):
        for t in range(idx.shape[1]):
            k = idx[i, t]
            if k >= 0:
                out[i, k] = coef[i, t]


def compact_to_dense(idx, coef, n_atoms):
    """Scatter compact codes into a dense (n, n_atoms) array."""
    out = np.zeros((idx.shape[0], n_atoms), dtype=coef.dtype)
    if idx.size:
        _compact_to_dense_nb(idx, coef, out)
    return out


# ------------------------------------------------------------------- residuals
@njit(cache=True, inline="always")
def _residual_entry(X, D, idx, coef, i, f):
    """``x_if - sum_t coef_it D[idx_it, f]`` in float64 (compact code, -1 padded)."""
    r = float(X[i, f])
    for t in range(idx.shape[1]):
        k = idx[i, t]
        if k >= 0:
            r -= float(coef[i, t]) * float(D[k, f])
    return r


@njit(cache=True, parallel=True)
def _residual_sq_norms_nb(X, D, idx, coef, out):
    n, p = X.shape
    for i in prange(n):
        s = 0.0
        for f in range(p):
            r = _residual_entry(X, D, idx, coef, i, f)
            s += r * r
        out[i] = s


def residual_sq_norms(X, D, idx, coef):
    """Squared residual norms ||x_i - sum_t coef_it d_idx_it||^2 (float64)."""
    out = np.empty(X.shape[0], dtype=np.float64)
    if X.shape[0]:
        _residual_sq_norms_nb(X, D, idx, coef, out)
    return out


def residual_sq_norms_numpy(X, D, idx, coef):
    """Numpy twin of :func:`residual_sq_norms`."""
    dense = np.zeros((X.shape[0], D.shape[0]))
    rows = np.repeat(np.arange(X.shape[0]), idx.shape[1])
    keep = idx.ravel() >= 0
    np.add.at(dense, (rows[keep], idx.ravel()[keep]), coef.ravel()[keep].astype(np.float64))
    R = X.astype(np.float64) - dense @ D.astype(np.float64)
    return np.einsum("ij,ij->i", R, R)


# ------------------------------------------------------------- K-SVD atom update
@njit(cache=True, parallel=True, fastmath=True)
def _residuals_nb(X, D, idx, coef, R):
    """R = X - Gamma D, row by row (float64 arithmetic, stored in R's dtype)."""
    n, p = X.shape
    for i in prange(n):
        for f in range(p):
            R[i, f] = _residual_entry(X, D, idx, coef, i, f)


@njit(cache=True, parallel=True, fastmath=True)
def _row_sq_norms_nb(R, out):
    for i in prange(R.shape[0]):
        s = 0.0
        for f in range(R.shape[1]):
            s += float(R[i, f]) * float(R[i, f])
        out[i] = s


@njit(cache=True, fastmath=True)
def _ksvd_update_atoms_nb(R, D, coef, order, starts, users, slots, unused):
    """Approximate K-SVD dictionary update, atoms in sequence (Gauss-Seidel).

    For atom j with users I and coefficients g (Rubinstein et al. 2008,
    Algorithm 5):  d = E_I^T g / ||E_I^T g||,  g = E_I d, with
    E_I = X_I - Gamma_I D + g d_j^T = R_I + g d_j^T read off the residual
    matrix R = X - Gamma D, which is then updated to R_I = E_I - g d^T: each
    user costs O(n_features) instead of O(T n_features).
    """
    p = D.shape[1]
    d = np.empty(p, dtype=np.float64)
    dj = np.empty(p, dtype=np.float64)
    e = np.empty(p, dtype=np.float64)
    n_unused = 0
    for oj in range(order.shape[0]):
        j = order[oj]
        lo = starts[j]
        hi = starts[j + 1]
        if hi == lo:
            unused[n_unused] = j
            n_unused += 1
            continue
        for f in range(p):
            d[f] = 0.0
            dj[f] = D[j, f]
        # pass 1: d = sum_i g_i e_i with e_i = r_i + g_i d_j
        for u in range(lo, hi):
            i = users[u]
            g = float(coef[i, slots[u]])
            for f in range(p):
                d[f] += g * (R[i, f] + g * dj[f])
        nrm = 0.0
        for f in range(p):
            nrm += d[f] * d[f]
        nrm = np.sqrt(nrm)
        if nrm <= 0.0:
            unused[n_unused] = j
            n_unused += 1
            continue
        for f in range(p):
            d[f] /= nrm
            D[j, f] = d[f]
        # pass 2: g_i = e_i . d, then r_i = e_i - g_i d
        for u in range(lo, hi):
            i = users[u]
            g = float(coef[i, slots[u]])
            s = 0.0
            for f in range(p):
                e[f] = R[i, f] + g * dj[f]
                s += e[f] * d[f]
            for f in range(p):
                R[i, f] = e[f] - s * d[f]
            coef[i, slots[u]] = s
    return n_unused


@njit(cache=True)
def _atom_users_nb(idx, starts, users, slots):
    n, T = idx.shape
    fill = starts[:-1].copy()
    for i in range(n):  # rows in order: each atom's users come out sorted (stable)
        for t in range(T):
            k = idx[i, t]
            if k >= 0:
                u = fill[k]
                users[u] = i
                slots[u] = t
                fill[k] = u + 1


def _atom_users(idx, n_atoms):
    """CSR lists of the signals using each atom: (starts, users, slots), by a counting sort."""
    flat = idx.ravel()
    counts = np.bincount(flat[flat >= 0], minlength=n_atoms)
    starts = np.zeros(n_atoms + 1, dtype=np.int64)
    np.cumsum(counts, out=starts[1:])
    users = np.empty(starts[-1], dtype=np.int64)
    slots = np.empty(starts[-1], dtype=np.int64)
    _atom_users_nb(np.ascontiguousarray(idx), starts, users, slots)
    return starts, users, slots


def ksvd_update_atoms(X, D, idx, coef, order, return_r2=False):
    """Update ``D`` (float64, in place) and ``coef`` (in place) atom by atom.

    Returns the array of atoms that had no user (or a zero update), in the
    order visited; they are left unchanged for the caller to replace. With
    ``return_r2`` also the squared residual norms ``||x_i - gamma_i D||^2``
    (float64) after the update. The residual matrix (n, n_features), in the
    dtype of X, is held during the call.
    """
    starts, users, slots = _atom_users(idx, D.shape[0])
    unused = np.empty(D.shape[0], dtype=np.int64)
    R = np.empty(X.shape, dtype=X.dtype)
    _residuals_nb(X, D, idx, coef, R)
    k = _ksvd_update_atoms_nb(R, D, coef, np.ascontiguousarray(order, dtype=np.int64),
                              starts, users, slots, unused)
    unused = unused[:k].copy()
    if not return_r2:
        return unused
    r2 = np.empty(X.shape[0], dtype=np.float64)
    _row_sq_norms_nb(R, r2)
    return unused, r2


def ksvd_update_atoms_numpy(X, D, idx, coef, order):
    """Numpy twin of :func:`ksvd_update_atoms`: forms E_I explicitly."""
    unused = []
    X64 = X.astype(np.float64)
    for j in order:
        rows, slots = np.nonzero(idx == j)
        if rows.size == 0:
            unused.append(j)
            continue
        dense = np.zeros((rows.size, D.shape[0]))
        for t in range(idx.shape[1]):
            k = idx[rows, t]
            ok = k >= 0
            dense[np.nonzero(ok)[0], k[ok]] += coef[rows[ok], t]
        g = coef[rows, slots].astype(np.float64)
        E = X64[rows] - dense @ D + np.outer(g, D[j])
        d = E.T @ g
        nrm = np.linalg.norm(d)
        if nrm <= 0:
            unused.append(j)
            continue
        D[j] = d / nrm
        coef[rows, slots] = E @ D[j]
    return np.asarray(unused, dtype=np.int64)
