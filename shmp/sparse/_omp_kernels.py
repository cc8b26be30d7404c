"""Numba kernels of Batch-OMP, each with a plain numpy twin.

The kernels receive contiguous arrays of one float dtype (float32 or float64)
and do only the loops; :mod:`shmp.sparse.omp` validates input and calls them.
Every ``*_np`` function computes the same thing with numpy/scipy one
signal at a time and is the reference the tests use.

Sparse codes travel in a *compact* form: ``idx`` (n, T) int32 atom indices in
the order OMP selected them (``-1`` pads unused slots) and ``coef`` (n, T) of
the signal dtype.

:func:`omp_block`, :func:`sq_norm`, :func:`compact_setup`,
:func:`block_rows`, :func:`omp_work` and :func:`run_kernel` are the building
blocks of a fused Batch-OMP kernel; other stages reach them through the
public :mod:`shmp.sparse.fused`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange, types
from numba.extending import overload
from scipy.linalg import solve_triangular

from shmp.core.runtime import blas_single_thread

__all__ = [
    "SERIAL_WORK",
    "block_rows",
    "compact_setup",
    "compact_to_dense",
    "omp_blas_compact",
    "omp_block",
    "omp_compact_np",
    "omp_work",
    "residual_entry",
    "residual_sq_norms",
    "residual_sq_norms_np",
    "run_kernel",
    "sq_norm",
]


def _eps(dtype):
    return float(np.finfo(dtype).eps)


# --------------------------------------------------------------------------- OMP
#: below this many multiply-adds a call runs on one thread: waking the numba
#: thread pool (and waiting for it at the barrier on a loaded machine) costs
#: more than it saves
SERIAL_WORK = 4_000_000


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _argmax_abs_chains(a):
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


def _abs_bits(a):
    """The bits of ``a`` as signed integers of its width, and the mask that clears the sign."""
    raise NotImplementedError  # numba only (see the overload below)


@overload(_abs_bits, inline="always")
def _abs_bits_ov(a):
    if a.dtype == types.float32:
        return lambda a: (a.view(np.int32), np.int32(0x7FFFFFFF))
    if a.dtype == types.float64:
        return lambda a: (a.view(np.int64), np.int64(0x7FFFFFFFFFFFFFFF))
    return None


#: elements per block of :func:`_argmax_abs_blocked`
_ARGMAX_BLOCK = 64


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _argmax_abs_blocked(a):
    """(max |a_k|, first k attaining it), by block maxima of the magnitudes' bits.

    For finite floats, ``|a|`` orders as its bit pattern with the sign bit
    cleared, read as an integer; the integer maximum of each block of
    :data:`_ARGMAX_BLOCK` elements is a SIMD reduction, and only the
    winning block (the first one holding the maximum) is searched for the
    index.
    """
    b, mask = _abs_bits(a)
    K = b.shape[0]
    nb = K // _ARGMAX_BLOCK
    best = b[0] & mask
    blk_best = 0
    for blk in range(nb):
        base = blk * _ARGMAX_BLOCK
        m = b[base] & mask
        for t in range(_ARGMAX_BLOCK):
            v = b[base + t] & mask
            m = v if v > m else m  # noqa: FURB136 (max() widens int32 lanes to int64)
        if m > best:
            best = m
            blk_best = blk
    k = blk_best * _ARGMAX_BLOCK
    for j in range(nb * _ARGMAX_BLOCK, K):
        v = b[j] & mask
        if v > best:  # tail beats every block: strictly larger, so ties keep the earlier index
            best = v
            k = j
    while (b[k] & mask) != best:
        k += 1
    return abs(a[k]), k


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _argmax_abs(a):
    """(max |a_k|, first k attaining it): chains for short vectors, block maxima for long ones."""
    if a.shape[0] >= 2 * _ARGMAX_BLOCK:
        return _argmax_abs_blocked(a)
    return _argmax_abs_chains(a)


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _omp_one(a0, G, xnorm2, T, tol, eps, piv_tol, alpha, W, Lc, L, invd, rhs, gamma, I,
             idx_out, coef_out):
    """Batch-OMP for one signal (Rubinstein et al. 2008, Algorithm 3).

    ``a0`` (K,) correlations of the signal with the atoms, ``G`` (K, K) the
    Gram matrix, ``xnorm2`` the signal's squared norm (float64), ``T`` the
    sparsity, ``tol`` a squared-residual tolerance (< 0: none), ``eps`` and
    ``piv_tol`` the stopping thresholds of :func:`compact_setup`;
    ``alpha .. I`` are the per-thread buffers of :func:`_workspace`. The
    code is written to ``idx_out`` / ``coef_out`` (T,) (``-1`` / 0 padded);
    returns the number of atoms chosen.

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
def omp_block(X, xn, DT, G, lo, hi, T, tol, eps, piv_tol, idx_out, coef_out):
    """Batch-OMP of a block of signals on one thread: one BLAS product, then each signal.

    ``X`` (hi - lo, p): the block's signals; ``xn`` (hi - lo,): their squared
    norms (float64, :func:`sq_norm`); ``DT`` (p, K) = ``D.T`` C-contiguous;
    ``G`` (K, K) the Gram matrix; ``T``, ``eps``, ``piv_tol`` as
    :func:`compact_setup` returns them; ``tol`` a squared-residual tolerance
    (< 0: none). The correlations ``X D^T`` are computed by ``np.dot`` into a
    block buffer (so BLAS must be held to one thread meanwhile) and coded
    while in cache; the codes go to rows ``lo .. hi - 1`` of ``idx_out`` /
    ``coef_out`` (the compact form, ``-1`` / 0 padded).
    """
    K = G.shape[0]
    A = np.empty((hi - lo, K), dtype=X.dtype)
    np.dot(X, DT, A)
    alpha, W, Lc, L, invd, rhs, gamma, I = _workspace(K, T, X.dtype)
    for i in range(lo, hi):
        _omp_one(A[i - lo], G, xn[i - lo], T, tol, eps, piv_tol, alpha, W, Lc, L, invd, rhs, gamma,
                 I, idx_out[i], coef_out[i])


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def sq_norm(x):
    """``||x||^2`` in float64."""
    s = 0.0
    for f in range(x.shape[0]):
        s += float(x[f]) * float(x[f])
    return s


def omp_work(n_signals, n_features, n_atoms, n_nonzero):
    """Rough multiply-add count of coding ``n_signals`` (chooses serial/parallel)."""
    return n_signals * (n_features * n_atoms + n_nonzero * (n_nonzero + 4) * n_atoms)


def run_kernel(kernel, work, *args):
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


def compact_setup(n, n_nonzero, dtype, piv_tol):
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


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _omp_blas_par(X, DT, G, T, tol, eps, piv_tol, B, xnorm2, idx_out, coef_out):
    """Batch-OMP by blocks of ``B`` signals: one (single-threaded) BLAS product each.

    Each block's correlations ``X_b D^T`` are computed into a block-local
    buffer by ``np.dot`` (BLAS sgemm/dgemm) and coded while still in cache;
    the blocks run on the numba threads, so the BLAS library must be held to
    one thread of its own meanwhile (see :func:`blas_single_thread`).
    """
    n_sig = X.shape[0]
    for b in prange((n_sig + B - 1) // B):
        lo = b * B
        hi = min(n_sig, lo + B)
        for i in range(lo, hi):
            xnorm2[i] = sq_norm(X[i])
        omp_block(X[lo:hi], xnorm2[lo:hi], DT, G, lo, hi, T, tol, eps, piv_tol, idx_out, coef_out)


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

    The correlations ``alpha0 = X D^T`` are never all held: blocks of
    signals are correlated and coded on the numba threads, BLAS held to one
    thread (:func:`omp_compact_np` computes the same codes from the whole
    ``alpha0``, to the rounding of the products). With ``return_norms`` also returns the squared row norms
    (float64).
    """
    n, p = X.shape
    T, eps, piv_tol, idx, coef = compact_setup(n, n_nonzero, X.dtype, piv_tol)
    xnorm2 = np.zeros(n, dtype=np.float64)
    if n and T:
        with blas_single_thread():
            run_kernel(_omp_blas_par, omp_work(n, p, D.shape[0], T), X, np.ascontiguousarray(D.T),
                       G, T, -1.0 if tol is None else float(tol), eps, piv_tol,
                       block_rows(n, D.shape[0], X.itemsize), xnorm2, idx, coef)
    return (idx, coef, xnorm2) if return_norms else (idx, coef)


def omp_compact_np(alpha0, G, xnorm2, n_nonzero, tol=None, piv_tol=None):
    """Plain numpy/scipy twin of :func:`_omp_one` (as run by :func:`omp_blas_compact`).

    Batch-OMP from the correlations ``alpha0 = X D^T`` (n, K), the Gram
    ``G = D D^T`` and the squared signal norms ``xnorm2``, one signal at a
    time; returns ``(idx, coef)`` in the compact form.

    Same stopping rules; the Cholesky factor is rebuilt from scratch with
    ``numpy.linalg.cholesky`` and the coefficients solved with scipy's
    triangular solver, so it shares no arithmetic code with the kernel.
    """
    n = alpha0.shape[0]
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
def residual_entry(X, D, idx, coef, i, f):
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
            r = residual_entry(X, D, idx, coef, i, f)
            s += r * r
        out[i] = s


def residual_sq_norms(X, D, idx, coef):
    """Squared residual norms ||x_i - sum_t coef_it d_idx_it||^2 (float64)."""
    out = np.empty(X.shape[0], dtype=np.float64)
    if X.shape[0]:
        _residual_sq_norms_nb(X, D, idx, coef, out)
    return out


def residual_sq_norms_np(X, D, idx, coef):
    """Numpy twin of :func:`residual_sq_norms`."""
    dense = np.zeros((X.shape[0], D.shape[0]))
    rows = np.repeat(np.arange(X.shape[0]), idx.shape[1])
    keep = idx.ravel() >= 0
    np.add.at(dense, (rows[keep], idx.ravel()[keep]), coef.ravel()[keep].astype(np.float64))
    R = X.astype(np.float64) - dense @ D.astype(np.float64)
    return np.einsum("ij,ij->i", R, R)
