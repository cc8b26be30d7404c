"""Bootstrap intervals over frames of the per-affordance means of a test set.

With one frame per tool (the shipped real frames), resampling frames is
resampling tools: the interval says how much a figure would move on another
draw of tools, which matters where an affordance rests on a handful of
frames (pound and support on five each).
"""

from __future__ import annotations

import warnings

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import AFFORDANCES

__all__ = ["bootstrap_intervals"]


def bootstrap_intervals(rows, key: str = "fw", n_resamples: int = 2000, level: float = 0.95, seed: int = 0) -> dict:
    """Percentile bootstrap intervals of each affordance's mean over frames and of the mean over affordances.

    Parameters
    ----------
    rows : sequence of dict
        One per frame, as :meth:`shmp.evaluation.Evaluation.rows` gives them:
        ``<key>_<affordance>`` is the frame's score, NaN (or None) where its
        ground truth lacks the affordance.
    key : str
        The measure (``"fw"`` or ``"rw"``).
    n_resamples : int
        Bootstrap resamples: ``len(rows)`` frames drawn with replacement each.
    level : float
        Coverage of the interval, in (0, 1).
    seed : int
        Seeds the resampling: the same rows and seed give the same intervals.

    Returns
    -------
    dict
        ``{affordance: [low, high] or None, "mean": [low, high] or None,
        "level": level, "n_resamples": n_resamples, "n_frames": n}``. An
        affordance's mean over a resample is over its frames that have it (as
        :class:`~shmp.evaluation.Evaluation` averages), the mean over
        affordances over those present; an affordance no frame has gets
        None.

    References
    ----------
    Efron and Tibshirani, *An Introduction to the Bootstrap*, 1993, ch. 13
    (percentile intervals).
    """
    if not (isinstance(n_resamples, (int, np.integer)) and n_resamples >= 1):
        raise ConfigError(f"n_resamples must be an int >= 1, got {n_resamples!r}")
    if not (0 < float(level) < 1):
        raise ConfigError(f"level must be in (0, 1), got {level!r}")
    M = np.array([[np.nan if r.get(f"{key}_{a}") is None else float(r[f"{key}_{a}"]) for a in AFFORDANCES]
                  for r in rows], dtype=np.float64).reshape(-1, len(AFFORDANCES))
    n = len(M)
    out = {"level": float(level), "n_resamples": int(n_resamples), "n_frames": n}
    if n == 0:
        return {**out, **{a: None for a in AFFORDANCES}, "mean": None}
    idx = np.random.default_rng(seed).integers(n, size=(int(n_resamples), n))
    with warnings.catch_warnings():  # a resample without any frame of an affordance: NaN, left out
        warnings.simplefilter("ignore", RuntimeWarning)
        per = np.nanmean(M[idx], axis=1)             # (resamples, 7)
        mean = np.nanmean(per, axis=1)               # (resamples,)
    q = [(1 - level) / 2 * 100, (1 + level) / 2 * 100]

    def interval(v):
        v = v[np.isfinite(v)]
        return [float(x) for x in np.percentile(v, q)] if v.size else None

    for i, a in enumerate(AFFORDANCES):
        out[a] = interval(per[:, i]) if np.isfinite(M[:, i]).any() else None
    out["mean"] = interval(mean)
    return out
