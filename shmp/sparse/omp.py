"""Batch orthogonal matching pursuit (Batch-OMP).

Rubinstein, Zibulevsky and Elad (2008), "Efficient implementation of the K-SVD
algorithm using Batch Orthogonal Matching Pursuit", Technion CS-2008-08,
Algorithm 3: a precomputed Gram matrix, the correlations of every signal with
every atom by one matrix product, a progressive Cholesky update and no
residual vector.
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.runtime import numba_threads

from . import _omp_kernels

__all__ = ["batch_omp", "batch_omp_compact", "residual_sq_norms"]


def _check_inputs(X, dictionary, n_nonzero_coefs, gram, tol):
    X = np.asarray(X)
    dictionary = np.asarray(dictionary)
    if X.ndim != 2:
        raise ConfigError(f"X must be 2-D (n_samples, n_features), got shape {X.shape}")
    if dictionary.ndim != 2:
        raise ConfigError(
            f"dictionary must be 2-D (n_atoms, n_features), got shape {dictionary.shape}")
    if dictionary.shape[1] != X.shape[1]:
        raise ConfigError(
            f"X has {X.shape[1]} features but the dictionary's atoms have "
            f"{dictionary.shape[1]}")
    if dictionary.shape[0] == 0:
        raise ConfigError("the dictionary has no atoms")
    dtype = X.dtype if X.dtype in (np.float32, np.float64) else np.float64
    if not np.issubdtype(X.dtype, np.number):
        raise ConfigError(f"X must be numeric, got dtype {X.dtype}")
    X = np.ascontiguousarray(X, dtype=dtype)
    D = np.ascontiguousarray(dictionary, dtype=dtype)
    if not np.isfinite(D).all():
        raise ConfigError("X and dictionary must be finite (no NaN or inf)")
    # X is checked through its squared row norms, which the kernels compute
    # anyway (float64: a finite float32/float64 row has a finite norm)
    n_atoms = D.shape[0]
    max_t = min(n_atoms, X.shape[1])
    if n_nonzero_coefs is None:
        if tol is None:
            n_nonzero_coefs = max(1, int(round(0.1 * X.shape[1])))
        else:
            n_nonzero_coefs = max_t
    if not isinstance(n_nonzero_coefs, (int, np.integer)) or n_nonzero_coefs < 1:
        raise ConfigError(f"n_nonzero_coefs must be a positive integer, got {n_nonzero_coefs!r}")
    if tol is not None and (not np.isscalar(tol) or not tol >= 0):
        raise ConfigError(f"tol must be a non-negative float or None, got {tol!r}")
    # more atoms than the rank can never be used: OMP stops on the pivot test
    T = int(min(n_nonzero_coefs, n_atoms))
    if gram is None:
        G = D @ D.T
    else:
        G = np.ascontiguousarray(gram, dtype=dtype)
        if G.shape != (n_atoms, n_atoms):
            raise ConfigError(f"gram must have shape {(n_atoms, n_atoms)}, got {G.shape}")
    diag = np.diag(G)
    if gram is None and not np.allclose(diag, 1.0, atol=1e-3 if dtype == np.float32 else 1e-6):
        raise ConfigError("the dictionary's atoms (rows) must have unit L2 norm")
    return X, D, G, T


def batch_omp_compact(X, dictionary, n_nonzero_coefs, *, gram=None, tol=None, n_jobs=None,
                      piv_tol=None):
    """Batch-OMP returning compact codes ``(idx, coef)``, each (n_samples, T).

    Same parameters as :func:`batch_omp`. ``idx[i]`` lists the atoms chosen for
    signal ``i`` in the order OMP chose them, padded with ``-1``; ``coef[i]``
    their coefficients (0 where padded). This is the form K-SVD and the HMP
    encoder use: it costs ``T`` instead of ``n_atoms`` numbers per signal.
    """
    X, D, G, T = _check_inputs(X, dictionary, n_nonzero_coefs, gram, tol)
    idx, coef, xnorm2 = _batch_omp_compact_checked(X, D, G, T, tol=tol, n_jobs=n_jobs,
                                                   piv_tol=piv_tol, return_norms=True)
    _check_norms(xnorm2)
    return idx, coef


def _check_norms(xnorm2):
    if not np.isfinite(xnorm2).all():
        raise ConfigError("X and dictionary must be finite (no NaN or inf)")


def _batch_omp_compact_checked(X, D, G, T, *, tol=None, n_jobs=None, piv_tol=None,
                               return_norms=False):
    """Batch-OMP on validated, contiguous arrays of one dtype (no checks).

    Blocks of signals are correlated by one BLAS product each and coded
    while their correlations are in cache, on the numba threads (BLAS held to
    one thread meanwhile: the two thread pools never compete). With
    ``return_norms`` also returns the squared row norms of X (float64).
    """
    with numba_threads(n_jobs):
        return _omp_kernels.omp_blas_compact(X, D, G, T, tol=tol, piv_tol=piv_tol,
                                             return_norms=return_norms)


def batch_omp(X, dictionary, n_nonzero_coefs, *, gram=None, tol=None, n_jobs=None):
    """Sparse codes by Batch orthogonal matching pursuit.

    Solves, for every row x of ``X``, ``min_g ||x - g D||_2`` subject to
    ``||g||_0 <= n_nonzero_coefs`` greedily (the sparse coding step of eq. 2.2
    of the thesis), with the Batch-OMP algorithm: the Gram matrix
    ``G = D D^T`` and the correlations ``alpha0 = X D^T`` are computed once by
    matrix products, the support grows one atom at a time with a progressive
    Cholesky factorisation of ``G_II``, and the correlations are updated as
    ``alpha = alpha0 - G_I gamma_I`` without forming a residual.

    Parameters
    ----------
    X : array_like of shape (n_samples, n_features)
        Signals, one per row. float32 and float64 are kept; other numeric
        dtypes are converted to float64.
    dictionary : array_like of shape (n_atoms, n_features)
        Atoms on rows, each of unit L2 norm (scikit-learn's ``sparse_encode``
        convention).
    n_nonzero_coefs : int or None
        Largest number of non-zero coefficients per signal (T). Values above
        the rank of the dictionary are allowed: the pursuit stops when the
        residual vanishes or the next atom is linearly dependent on the chosen
        ones. None means ``tol`` decides (or 10% of n_features without ``tol``).
    gram : array_like of shape (n_atoms, n_atoms), optional
        Precomputed ``dictionary @ dictionary.T`` (saves one product when the
        same dictionary encodes many batches).
    tol : float, optional
        Stop a signal's pursuit once its squared residual norm is <= ``tol``
        (scikit-learn's convention for ``orthogonal_mp_gram``).
    n_jobs : int, optional
        Number of numba threads (signals are coded in parallel); None or -1
        uses all.

    Returns
    -------
    codes : ndarray of shape (n_samples, n_atoms)
        Sparse codes, same dtype as X (float32 or float64).

    Raises
    ------
    ConfigError
        Shapes that disagree, non-unit atoms, non-finite values, or a bad
        ``n_nonzero_coefs``, ``tol`` or ``n_jobs``.

    Notes
    -----
    A signal stops early when the largest remaining correlation satisfies
    ``|alpha_k|^2 <= eps ||x||^2`` (its residual is zero to rounding; an
    all-zero signal gets all-zero codes) or when the Cholesky pivot
    ``G_kk - ||w||^2`` of the new atom is below ``100 eps G_kk`` (the atom is a
    linear combination of chosen ones, e.g. a near-duplicate). The
    coefficients solve the normal equations ``G_II gamma = alpha0_I``, so they
    agree with :func:`sklearn.linear_model.orthogonal_mp_gram` to rounding.
    The Cholesky factor and coefficients are kept in float64 even for float32
    input; the correlation update runs in the input dtype.

    References
    ----------
    .. [1] R. Rubinstein, M. Zibulevsky, M. Elad, "Efficient implementation of
       the K-SVD algorithm using Batch Orthogonal Matching Pursuit", Technion
       CS-2008-08, 2008, Algorithm 3.
    .. [2] L. Bo, X. Ren, D. Fox, "Unsupervised feature learning for RGB-D
       based object recognition", ISER 2012.

    Examples
    --------
    >>> import numpy as np
    >>> from shmp.sparse import batch_omp
    >>> rng = np.random.default_rng(0)
    >>> D = rng.standard_normal((8, 5)); D /= np.linalg.norm(D, axis=1, keepdims=True)
    >>> X = 2.0 * D[[3]] - 0.5 * D[[6]]
    >>> codes = batch_omp(X, D, 2)
    >>> np.flatnonzero(codes[0]).tolist(), np.round(codes[0, [3, 6]], 6).tolist()
    ([3, 6], [2.0, -0.5])
    """
    X, D, G, T = _check_inputs(X, dictionary, n_nonzero_coefs, gram, tol)
    idx, coef, xnorm2 = _batch_omp_compact_checked(X, D, G, T, tol=tol, n_jobs=n_jobs,
                                                   return_norms=True)
    _check_norms(xnorm2)
    with numba_threads(n_jobs):
        return _omp_kernels.compact_to_dense(idx, coef, D.shape[0])


def residual_sq_norms(X, dictionary, idx, coef):
    """Squared residual norms of compact codes, ``||x_i - sum_t coef_it d_(idx_it)||^2``.

    The coding error of :func:`batch_omp_compact`'s output, without forming
    dense codes (float64 arithmetic).

    Parameters
    ----------
    X : array_like of shape (n_samples, n_features)
        The signals that were coded.
    dictionary : array_like of shape (n_atoms, n_features)
        The atoms they were coded on.
    idx, coef : ndarray of shape (n_samples, T)
        Compact codes: atom indices (``-1`` padded) and coefficients.

    Returns
    -------
    r2 : ndarray of shape (n_samples,), float64

    Raises
    ------
    ConfigError
        Shapes that disagree.
    """
    X = np.asarray(X)
    D = np.asarray(dictionary)
    idx = np.asarray(idx)
    coef = np.asarray(coef)
    if X.ndim != 2 or D.ndim != 2 or D.shape[1] != X.shape[1]:
        raise ConfigError(f"X {X.shape} and dictionary {D.shape} must be 2-D with the same n_features")
    if idx.ndim != 2 or idx.shape != coef.shape or idx.shape[0] != X.shape[0]:
        raise ConfigError(f"idx {idx.shape} and coef {coef.shape} must be (n_samples, T) with "
                          f"n_samples = {X.shape[0]}")
    if idx.size and idx.max() >= D.shape[0]:
        raise ConfigError(f"idx refers to atom {int(idx.max())} of a dictionary of {D.shape[0]}")
    return _omp_kernels.residual_sq_norms(np.ascontiguousarray(X), np.ascontiguousarray(D),
                                          np.ascontiguousarray(idx, dtype=np.int32),
                                          np.ascontiguousarray(coef))
