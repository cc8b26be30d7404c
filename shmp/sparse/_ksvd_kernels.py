"""Numba kernels of the K-SVD atom update, each with a plain numpy twin.

The two steps of one K-SVD iteration (Rubinstein, Zibulevsky and Elad
2008), on the compact codes of :mod:`shmp.sparse._omp_kernels` (``idx``,
``coef`` of shape (n, T), ``-1`` padded); :mod:`shmp.sparse.ksvd` calls
them:

* :func:`code_residuals`: Batch-OMP of every signal and the residual
  ``R = X - Gamma D`` in the same pass (twin :func:`code_residuals_np`);
* :func:`update_atoms`: the approximate K-SVD dictionary update (Algorithm
  5) on R, atom after atom (twin :func:`ksvd_update_atoms_np`, through
  :func:`ksvd_update_atoms`, which forms R itself).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from shmp.core.runtime import blas_single_thread

from ._omp_kernels import (
    block_rows,
    compact_setup,
    omp_block,
    omp_compact_np,
    omp_work,
    residual_entry,
    run_kernel,
    sq_norm,
)

__all__ = [
    "code_residuals",
    "code_residuals_np",
    "ksvd_update_atoms",
    "ksvd_update_atoms_np",
    "update_atoms",
]


#: users ahead whose residual rows the atom update prefetches
PREFETCH_AHEAD = 8


@intrinsic
def _prefetch_row(typingctx, arr, i):
    """Hint the CPU to load row ``i`` of the 2-D array ``arr`` into cache (``llvm.prefetch``).

    A hint only: no effect on results, and no fault for any address. The
    atom update visits the rows of an atom's users in row order but far
    apart, which no hardware prefetcher follows; asking for the rows a few
    users ahead overlaps their cache misses.
    """
    def codegen(context, builder, sig, args):
        aryty = sig.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        zero = context.get_constant(types.intp, 0)
        base = builder.bitcast(cgutils.get_item_pointer(context, builder, aryty, ary, [args[1], zero]),
                               ir.IntType(8).as_pointer())
        row_bytes = cgutils.unpack_tuple(builder, ary.strides, 2)[0]
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(8).as_pointer(), i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
        stop = builder.add(row_bytes, context.get_constant(types.intp, 63))  # every line the row touches
        with cgutils.for_range_slice(builder, zero, stop, context.get_constant(types.intp, 64),
                                     intp=zero.type) as (off, _):
            # read access, high temporal locality, data cache
            builder.call(fn, [builder.gep(base, [off]), ir.Constant(i32, 0), ir.Constant(i32, 3),
                              ir.Constant(i32, 1)])
        return context.get_dummy_value()

    if not (isinstance(arr, types.Array) and arr.ndim == 2 and isinstance(i, types.Integer)):
        return None
    return types.void(arr, i), codegen


# ------------------------------------------------------ sparse coding step
@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _code_residuals_par(X, DT, G, D64, T, eps, piv_tol, B, xnorm2, idx, coef, R):
    """Batch-OMP by blocks of ``B`` signals, each block's residual formed while in cache.

    As :func:`shmp.sparse._omp_kernels._omp_blas_par` (one single-threaded
    BLAS product of the block's correlations, then Batch-OMP signal by
    signal), then ``R_b = X_b - Gamma_b D`` with the float64 atoms ``D64``
    (float64 arithmetic, stored in R's dtype).
    """
    n_sig, p = X.shape
    for b in prange((n_sig + B - 1) // B):
        lo = b * B
        hi = min(n_sig, lo + B)
        r = np.empty(p, dtype=np.float64)  # per block: each thread its own
        for i in range(lo, hi):
            xnorm2[i] = sq_norm(X[i])
        omp_block(X[lo:hi], xnorm2[lo:hi], DT, G, lo, hi, T, -1.0, eps, piv_tol, idx, coef)
        for i in range(lo, hi):
            for f in range(p):
                r[f] = float(X[i, f])
            for t in range(idx.shape[1]):
                k = idx[i, t]
                if k >= 0:
                    c = float(coef[i, t])
                    for f in range(p):
                        r[f] -= c * D64[k, f]
            for f in range(p):
                R[i, f] = r[f]


def code_residuals(X, D, n_nonzero):
    """The sparse coding step of K-SVD: Batch-OMP codes of X on D and their residual.

    ``X`` (n, p) C-contiguous float32/float64 signals, ``D`` (K, p) float64
    unit atoms (cast to X's dtype for the coding: one GEMM per block of
    signals, in that dtype). Returns ``(idx, coef, xnorm2, R)``: the compact
    codes, the squared signal norms (float64) and ``R = X - Gamma D`` (X's
    dtype, computed with the float64 atoms). Runs on the numba threads, BLAS
    held to one thread.
    """
    n, p = X.shape
    Dc = np.ascontiguousarray(D, dtype=X.dtype)
    T, eps, piv_tol, idx, coef = compact_setup(n, n_nonzero, X.dtype, None)
    xnorm2 = np.zeros(n, dtype=np.float64)
    R = np.empty_like(X)
    with blas_single_thread():
        G = Dc @ Dc.T
        if n and T:
            run_kernel(_code_residuals_par, omp_work(n, p, D.shape[0], T) + n * p * T, X,
                       np.ascontiguousarray(Dc.T), G, np.ascontiguousarray(D, dtype=np.float64),
                       T, eps, piv_tol, block_rows(n, D.shape[0], X.itemsize), xnorm2, idx, coef, R)
    if not (n and T):
        R[...] = X
    return idx, coef, xnorm2, R


def code_residuals_np(X, D, n_nonzero):
    """Numpy twin of :func:`code_residuals` (whole correlation matrix, one signal at a time)."""
    Dc = D.astype(X.dtype)
    G = Dc @ Dc.T
    xnorm2 = np.sum(X.astype(np.float64) ** 2, axis=1)
    idx, coef = omp_compact_np(X @ Dc.T, G, xnorm2, n_nonzero)
    dense = np.zeros((X.shape[0], D.shape[0]))
    for t in range(idx.shape[1]):
        ok = idx[:, t] >= 0
        dense[np.flatnonzero(ok), idx[ok, t]] += coef[ok, t]
    R = (X.astype(np.float64) - dense @ D.astype(np.float64)).astype(X.dtype)
    return idx, coef, xnorm2, R


@njit(cache=True, parallel=True, fastmath=True)
def _residuals_nb(X, D, idx, coef, R):
    """R = X - Gamma D, row by row (float64 arithmetic, stored in R's dtype)."""
    n, p = X.shape
    for i in prange(n):
        for f in range(p):
            R[i, f] = residual_entry(X, D, idx, coef, i, f)


@njit(cache=True, fastmath=True)
def _ksvd_update_atoms_nb(R, D, coef, order, starts, users, slots, unused, r2):
    """Approximate K-SVD dictionary update, atoms in sequence (Gauss-Seidel).

    For atom j with users I and coefficients g (Rubinstein et al. 2008,
    Algorithm 5):  d = E_I^T g / ||E_I^T g||,  g = E_I d, with
    E_I = X_I - Gamma_I D + g d_j^T = R_I + g d_j^T read off the residual
    matrix R = X - Gamma D, which is then updated to R_I = E_I - g d^T: each
    user costs O(n_features) instead of O(T n_features). Pass 1 sums
    ``R_I^T g`` and ``g.g`` (``E_I^T g = R_I^T g + (g.g) d_j``); pass 2
    forms ``e_i . d = r_i . d + g_i (d_j . d)`` and updates ``r_i`` in place.
    Both passes prefetch the rows :data:`PREFETCH_AHEAD` users ahead.
    Ends with the squared row norms of the updated R in ``r2`` (float64);
    returns the number of atoms written to ``unused``.
    """
    p = D.shape[1]
    d = np.empty(p, dtype=np.float64)
    dj = np.empty(p, dtype=np.float64)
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
        # pass 1: d = sum_i g_i e_i = sum_i g_i r_i + (sum_i g_i^2) d_j
        gg = 0.0
        for u in range(lo, hi):
            if u + PREFETCH_AHEAD < hi:
                _prefetch_row(R, users[u + PREFETCH_AHEAD])
            i = users[u]
            g = float(coef[i, slots[u]])
            gg += g * g
            ri = R[i]
            for f in range(p):
                d[f] += g * ri[f]
        nrm = 0.0
        for f in range(p):
            d[f] += gg * dj[f]
            nrm += d[f] * d[f]
        nrm = np.sqrt(nrm)
        if nrm <= 0.0:
            unused[n_unused] = j
            n_unused += 1
            continue
        c = 0.0
        for f in range(p):
            d[f] /= nrm
            D[j, f] = d[f]
            c += dj[f] * d[f]
        # pass 2: g_i = e_i . d = r_i . d + g_i c, then r_i = e_i - g_i d
        for u in range(lo, hi):
            if u + PREFETCH_AHEAD < hi:
                _prefetch_row(R, users[u + PREFETCH_AHEAD])
            i = users[u]
            g = float(coef[i, slots[u]])
            ri = R[i]
            s = 0.0
            for f in range(p):
                s += ri[f] * d[f]
            s += g * c
            for f in range(p):
                ri[f] += g * dj[f] - s * d[f]
            coef[i, slots[u]] = s
    for i in range(R.shape[0]):
        s = 0.0
        for f in range(p):
            s += float(R[i, f]) * float(R[i, f])
        r2[i] = s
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


def update_atoms(R, D, idx, coef, order):
    """Approximate K-SVD update of ``D`` (float64), ``coef`` and ``R = X - Gamma D`` in place.

    ``R`` is the residual of the compact codes ``idx`` / ``coef`` (as
    :func:`code_residuals` returns it); ``order`` the atoms in the order
    they are visited. Returns ``(unused, r2)``: the atoms that had no user
    (or a zero update), in the order visited, left unchanged for the caller to
    replace, and the squared residual norms ``||x_i - gamma_i D||^2``
    (float64) after the update.
    """
    starts, users, slots = _atom_users(idx, D.shape[0])
    unused = np.empty(D.shape[0], dtype=np.int64)
    r2 = np.empty(R.shape[0], dtype=np.float64)
    k = _ksvd_update_atoms_nb(R, D, coef, np.ascontiguousarray(order, dtype=np.int64),
                              starts, users, slots, unused, r2)
    return unused[:k].copy(), r2


def ksvd_update_atoms(X, D, idx, coef, order, return_r2=False):
    """Update ``D`` (float64, in place) and ``coef`` (in place) atom by atom.

    Returns the array of atoms that had no user (or a zero update), in the
    order visited; they are left unchanged for the caller to replace. With
    ``return_r2`` also the squared residual norms ``||x_i - gamma_i D||^2``
    (float64) after the update. The residual matrix (n, n_features), in the
    dtype of X, is held during the call.
    """
    R = np.empty(X.shape, dtype=X.dtype)
    _residuals_nb(X, D, idx, coef, R)
    unused, r2 = update_atoms(R, D, idx, coef, order)
    return (unused, r2) if return_r2 else unused


def ksvd_update_atoms_np(X, D, idx, coef, order):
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
