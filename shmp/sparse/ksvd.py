"""K-SVD dictionary learning with the approximate rank-1 atom update.

Aharon, Elad and Bruckstein (2006) "K-SVD: an algorithm for designing
overcomplete dictionaries for sparse representation"; the fast variant of
Rubinstein, Zibulevsky and Elad (2008) (Batch-OMP sparse coding, one power
iteration instead of an SVD per atom), as used by Bo et al.'s HMP code to
learn the dictionaries of eq. 2.2 of the thesis. Optionally each iteration
codes and fits only a seeded random batch of the signals (``subsample``) and
the iterations stop once the training error levels off (``tol``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils import check_random_state
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError
from shmp.core.runtime import blas_single_thread, numba_threads

from . import _ksvd_kernels
from .omp import batch_omp

__all__ = ["KSVD", "Reservoir", "ksvd"]


class Reservoir:
    """Uniform sample of at most ``capacity`` rows from a stream (Algorithm R).

    Rows are offered batch by batch; the reservoir holds a uniform random
    subset of every row offered so far, so a stream of patches from many
    frames is sampled without ever holding more than ``capacity`` rows.
    ``offer_lazy`` draws which of ``n`` candidate rows to keep *before* they
    are built, so a caller extracts only the patches that are kept.

    Parameters
    ----------
    capacity : int
        Largest number of rows kept.
    random_state : int, RandomState or None
        Seed of the draws.
    """

    def __init__(self, capacity: int, random_state=None):
        if not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ConfigError(f"capacity must be a positive integer, got {capacity!r}")
        self.capacity = int(capacity)
        self._rng = check_random_state(random_state)
        self.seen = 0
        self.data: np.ndarray | None = None

    def _slots(self, n: int):
        """For ``n`` new candidates: (candidate indices kept, reservoir slots)."""
        t = self.seen + np.arange(n, dtype=np.int64)
        fill = t < self.capacity
        slots = np.where(fill, t, -1)
        rest = ~fill
        if rest.any():
            draw = (self._rng.random_sample(int(rest.sum())) * (t[rest] + 1)).astype(np.int64)
            slots[rest] = np.where(draw < self.capacity, draw, -1)
        self.seen += n
        keep = np.flatnonzero(slots >= 0)
        slots = slots[keep]
        # a slot hit twice in one batch: the later candidate wins (as in sequence)
        _, last = np.unique(slots[::-1], return_index=True)
        sel = np.sort(len(slots) - 1 - last)
        return keep[sel], slots[sel]

    def offer_lazy(self, n: int, fetch: Callable[[np.ndarray], np.ndarray]) -> None:
        """Offer ``n`` candidate rows; ``fetch(indices)`` builds the kept ones."""
        if n <= 0:
            return
        keep, slots = self._slots(int(n))
        if keep.size == 0:
            return
        rows = np.asarray(fetch(keep))
        if rows.ndim != 2 or rows.shape[0] != keep.size:
            raise ConfigError("fetch must return one row per requested index")
        if self.data is None:
            self.data = np.empty((self.capacity, rows.shape[1]), dtype=rows.dtype)
        elif rows.shape[1] != self.data.shape[1]:
            raise ConfigError(
                f"rows of {rows.shape[1]} features offered to a sample of {self.data.shape[1]}")
        self.data[slots] = rows

    def offer(self, rows) -> None:
        """Offer a batch of rows (n, n_features)."""
        rows = np.asarray(rows)
        if rows.ndim != 2:
            raise ConfigError(f"a batch of samples must be 2-D, got shape {rows.shape}")
        self.offer_lazy(rows.shape[0], lambda i: rows[i])

    def sample(self) -> np.ndarray:
        """The rows kept (at most ``capacity``), in slot order."""
        if self.data is None:
            raise ConfigError("no samples were offered")
        return self.data[: min(self.seen, self.capacity)]


def _init_dictionary(X, n_atoms, rng):
    """Atoms from distinct random non-zero signals, normalised (random if too few)."""
    norms = np.sqrt(np.einsum("ij,ij->i", X, X, dtype=np.float64))
    good = np.flatnonzero(norms > 1e-12 * max(norms.max(initial=0.0), 1e-300))
    pick = rng.permutation(good)[:n_atoms]
    D = np.empty((n_atoms, X.shape[1]), dtype=np.float64)
    D[: pick.size] = X[pick] / norms[pick, None]
    if pick.size < n_atoms:
        R = rng.standard_normal((n_atoms - pick.size, X.shape[1]))
        D[pick.size:] = R / np.linalg.norm(R, axis=1, keepdims=True)
    return D


def _replace_atoms(X, D, bad, r2, rng, norms2=None):
    """Replace atoms ``bad`` by the worst-represented signals (largest r2), normalised."""
    if bad.size == 0:
        return 0
    if norms2 is None:
        norms2 = np.einsum("ij,ij->i", X, X, dtype=np.float64)
    cand = np.flatnonzero(norms2 > 0)
    m = min(bad.size, cand.size)
    if m:
        part = cand[np.argpartition(-r2[cand], m - 1)[:m]] if m < cand.size else cand
        part = part[np.argsort(-r2[part], kind="stable")]
        D[bad[:m]] = X[part] / np.sqrt(norms2[part])[:, None]
    if m < bad.size:  # not enough non-zero signals: random directions
        R = rng.standard_normal((bad.size - m, D.shape[1]))
        D[bad[m:]] = R / np.linalg.norm(R, axis=1, keepdims=True)
    return int(bad.size)


def _duplicates(D, dup_tol):
    """Atoms whose |cosine| with an earlier atom exceeds ``dup_tol``."""
    C = np.abs(D @ D.T)
    np.fill_diagonal(C, 0.0)
    C = np.tril(C)  # atom j against atoms k < j
    return np.flatnonzero(C.max(axis=1) > dup_tol)


def _ksvd_iteration(X, D, T, dup_tol, rng, n_jobs):
    """One K-SVD iteration on X with dictionary D (float64, updated in place).

    Returns (relative residual norm after the atom update, atoms replaced).
    """
    # every product here is small (the Gram matrix, the atoms' cosines) or runs per
    # block on the numba threads: waking BLAS threads for them costs more than it saves
    with numba_threads(n_jobs), blas_single_thread():
        idx, coef, norms2, R = _ksvd_kernels.code_residuals(X, D, T)
        unused, r2 = _ksvd_kernels.update_atoms(R, D, idx, coef, rng.permutation(D.shape[0]))
        del R
        total = float(norms2.sum())
        err = float(np.sqrt(r2.sum() / total)) if total > 0 else 0.0
        bad = np.union1d(unused, _duplicates(D, dup_tol)).astype(np.int64)
        n_rep = _replace_atoms(X, D, bad, r2, rng, norms2)
    return err, n_rep


class _Batches:
    """The signals of successive mini-batch iterations: blocks of seeded permutations.

    Each call returns ``m`` distinct row indices of ``n`` (sorted): the next
    block of a random permutation of the rows; when fewer than ``m`` rows of
    the permutation are left, a new permutation starts. So every row is used
    once per ``n // m`` iterations.
    """

    def __init__(self, n, m, rng):
        self.n, self.m = int(n), int(m)
        self._rng = np.random.RandomState(rng.randint(0, 2**31 - 1))
        self._perm = self._rng.permutation(self.n)
        self._pos = 0

    def next(self):
        if self._pos + self.m > self.n:
            self._perm = self._rng.permutation(self.n)
            self._pos = 0
        sel = np.sort(self._perm[self._pos:self._pos + self.m])
        self._pos += self.m
        return sel


def _converged(errors, it, tol, window):
    """Whether the mean error of the last ``window`` iterations fell by less than ``tol`` (relative)."""
    if tol is None or it + 1 < 2 * window:
        return False
    cur = errors[it + 1 - window:it + 1].mean()
    prev = errors[it + 1 - 2 * window:it + 1 - window].mean()
    return bool(prev <= 0 or (prev - cur) < tol * prev)


def _check_samples(X):
    X = np.asarray(X)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise ConfigError(f"samples must be a non-empty 2-D array, got shape {X.shape}")
    if not np.issubdtype(X.dtype, np.number):
        raise ConfigError(f"samples must be numeric, got dtype {X.dtype}")
    dtype = X.dtype if X.dtype in (np.float32, np.float64) else np.float64
    X = np.ascontiguousarray(X, dtype=dtype)
    if not np.isfinite(X).all():
        raise ConfigError("samples must be finite (no NaN or inf)")
    return X


def _check_params(n_atoms, n_nonzero_coefs, n_iter, dup_tol, subsample=None, tol=None):
    for name, v in (("n_atoms", n_atoms), ("n_nonzero_coefs", n_nonzero_coefs)):
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise ConfigError(f"{name} must be a positive integer, got {v!r}")
    if subsample is not None and (not isinstance(subsample, (int, np.integer)) or subsample < 1):
        raise ConfigError(f"subsample must be None or a positive integer, got {subsample!r}")
    if tol is not None and (not np.isscalar(tol) or not tol >= 0):
        raise ConfigError(f"tol must be None or a non-negative float, got {tol!r}")
    if not isinstance(n_iter, (int, np.integer)) or n_iter < 0:
        raise ConfigError(f"n_iter must be a non-negative integer, got {n_iter!r}")
    if not 0.0 < dup_tol <= 1.0:
        raise ConfigError(f"dup_tol must be in (0, 1], got {dup_tol!r}")


def ksvd(X, n_atoms, n_nonzero_coefs, *, n_iter=10, subsample=None, tol=None, init=None,
         dup_tol=0.99, random_state=None, progress=False, n_jobs=None):
    """Learn a dictionary by K-SVD with the approximate atom update.

    Alternates Batch-OMP sparse coding of every signal (at most
    ``n_nonzero_coefs`` atoms each) and a sequential update of every atom
    and its coefficients, minimising ``||X - Gamma D||_F^2`` subject to unit
    atoms and ``||gamma_i||_0 <= T`` (eq. 2.2 of the thesis).

    Parameters
    ----------
    X : array_like of shape (n_samples, n_features)
        Training signals on rows (e.g. mean-removed patches). float32 is kept
        for the sparse coding; atoms are accumulated in float64.
    n_atoms : int
        Dictionary size.
    n_nonzero_coefs : int
        Sparsity T of every code.
    n_iter : int, default=10
        Largest number of K-SVD iterations.
    subsample : int, optional
        Signals coded and used by each iteration. None (default) or at least
        n_samples: all of them, every iteration (K-SVD as published). Else
        each iteration takes the next ``subsample`` rows of a seeded random
        permutation of X (a new permutation once fewer are left), codes them
        and updates the atoms on them alone: every signal is used once per
        ``n_samples // subsample`` iterations, and an iteration costs
        ``subsample / n_samples`` of a full one.
    tol : float, optional
        Early stopping: stop when the training error fell by less than
        ``tol`` (relative) in one iteration; with ``subsample``, by the mean
        error of the last 5 iterations against the 5 before (each error is
        that of a different batch). None: run ``n_iter`` iterations.
    init : array_like of shape (n_atoms, n_features), optional
        Initial dictionary (rows normalised here). Default: distinct random
        non-zero signals of X, normalised.
    dup_tol : float, default=0.99
        After each iteration an atom whose |cosine| with another atom exceeds
        this, or that no signal used, is replaced by the normalised signal with
        the largest residual that is not already taken.
    random_state : int, RandomState or None
        Seed of the initialisation, the atom order, replacements and the
        batches of ``subsample``: the same seed gives the same dictionary.
    progress : bool, default=False
        Show a tqdm bar over iterations.
    n_jobs : int, optional
        Numba threads (None: all).

    Returns
    -------
    dictionary : ndarray of shape (n_atoms, n_features)
        Unit-norm atoms, dtype of X.
    errors : ndarray of shape (n_iterations_run,)
        Relative residual ``||X - Gamma D||_F / ||X||_F`` after each
        iteration's atom update (before replacements); with ``subsample``,
        over that iteration's batch.

    Raises
    ------
    ConfigError
        Bad shapes, non-finite values or parameters.

    Notes
    -----
    Atom update (Rubinstein et al. 2008, Algorithm 5): for atom j with users
    I and coefficients g, ``d_j = E_I^T g / ||E_I^T g||`` and
    ``g = E_I d_j`` with ``E_I = X_I - Gamma_I D + g d_j``, i.e. one step of
    the power method for the leading singular pair of E_I, started from the
    current codes; E_I is never formed. Atoms are visited in a random order
    each iteration and the updates are immediately used (Gauss-Seidel).

    The sparse coding step (Batch-OMP, one GEMM of the correlations per block
    of signals in X's dtype) forms the residual ``X - Gamma D`` of each block
    while it is in cache; the atom update reads and updates that residual.
    With ``subsample`` the iterations are those of K-SVD on successive random
    batches (each atom update then starts from the dictionary the previous
    batches left). On 1M mean-removed 5x5x3 patches and 150 atoms, 40
    iterations of 25,000 signals (one pass over the patches) reach a lower
    held-out error than 10 full iterations (ten passes) in a tenth of the
    time (``bench/bench_ksvd.py``).

    References
    ----------
    .. [1] M. Aharon, M. Elad, A. Bruckstein, "K-SVD: An algorithm for
       designing overcomplete dictionaries for sparse representation",
       IEEE TSP 54(11), 2006.
    .. [2] R. Rubinstein, M. Zibulevsky, M. Elad, "Efficient implementation of
       the K-SVD algorithm using Batch Orthogonal Matching Pursuit", Technion
       CS-2008-08, 2008.
    """
    X = _check_samples(X)
    _check_params(n_atoms, n_nonzero_coefs, n_iter, dup_tol, subsample, tol)
    rng = check_random_state(random_state)
    if init is None:
        D = _init_dictionary(X, int(n_atoms), rng)
    else:
        D = np.array(init, dtype=np.float64)
        if D.shape != (n_atoms, X.shape[1]):
            raise ConfigError(f"init must have shape {(n_atoms, X.shape[1])}, got {D.shape}")
        nrm = np.linalg.norm(D, axis=1, keepdims=True)
        if not np.all(nrm > 0):
            raise ConfigError("init has an all-zero atom")
        D /= nrm
    T = int(min(n_nonzero_coefs, n_atoms))
    errors = np.empty(int(n_iter))
    batches = None
    if subsample is not None and subsample < X.shape[0]:
        batches = _Batches(X.shape[0], subsample, rng)
    window = 1 if batches is None else 5
    n_run = 0
    for it in tqdm(range(int(n_iter)), disable=not progress, desc="K-SVD", leave=False):
        Xb = X if batches is None else X[batches.next()]
        errors[it], _ = _ksvd_iteration(Xb, D, T, dup_tol, rng, n_jobs)
        n_run = it + 1
        if _converged(errors, it, tol, window):
            break
    return D.astype(X.dtype), errors[:n_run].copy()


class KSVD(TransformerMixin, BaseEstimator):
    """K-SVD dictionary learning, fitted on an array or on a stream of samples.

    Parameters
    ----------
    n_atoms : int, default=150
        Dictionary size.
    n_nonzero_coefs : int, default=4
        Sparsity of the codes (T).
    n_iter : int, default=10
        Largest number of K-SVD iterations in :meth:`fit`.
    subsample : int, optional
        Signals coded and used by each iteration of :meth:`fit` (a seeded
        random batch, see :func:`ksvd`); None: all.
    tol : float, optional
        Early stopping on the relative decrease of the training error (see
        :func:`ksvd`).
    max_samples : int, default=1_000_000
        Largest number of training signals held. A stream (an iterable of
        batches or a sampler) is reduced to a uniform sample of this many rows
        by reservoir sampling (1M x 25 float32 = 100 MB).
    batch_size : int, default=65536
        Rows asked of a sampler callable per call.
    dup_tol : float, default=0.99
        Replacement threshold for near-duplicate atoms (see :func:`ksvd`).
    random_state : int, RandomState or None
        One seed for sampling, initialisation and replacement.
    progress : bool, default=False
        Show progress.
    n_jobs : int, optional
        Numba threads (None: all).

    Attributes
    ----------
    components_ : ndarray of shape (n_atoms, n_features)
        Unit-norm atoms.
    error_ : ndarray
        Relative residual after each iteration (all fit/partial_fit calls).
    n_iter_ : int
        Iterations run (fewer than ``n_iter`` when ``tol`` stopped early).
    n_features_in_ : int
    n_samples_seen_ : int
        Rows the stream offered in the last :meth:`fit`.

    Notes
    -----
    ``fit(X)`` accepts:

    - an array (n_samples, n_features) (subsampled to ``max_samples``);
    - an iterable of such arrays (batches, e.g. patches of one frame each);
    - a callable ``sampler(n, rng) -> (n, n_features) array`` called until
      ``max_samples`` rows are drawn (``rng`` is a numpy Generator).

    ``partial_fit(X)`` runs one K-SVD iteration on the batch X starting from
    the current dictionary (initialised from X on the first call).
    """

    def __init__(self, n_atoms=150, n_nonzero_coefs=4, n_iter=10, max_samples=1_000_000,
                 batch_size=65536, dup_tol=0.99, random_state=None, progress=False,
                 n_jobs=None, subsample=None, tol=None):
        self.n_atoms = n_atoms
        self.n_nonzero_coefs = n_nonzero_coefs
        self.n_iter = n_iter
        self.subsample = subsample
        self.tol = tol
        self.max_samples = max_samples
        self.batch_size = batch_size
        self.dup_tol = dup_tol
        self.random_state = random_state
        self.progress = progress
        self.n_jobs = n_jobs

    def _collect(self, X, rng):
        if isinstance(X, np.ndarray) or (hasattr(X, "__array__") and not callable(X)):
            X = _check_samples(X)
            self.n_samples_seen_ = X.shape[0]
            if X.shape[0] > self.max_samples:
                X = X[np.sort(rng.choice(X.shape[0], self.max_samples, replace=False))]
            return X
        res = Reservoir(self.max_samples, rng)
        if callable(X):
            gen = np.random.default_rng(rng.randint(0, 2**63 - 1, dtype=np.int64))
            while res.seen < self.max_samples:
                n = int(min(self.batch_size, self.max_samples - res.seen))
                batch = np.asarray(X(n, gen))
                if batch.ndim != 2 or batch.shape[0] == 0:
                    raise ConfigError(
                        f"the sampler returned shape {batch.shape}; expected ({n}, n_features)")
                res.offer(batch)
        elif isinstance(X, Iterable):
            for batch in X:
                res.offer(batch)
        else:
            raise ConfigError(
                "fit expects an array, an iterable of arrays or a callable sampler(n, rng), "
                f"got {type(X).__name__}")
        self.n_samples_seen_ = res.seen
        return _check_samples(res.sample())

    def fit(self, X, y=None):
        """Learn the dictionary from an array, a stream of batches or a sampler."""
        _check_params(self.n_atoms, self.n_nonzero_coefs, self.n_iter, self.dup_tol,
                      self.subsample, self.tol)
        if not isinstance(self.max_samples, (int, np.integer)) or self.max_samples < 1:
            raise ConfigError(f"max_samples must be a positive integer, got {self.max_samples!r}")
        rng = check_random_state(self.random_state)
        S = self._collect(X, rng)
        D, err = ksvd(S, self.n_atoms, self.n_nonzero_coefs, n_iter=self.n_iter,
                      subsample=self.subsample, tol=self.tol, dup_tol=self.dup_tol,
                      random_state=rng, progress=self.progress, n_jobs=self.n_jobs)
        self.components_ = D
        self.error_ = err
        self.n_iter_ = int(err.shape[0])
        self.n_features_in_ = S.shape[1]
        return self

    def partial_fit(self, X, y=None):
        """One K-SVD iteration on the batch X, from the current dictionary."""
        _check_params(self.n_atoms, self.n_nonzero_coefs, 1, self.dup_tol)
        X = _check_samples(X)
        if not hasattr(self, "_rng"):
            self._rng = check_random_state(self.random_state)
        if not hasattr(self, "components_"):
            D = _init_dictionary(X, int(self.n_atoms), self._rng)
            self.error_ = np.empty(0)
            self.n_iter_ = 0
            self.n_features_in_ = X.shape[1]
        else:
            if X.shape[1] != self.n_features_in_:
                raise ConfigError(
                    f"batch has {X.shape[1]} features, the dictionary {self.n_features_in_}")
            D = self.components_.astype(np.float64)
        T = int(min(self.n_nonzero_coefs, self.n_atoms))
        err, _ = _ksvd_iteration(X, D, T, self.dup_tol, self._rng, self.n_jobs)
        self.components_ = D.astype(X.dtype)
        self.error_ = np.append(self.error_, err)
        self.n_iter_ += 1
        return self

    def transform(self, X):
        """Sparse codes of X (n_samples, n_atoms) by :func:`shmp.sparse.batch_omp`."""
        if not hasattr(self, "components_"):
            raise ConfigError("KSVD is not fitted: call fit first")
        X = np.asarray(X)
        D = self.components_.astype(X.dtype if X.dtype in (np.float32, np.float64)
                                    else np.float64)
        D /= np.linalg.norm(D, axis=1, keepdims=True)
        return batch_omp(X, D, int(self.n_nonzero_coefs), n_jobs=self.n_jobs)
