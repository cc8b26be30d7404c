"""Independent estimator fits on row subsets of one data set, in worker processes.

liblinear (scikit-learn's LinearSVC) seeds one process-wide random generator,
so concurrent fits in threads would not be reproducible; each fit here runs
alone in a process (joblib/loky), and the shared arrays reach the workers once,
memory-mapped, with the rows sliced in the worker. Warnings raised in a
worker are re-issued in the calling process.
"""

from __future__ import annotations

import warnings

from shmp.errors import ConfigError

__all__ = ["fit_on_rows"]


def _fit_rows(estimator, rows, X, y, row_kwargs):
    if rows is None:
        return estimator.fit(X, y, **row_kwargs)
    return estimator.fit(X[rows], y[rows], **{k: v[rows] for k, v in row_kwargs.items()})


def _fit_rows_recording(estimator, rows, X, y, row_kwargs):
    """:func:`_fit_rows` in a worker: its warnings go back to the caller's process."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = _fit_rows(estimator, rows, X, y, row_kwargs)
    return est, [(w.message, w.category) for w in caught]


def fit_on_rows(estimators, rows, X, y, n_jobs=None, **row_kwargs) -> list:
    """Fit ``estimators[i]`` on the rows ``rows[i]`` of ``(X, y, **row_kwargs)``.

    Parameters
    ----------
    estimators : sequence of estimators
        Unfitted and seeded, so that a fit does not depend on where it runs.
    rows : sequence of (index array or None)
        The rows of each fit; None: all rows.
    X, y : ndarray
    n_jobs : int or None
        Worker processes; None or 1 fits in this process one after the other,
        -1 uses every core (joblib's convention). The result does not
        depend on it.
    **row_kwargs : ndarray
        Per-row arguments of ``fit`` (``sample_weight``, ``groups``), sliced
        like ``X``.

    Returns
    -------
    list
        The fitted estimators, in the order given.

    Raises
    ------
    ConfigError
        If ``estimators`` and ``rows`` differ in length.
    """
    estimators, rows = list(estimators), list(rows)
    if len(estimators) != len(rows):
        raise ConfigError(f"fit_on_rows needs one row selection per estimator, got {len(rows)} for "
                          f"{len(estimators)} estimators")
    n = 1 if n_jobs is None else int(n_jobs)
    if n == 1 or len(estimators) <= 1:
        return [_fit_rows(e, r, X, y, row_kwargs) for e, r in zip(estimators, rows)]
    from joblib import Parallel, delayed

    out = Parallel(n_jobs=n, backend="loky")(delayed(_fit_rows_recording)(e, r, X, y, row_kwargs)
                                             for e, r in zip(estimators, rows))
    # re-issued here, so the caller's warning filters apply as in a serial fit
    for _, caught in out:
        for message, category in caught:
            warnings.warn(message, category, stacklevel=2)
    return [est for est, _ in out]
