"""Numba kernels of the K-SVD atom update, each with a plain numpy twin.

The approximate K-SVD dictionary update of Rubinstein, Zibulevsky and Elad
(2008), Algorithm 5, on the compact codes of :mod:`shmp.sparse._omp_kernels`
(``idx``, ``coef`` of shape (n, T), ``-1`` padded); :mod:`shmp.sparse.ksvd`
calls it. :func:`ksvd_update_atoms_numpy` is the reference the tests use.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._omp_kernels import residual_entry

__all__ = ["ksvd_update_atoms", "ksvd_update_atoms_numpy"]


@njit(cache=True, parallel=True, fastmath=True)
def _residuals_nb(X, D, idx, coef, R):
    """R = X - Gamma D, row by row (float64 arithmetic, stored in R's dtype)."""
    n, p = X.shape
    for i in prange(n):
        for f in range(p):
            R[i, f] = residual_entry(X, D, idx, coef, i, f)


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
