"""Evaluation measures of the thesis: class accuracy, F^w, R^w and Kendall tau.

Chapter 2 (section 2.7) reports the *average class accuracy* of the label
maps; chapter 3 (section 3.6.3) scores the per-affordance probability maps
with the weighted F-measure ``F^w_beta`` of Margolin et al. (eq. 3.3), its
rank-weighted version ``R^w_beta`` (eq. 3.4) and the per-pixel Kendall rank
correlation ``tau_k`` between predicted affordance scores and the human
rankings.

All functions take arrays for one image and return plain floats (or small
arrays); :class:`shmp.evaluation.Evaluation` accumulates them over a test set
under one of the evaluation protocols (:mod:`shmp.evaluation`).

One module on purpose, a little over 500 lines: the four measures are one
topic and share their input checks (and F^w and R^w the port of ``WFb.m``);
most of the length is the numpydoc with the thesis's equations.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shmp.core.labels import BACKGROUND, N_CLASSES, NOT_APPLICABLE_RANK
from shmp.core.errors import ConfigError

__all__ = [
    "weighted_fmeasure",
    "rank_weighted_fmeasure",
    "rank_weights",
    "kendall_tau",
    "pixel_kendall_tau",
    "TAU_ITEMS",
    "confusion_matrix",
    "per_class_accuracy",
    "class_accuracy",
    "class_accuracy_from_confusion",
]

#: MATLAB's ``eps`` (2^-52), the regulariser of WFb.m.
EPS: float = float(np.finfo(np.float64).eps)

#: Highest rank of the UMD rank maps (9 marks "does not apply").
MAX_RANK: int = NOT_APPLICABLE_RANK


def _gaussian_7x7_sigma5_1d() -> np.ndarray:
    """1-D factor of MATLAB's ``fspecial('gaussian', 7, 5)``.

    ``fspecial`` builds ``h = exp(-(x^2 + y^2) / (2 sigma^2))`` on the 7x7 grid
    ``-3..3`` and divides by its sum; that is the outer product of the
    normalised 1-D Gaussian below with itself (the ``h < eps * max(h)``
    clipping of ``fspecial`` removes nothing at sigma 5).
    """
    x = np.arange(-3, 4, dtype=np.float64)
    g = np.exp(-(x * x) / (2.0 * 5.0 * 5.0))
    return g / g.sum()


_G1 = _gaussian_7x7_sigma5_1d()


def _check_2d_pair(pred, gt, pred_name="pred", gt_name="gt"):
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    if pred.ndim != 2:
        raise ConfigError(f"{pred_name} must be a 2-D map, got shape {pred.shape}")
    if gt.shape != pred.shape:
        raise ConfigError(f"{gt_name} has shape {gt.shape}, {pred_name} has shape {pred.shape}; they must match")
    if not (np.issubdtype(pred.dtype, np.number) or pred.dtype == bool):
        raise ConfigError(f"{pred_name} must be numeric, got dtype {pred.dtype}")
    return pred, gt


def _check_unit_map(pred, name="pred") -> np.ndarray:
    p = pred.astype(np.float64, copy=False)
    if p.size:
        lo, hi = float(np.min(p)), float(np.max(p))
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ConfigError(f"{name} contains NaN or infinite values")
        if lo < 0.0 or hi > 1.0:
            hint = " (divide 8-bit maps by 255)" if hi <= 255 and hi > 1 else ""
            raise ConfigError(f"{name} must lie in [0, 1], got values in [{lo:g}, {hi:g}]{hint}")
    return p


def _check_beta(beta) -> float:
    beta = float(beta)
    if not (np.isfinite(beta) and beta > 0):
        raise ConfigError(f"beta must be a positive number, got {beta!r}")
    return beta


def _wfb(fg: np.ndarray, gt: np.ndarray, beta2: float) -> float:
    """WFb.m on validated input (``fg`` float64 in [0, 1], ``gt`` bool, not empty)."""
    dgt = gt.astype(np.float64)
    E = np.abs(fg - dgt)
    # [Dst, IDXT] = bwdist(dGT): distance to, and index of, the nearest GT pixel.
    dst, idx = ndimage.distance_transform_edt(~gt, return_indices=True)
    # Et(~GT) = Et(IDXT(~GT)): background takes the error of its nearest GT pixel.
    Et = E[idx[0], idx[1]]
    # EA = imfilter(Et, fspecial('gaussian', 7, 5)): correlation, zero padding,
    # 'same' size; the kernel is separable and symmetric.
    EA = ndimage.correlate1d(Et, _G1, axis=0, mode="constant", cval=0.0)
    EA = ndimage.correlate1d(EA, _G1, axis=1, mode="constant", cval=0.0)
    # MIN_E_EA(GT & EA < E) = EA(GT & EA < E)
    min_e_ea = np.where(gt & (EA < E), EA, E)
    # B(~GT) = 2 - exp(log(1 - 0.5) / 5 .* Dst(~GT)); B(GT) = 1
    B = np.where(gt, 1.0, 2.0 - np.exp(np.log(0.5) / 5.0 * dst))
    Ew = min_e_ea * B
    ew_gt = Ew[gt]
    TPw = dgt.sum() - ew_gt.sum()
    FPw = Ew[~gt].sum()
    R = 1.0 - ew_gt.mean()  # weighted recall
    P = TPw / (EPS + TPw + FPw)  # weighted precision
    return float((1.0 + beta2) * R * P / (EPS + R + beta2 * P))


def weighted_fmeasure(pred, gt, beta: float = 1.0) -> float:
    """Weighted F-measure ``F^w_beta`` of a continuous map against a binary mask.

    Parameters
    ----------
    pred : array_like, shape (H, W)
        Foreground map (for shmp: the probability of one affordance), real
        values in ``[0, 1]``.
    gt : ndarray of bool, shape (H, W)
        Ground-truth mask (for shmp: ``labels == k``).
    beta : float, default 1.0
        Weight of recall against precision; the thesis uses 1.

    Returns
    -------
    float
        ``F^w_beta`` in ``[0, 1]``; NaN when ``gt`` holds no pixel (such
        images are skipped by the evaluation).

    Raises
    ------
    ConfigError
        If the shapes differ, ``pred`` is not 2-D, not finite or outside
        ``[0, 1]``, ``gt`` is not boolean, or ``beta`` is not positive.

    Notes
    -----
    A line-by-line port of the authors' reference ``WFb.m`` (Margolin,
    Zelnik-Manor and Tal, CVPR 2014), eq. 3.3 of the thesis:

    - ``E = |pred - gt|``; every background pixel takes the error of its
      nearest ground-truth pixel (Euclidean distance transform with indices;
      ties between equidistant pixels are broken as
      :func:`scipy.ndimage.distance_transform_edt` breaks them);
    - the result is smoothed with MATLAB's ``fspecial('gaussian', 7, 5)`` by
      ``imfilter`` (correlation, zero padding, same size), and inside the
      ground truth the error becomes ``min(E, smoothed)`` (pixel dependency);
    - errors off the ground truth are weighted by
      ``B = 2 - exp(ln(0.5) / 5 * d)``, ``d`` the distance to the ground
      truth (pixel importance), ``B = 1`` on it;
    - ``TP^w = |gt| - sum(E^w on gt)``, ``FP^w = sum(E^w off gt)``,
      ``R^w = 1 - mean(E^w on gt)``, ``P^w = TP^w / (eps + TP^w + FP^w)`` and
      ``F^w = (1 + beta^2) R^w P^w / (eps + R^w + beta^2 P^w)``,
      ``eps = 2^-52``.

    ``WFb.m`` fixes ``Beta = 1`` and computes ``2 R P / (eps + R + P)``; its
    commented general form writes ``Beta`` (not ``Beta^2``) in the
    denominator. Here ``beta`` enters squared in both places, as in eq. 3.3
    and the paper; at ``beta = 1`` (the only value used) the two agree.
    Because of the zero padding, ground-truth pixels within 3 px of the image
    border get a smaller smoothed error, so an all-zero prediction of a mask
    that touches the border scores slightly above 0, exactly as in ``WFb.m``.

    References
    ----------
    .. [1] R. Margolin, L. Zelnik-Manor and A. Tal, "How to evaluate
       foreground maps?", CVPR 2014, pp. 248-255 (reference code ``WFb.m``).
    .. [2] Thesis, section 3.6.3, eq. 3.3.

    Examples
    --------
    >>> import numpy as np
    >>> gt = np.zeros((20, 20), bool); gt[5:15, 5:15] = True
    >>> round(weighted_fmeasure(gt.astype(float), gt), 6)
    1.0
    >>> weighted_fmeasure(np.zeros((20, 20)), gt)
    0.0
    """
    pred, gt = _check_2d_pair(pred, gt)
    if gt.dtype != bool:
        raise ConfigError(f"gt must be a boolean mask (e.g. labels == k), got dtype {gt.dtype}")
    beta = _check_beta(beta)
    fg = _check_unit_map(pred)
    if not gt.any():
        return float("nan")
    return _wfb(fg, gt, beta * beta)


def rank_weights(n_ranks: int = MAX_RANK) -> np.ndarray:
    """Weights ``w_r`` of eq. 3.4: ``w_r`` proportional to ``2^-(r-1)``, summing to 1.

    Parameters
    ----------
    n_ranks : int, default 9
        Number of ranks ``r = 1..n_ranks``.

    Returns
    -------
    ndarray of float64, shape (n_ranks,)
        ``w[r - 1]`` is the weight of rank ``r``.
    """
    n_ranks = int(n_ranks)
    if n_ranks < 1:
        raise ConfigError(f"n_ranks must be at least 1, got {n_ranks}")
    w = 0.5 ** np.arange(n_ranks, dtype=np.float64)
    return w / w.sum()


def rank_weighted_fmeasure(pred, ranks, beta: float = 1.0) -> float:
    """Rank-weighted F-measure ``R^w_beta`` of one affordance (eq. 3.4).

    Parameters
    ----------
    pred : array_like, shape (H, W)
        Probability map of one affordance, values in ``[0, 1]``.
    ranks : array_like of int, shape (H, W)
        The ground-truth rank of that affordance at each pixel (the
        affordance's slice of ``label_rank.mat``): 0 on background, 1 (most
        likely) to 9 (does not apply).
    beta : float, default 1.0
        As in :func:`weighted_fmeasure`.

    Returns
    -------
    float
        ``sum_r w_r F^w_beta(pred, ranks == r)`` over ``r = 1..9``, with
        ``w_r = 2^-(r-1) / sum_s 2^-(s-1)`` (:func:`rank_weights`); a rank
        with no pixel in the image contributes 0. An image without any
        ranked pixel therefore scores 0.

    Raises
    ------
    ConfigError
        On shape mismatch, a ``pred`` outside ``[0, 1]``, or ranks that are
        not integers in ``0..9``.

    Notes
    -----
    This follows the authors' evaluation of chapter 3: ``w_1 = 1`` (and all
    others 0) would reduce eq. 3.4 to eq. 3.3 on the top-ranked mask.
    Because empty ranks count 0 rather than being skipped, ``R^w`` is much
    smaller than ``F^w`` (Table 3.3 of the thesis).

    References
    ----------
    .. [1] Thesis, section 3.6.3, eq. 3.4.
    """
    pred, ranks = _check_2d_pair(pred, ranks, gt_name="ranks")
    ranks = _check_rank_values(ranks)
    beta = _check_beta(beta)
    fg = _check_unit_map(pred)
    w = rank_weights(MAX_RANK)
    total = 0.0
    for r in range(1, MAX_RANK + 1):
        mask = ranks == r
        if mask.any():
            total += w[r - 1] * _wfb(fg, mask, beta * beta)
    return float(total)


def _check_rank_values(ranks) -> np.ndarray:
    ranks = np.asarray(ranks)
    if ranks.dtype == bool or not np.issubdtype(ranks.dtype, np.integer):
        raise ConfigError(f"ranks must be an integer array (0 background, 1..{MAX_RANK}), got dtype {ranks.dtype}")
    if ranks.size and (ranks.min() < 0 or ranks.max() > MAX_RANK):
        raise ConfigError(f"ranks must lie in 0..{MAX_RANK}, got values in [{ranks.min()}, {ranks.max()}]")
    return ranks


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
        "does not apply" taking part as a rank tied among itself (the former
        definition; its ceiling is below 1, see :func:`kendall_tau`).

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
        one of them, or all seven (the former definition); see Notes and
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

    ``items="all"`` is the former reading: all seven affordances, "does not
    apply" a rank tied among itself. Continuous scores have no ties, so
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


def _check_label_pair(pred_labels, gt_labels, n_classes):
    pred = np.asarray(pred_labels)
    gt = np.asarray(gt_labels)
    if pred.shape != gt.shape:
        raise ConfigError(f"pred_labels has shape {pred.shape}, gt_labels has shape {gt.shape}; they must match")
    for name, a in (("pred_labels", pred), ("gt_labels", gt)):
        if a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
            raise ConfigError(f"{name} must be an integer label map, got dtype {a.dtype}")
        if a.size and (a.min() < 0 or a.max() >= n_classes):
            raise ConfigError(f"{name} must lie in 0..{n_classes - 1}, got values in [{a.min()}, {a.max()}]")
    return pred.ravel(), gt.ravel()


def confusion_matrix(pred_labels, gt_labels, n_classes: int = N_CLASSES) -> np.ndarray:
    """Pixel confusion matrix of a label map; add the results over images.

    Parameters
    ----------
    pred_labels, gt_labels : array_like of int, same shape
        Predicted and ground-truth label ids in ``0..n_classes - 1``.
    n_classes : int, default 8
        Number of label ids (background and the seven affordances).

    Returns
    -------
    ndarray of int64, shape (n_classes, n_classes)
        ``C[i, j]`` is the number of pixels of true class ``i`` predicted as
        ``j`` (rows: ground truth, as :func:`sklearn.metrics.confusion_matrix`).
    """
    n_classes = int(n_classes)
    if n_classes < 1:
        raise ConfigError(f"n_classes must be positive, got {n_classes}")
    p, g = _check_label_pair(pred_labels, gt_labels, n_classes)
    flat = g.astype(np.int64) * n_classes + p.astype(np.int64)
    return np.bincount(flat, minlength=n_classes * n_classes).reshape(n_classes, n_classes)


def _default_labels(include_background: bool, n_classes: int) -> np.ndarray:
    return np.array([k for k in range(n_classes) if include_background or k != BACKGROUND], dtype=np.int64)


def _recall_from_confusion(cm: np.ndarray, labels: np.ndarray) -> np.ndarray:
    support = cm.sum(axis=1).astype(np.float64)
    diag = np.diag(cm).astype(np.float64)
    out = np.full(labels.size, np.nan)
    present = support[labels] > 0
    out[present] = diag[labels][present] / support[labels][present]
    return out


def _check_labels_arg(labels, n_classes, include_background):
    if labels is None:
        return _default_labels(include_background, n_classes)
    lab = np.asarray(labels).ravel()
    if lab.size == 0 or not np.issubdtype(lab.dtype, np.integer) or lab.min() < 0 or lab.max() >= n_classes:
        raise ConfigError(f"labels must be a non-empty list of ids in 0..{n_classes - 1}, got {labels!r}")
    return lab.astype(np.int64)


def per_class_accuracy(pred_labels, gt_labels, labels=None, n_classes: int = N_CLASSES) -> np.ndarray:
    """Pixel accuracy (recall) of each class.

    Parameters
    ----------
    pred_labels, gt_labels : array_like of int, same shape
        Predicted and ground-truth label ids.
    labels : sequence of int, optional
        Classes to report, in this order; default all ``n_classes`` ids
        (background included).
    n_classes : int, default 8

    Returns
    -------
    ndarray of float64, shape (len(labels),)
        For class ``k``: the fraction of its ground-truth pixels predicted
        as ``k``; NaN for a class absent from ``gt_labels``.
    """
    cm = confusion_matrix(pred_labels, gt_labels, n_classes)
    lab = _check_labels_arg(labels, n_classes, include_background=True)
    return _recall_from_confusion(cm, lab)


def class_accuracy_from_confusion(cm, include_background: bool = False, labels=None) -> float:
    """Average class accuracy from an (accumulated) confusion matrix.

    Parameters
    ----------
    cm : array_like, shape (C, C)
        Pixel counts, rows ground truth (:func:`confusion_matrix`).
    include_background : bool, default False
        Whether the background class (id 0) enters the mean.
    labels : sequence of int, optional
        Classes to average over instead (overrides ``include_background``).

    Returns
    -------
    float
        Mean over the selected classes present in the ground truth (row sum
        > 0) of their recall ``C[k, k] / sum_j C[k, j]``; NaN if none is
        present.
    """
    cm = np.asarray(cm)
    if cm.ndim != 2 or cm.shape[0] != cm.shape[1]:
        raise ConfigError(f"cm must be a square matrix, got shape {cm.shape}")
    if cm.size and (not np.isfinite(cm).all() or cm.min() < 0):
        raise ConfigError("cm must hold non-negative finite counts")
    lab = _check_labels_arg(labels, cm.shape[0], include_background)
    acc = _recall_from_confusion(cm, lab)
    acc = acc[np.isfinite(acc)]
    return float(acc.mean()) if acc.size else float("nan")


def class_accuracy(pred_labels, gt_labels, include_background: bool = False, labels=None,
                   n_classes: int = N_CLASSES) -> float:
    """Average class accuracy, the measure of chapter 2.

    Parameters
    ----------
    pred_labels, gt_labels : array_like of int, same shape
        Predicted and ground-truth label ids (0 background, 1..7
        affordances).
    include_background : bool, default False
        If False (the default), the mean runs over the seven affordances
        only, background excluded: the thesis reports "average affordance
        accuracy" (Fig. 2.3, Table 2.2). If True, the background class is one
        more class in the mean.
    labels : sequence of int, optional
        Classes to average over instead (overrides ``include_background``).
    n_classes : int, default 8

    Returns
    -------
    float
        Mean, over the selected classes present in ``gt_labels``, of the
        per-class pixel accuracy (the recall ``TP_k / (TP_k + FN_k)``, i.e.
        :func:`sklearn.metrics.recall_score` with ``average='macro'`` on the
        present classes). Classes absent from the ground truth are left out;
        NaN if none is present.

    Notes
    -----
    Over a test set, pool the pixels first (add :func:`confusion_matrix`
    over the images and call :func:`class_accuracy_from_confusion`), which
    is what :class:`shmp.evaluation.Evaluation` does.

    References
    ----------
    .. [1] Thesis, section 2.7 ("we measure performance using average class
       accuracy").
    """
    cm = confusion_matrix(pred_labels, gt_labels, n_classes)
    return class_accuracy_from_confusion(cm, include_background=include_background, labels=labels)

