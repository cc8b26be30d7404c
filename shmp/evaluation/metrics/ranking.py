"""The per-pixel Kendall rank correlation ``tau_k`` between predicted affordance scores and the human rankings (thesis section 3.6.3).
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError
from shmp.evaluation.metrics.fmeasure import MAX_RANK, _check_rank_values

__all__ = ["TAU_ITEMS", "pixel_kendall_tau", "kendall_tau"]




#: The item sets :func:`pixel_kendall_tau` can rank at a pixel.
TAU_ITEMS = ("ranked", "ranked_vs_rest", "all")


def _kendall_tau_b_rows(x: np.ndarray, y: np.ndarray, valid: np.ndarray | None = None,
                        either: bool = False) -> np.ndarray:
    """Kendall tau-b of each row of ``x`` against the same row of ``y``.

    ``x``, ``y``: (N, n) arrays; ``valid``: optional (N, n) bool, the items
    of each row that take part (pairs of two valid items only, or, with
    ``either``, pairs with at least one). Returns
    (N,) float64, NaN where a row has no pair or either side is constant on
    its pairs (tau-b is undefined there, as in :func:`scipy.stats.kendalltau`).
    """
    n = x.shape[1]
    iu, ju = np.triu_indices(n, k=1)
    sx = np.sign(x[:, iu] - x[:, ju]).astype(np.int8)
    sy = np.sign(y[:, iu] - y[:, ju]).astype(np.int8)
    if valid is None:
        pair = np.ones(sx.shape, dtype=bool)
    elif either:
        pair = valid[:, iu] | valid[:, ju]
    else:
        pair = valid[:, iu] & valid[:, ju]
    n0 = pair.sum(axis=1, dtype=np.int64)  # pairs taking part
    s = np.where(pair, sx.astype(np.int16) * sy, 0).sum(axis=1, dtype=np.int64)  # n_c - n_d
    tx = (pair & (sx == 0)).sum(axis=1, dtype=np.int64)  # pairs tied in x
    ty = (pair & (sy == 0)).sum(axis=1, dtype=np.int64)  # pairs tied in y
    den = np.sqrt((n0 - tx).astype(np.float64) * (n0 - ty).astype(np.float64))
    with np.errstate(invalid="ignore", divide="ignore"):
        tau = np.where(den > 0, s / np.where(den > 0, den, 1.0), np.nan)
    return tau


def _check_scores_ranks(scores, ranks):
    scores = np.asarray(scores)
    ranks = np.asarray(ranks)
    if scores.ndim < 2:
        raise ConfigError(f"scores must have the affordances on the last axis, got shape {scores.shape}")
    if ranks.shape != scores.shape:
        raise ConfigError(f"ranks has shape {ranks.shape}, scores has shape {scores.shape}; they must match")
    if scores.shape[-1] < 2:
        raise ConfigError(f"need at least 2 affordances on the last axis, got {scores.shape[-1]}")
    if not np.issubdtype(scores.dtype, np.number) or scores.dtype == bool:
        raise ConfigError(f"scores must be real numbers, got dtype {scores.dtype}")
    ranks = _check_rank_values(ranks)
    s = scores.reshape(-1, scores.shape[-1])
    r = ranks.reshape(-1, ranks.shape[-1])
    return s, r


def _check_items(items) -> str:
    if items not in TAU_ITEMS:
        raise ConfigError(f"items must be one of {list(TAU_ITEMS)}, got {items!r}")
    return items


def pixel_kendall_tau(scores, ranks, chunk: int = 65536, items: str = "ranked") -> np.ndarray:
    """Kendall tau-b at each labelled pixel between scores and ranks.

    Parameters
    ----------
    scores : array_like, shape (..., A)
        Predicted scores of the ``A`` affordances (higher = more likely), for
        shmp the probabilities ``P[..., 1:]``.
    ranks : array_like of int, shape (..., A)
        Ground-truth ranks (1 = most likely, ties allowed, 9 = does not
        apply, 0 on background).
    chunk : int, default 65536
        Pixels processed at once (bounds the memory of the pair arrays).
    items : {"ranked", "ranked_vs_rest", "all"}, default "ranked"
        Which affordances a pixel's tau ranks. ``"ranked"``: only those the
        ground truth ranks there (ranks 1..8; "does not apply", 9, and 0 are
        left out), so that a prediction ordered as the human ranking scores
        exactly 1; a pixel with fewer than two ranked affordances has no pair
        to order and gets NaN. ``"ranked_vs_rest"``: the pairs with at least
        one ranked affordance, the others below every ranked one (pairs of
        two inapplicable affordances are not compared), so a pixel with a
        single ranked affordance asks whether it scores above the other six;
        a perfect order scores 1 here too. ``"all"``: all ``A`` affordances,
        "does not apply" taking part as a rank tied among itself (its
        ceiling is below 1, see :func:`kendall_tau`).

    Returns
    -------
    tau : ndarray of float64, shape (n_labelled,)
        tau-b of ``scores`` against ``-ranks`` at every pixel whose ranks are
        not all 0, in C order of the leading axes; NaN where it is undefined
        (no pair, or the scores or the ranks all tied on the pairs).
    mask : ndarray of bool, shape (...)
        Which pixels are labelled.

    See Also
    --------
    kendall_tau : the mean over pixels, and the choice of ``items``.
    """
    items = _check_items(items)
    s, r = _check_scores_ranks(scores, ranks)
    lead = np.asarray(scores).shape[:-1]
    labelled = (r != 0).any(axis=1)
    s = s[labelled]
    r = r[labelled]
    if np.issubdtype(s.dtype, np.floating) and not np.isfinite(s).all():
        raise ConfigError("scores contain NaN or infinite values on labelled pixels")
    chunk = max(1, int(chunk))
    out = np.empty(s.shape[0], dtype=np.float64)
    neg_r = -r.astype(np.int16)
    valid = None if items == "all" else (r >= 1) & (r < MAX_RANK)
    if items == "ranked_vs_rest":  # whatever is not ranked is one tie below every rank
        neg_r = np.where(valid, neg_r, -MAX_RANK).astype(np.int16)
    for a in range(0, s.shape[0], chunk):
        v = None if valid is None else valid[a:a + chunk]
        out[a:a + chunk] = _kendall_tau_b_rows(s[a:a + chunk], neg_r[a:a + chunk], v,
                                               either=items == "ranked_vs_rest")
    return out, labelled.reshape(lead)


def kendall_tau(scores, ranks, items: str = "ranked") -> float:
    """Mean Kendall rank correlation between predicted scores and GT ranks.

    Parameters
    ----------
    scores : array_like, shape (H, W, 7)
        Predicted affordance scores (higher = more likely), e.g. the
        probability maps of the seven affordances.
    ranks : array_like of int, shape (H, W, 7)
        Ground-truth ranks (``label_rank.mat``): 1 = most likely, ties
        allowed, 9 = does not apply, 0 on background.
    items : {"ranked", "ranked_vs_rest", "all"}, default "ranked"
        The affordances ranked at a pixel (default), the pairs with at least
        one of them, or all seven; see Notes and
        :func:`pixel_kendall_tau`.

    Returns
    -------
    float
        The mean over the labelled pixels (ranks not all 0) where tau is
        defined of Kendall's tau-b between ``scores`` and ``-ranks`` (so that
        1 means the predicted order agrees with the human ranking and -1 that
        it is reversed); NaN if no pixel remains.

    Raises
    ------
    ConfigError
        On shape mismatch, ranks outside ``0..9`` or an unknown ``items``.

    Notes
    -----
    tau-b with ties (Kendall 1945), as :func:`scipy.stats.kendalltau`:
    ``(n_c - n_d) / sqrt((n_0 - n_x)(n_0 - n_y))`` over the ``n_0`` pairs of
    the affordances taking part, ``n_x``, ``n_y`` the pairs tied in the
    scores and in the ranks. Vectorised over all pixels.

    Which affordances take part. The thesis ranks "the continuous affordance
    predictions at each pixel" and correlates them with the human ranking,
    which orders the affordances a part has ("rank affordances for each part
    with respect to the essential affordance category", section 3.6.2), and
    says tau approaches 1 as the ranks agree. With ``items="ranked"``
    (default) tau runs over exactly those: the affordances of rank 1..8 at
    the pixel ("does not apply", 9, and 0 left out). A prediction ordered as
    the ranking scores 1, the reverse order -1, and the thesis's 0.751
    (S-HMP) and 0.917 (CNN) are reachable. A pixel with a single ranked
    affordance has no pair to order: tau is undefined there (as MATLAB's
    ``corr(..., 'type', 'Kendall')`` of one item) and the pixel is left out
    of the mean, neither rewarding nor penalising whatever is predicted.
    ``items="ranked_vs_rest"`` scores such pixels too, by comparing the
    ranked affordances with the inapplicable ones (these below all ranked
    ones, not compared among themselves); it also reaches 1, but asks more
    than the thesis's text (an order of the inapplicable affordances'
    scores against the ranked ones, which the annotators never gave).

    ``items="all"`` reads all seven affordances, "does not apply" a rank
    tied among itself. Continuous scores have no ties, so
    ``n_x = 0`` while ``n_y`` counts the pairs of two inapplicable
    affordances, and tau-b cannot reach 1 even for a perfect order: at a
    pixel with one ranked affordance its maximum is
    ``6 / sqrt(21 x 6) = 0.53``, with two ``11 / sqrt(21 x 11) = 0.72``, and
    about 0.71 over the UMD rank maps, below the thesis's CNN.

    References
    ----------
    .. [1] Thesis, section 3.6.3 (``tau_k``, averaged over all pixels) and
       section 3.6.2 (the ranked labels).
    .. [2] M. G. Kendall, "The treatment of ties in ranking problems",
       Biometrika 33(3), 1945.

    Examples
    --------
    >>> import numpy as np
    >>> ranks = np.array([[[1, 9, 9, 2, 9, 9, 9]]])   # grasp first, contain second
    >>> kendall_tau(np.array([[[.6, .1, 0, .3, 0, 0, 0]]]), ranks)
    1.0
    >>> kendall_tau(np.array([[[.3, .1, 0, .6, 0, 0, 0]]]), ranks)
    -1.0
    """
    tau, _ = pixel_kendall_tau(scores, ranks, items=items)
    tau = tau[np.isfinite(tau)]
    return float(tau.mean()) if tau.size else float("nan")
