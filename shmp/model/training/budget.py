"""The memory budget of training (``memory``): rows of the training matrix that fit, kept alike per tool.
"""

from __future__ import annotations

import os

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.options import memory_bytes

__all__ = ["BYTES_PER_VALUE", "budget_rows", "subsample_to_budget"]


#: Bytes per value of the training matrix that a budget (``memory``) counts
#: for one SVM fit: the float32 matrix itself (4), the rows of a fold taken
#: from it (4), their standardised float64 copy in
#: :meth:`~shmp.classify.SuperpixelClassifier.fit` (8) and liblinear's own
#: copy, one 16-byte ``feature_node`` per value (16).
BYTES_PER_VALUE = 4 + 4 + 8 + 16


def budget_rows(memory, n_columns: int, n_jobs=None, n_fits: int = 1) -> int:
    """Training rows that fit in ``memory`` bytes (:data:`BYTES_PER_VALUE` per value and fit).

    With ``n_jobs`` local processes, up to ``min(n_jobs, n_fits)`` fits run
    at once, each with its own copies; the float32 matrix is counted once.

    Raises
    ------
    ConfigError
        If not even one row fits.
    """
    memory = memory_bytes(memory)

    jobs = 1 if n_jobs is None else int(n_jobs) if int(n_jobs) > 0 else (os.cpu_count() or 1)
    par = max(1, min(int(n_fits), jobs))
    per_row = max(1, int(n_columns)) * (4 + par * (BYTES_PER_VALUE - 4))
    rows = memory // per_row
    if rows < 1:
        raise ConfigError(f"memory={memory} bytes holds no training row of {n_columns} features "
                          f"({per_row} bytes a row); give more")
    return int(rows)


def subsample_to_budget(sample_weight, frame_of_row, frame_groups, max_rows: int, seed) -> np.ndarray:
    """Zero the weight of rows beyond ``max_rows``, the same number from every tool where it can.

    The weighted rows of each group (tool) are kept up to a common cap, the
    largest for which the kept rows number at most ``max_rows`` (left-over
    rows go, one each, to the groups above the cap, in sorted order); a
    group's kept rows are drawn at random (seeded), all its classes alike.

    Parameters
    ----------
    sample_weight : ndarray, shape (n,)
        Rows of weight 0 are not counted.
    frame_of_row : ndarray of int, shape (n,)
    frame_groups : ndarray of str, shape (n_frames,)
    max_rows : int
    seed : int
        With the draw's own stream (``default_rng([seed, 1])``).

    Returns
    -------
    ndarray
        ``sample_weight`` itself when it fits, else a copy.
    """
    sw = sample_weight
    live = np.flatnonzero(sw > 0)
    if len(live) <= max_rows:
        return sw
    names, gid = np.unique(np.asarray(frame_groups)[np.asarray(frame_of_row)[live]], return_inverse=True)
    counts = np.bincount(gid, minlength=len(names))
    # the largest common cap q with sum(min(count, q)) <= max_rows
    lo, hi = 0, int(counts.max())
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if np.minimum(counts, mid).sum() <= max_rows else (lo, mid - 1)
    quota = np.minimum(counts, lo)
    spare = int(max_rows - quota.sum())
    for g in np.flatnonzero(counts > lo)[:spare]:
        quota[g] += 1
    rng = np.random.default_rng([int(seed), 1])
    keep = np.zeros(len(sw), dtype=bool)
    for g in range(len(names)):
        rows = live[gid == g]
        keep[rows if quota[g] >= len(rows) else rng.choice(rows, size=int(quota[g]), replace=False)] = True
    out = sw.copy()
    out[~keep] = 0.0
    return out
