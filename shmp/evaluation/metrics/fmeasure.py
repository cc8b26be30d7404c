"""The weighted F-measure ``F^w_beta`` of Margolin et al. (thesis eq. 3.3) and its rank-weighted version ``R^w_beta`` (eq. 3.4).

A port of the authors' ``WFb.m``: the per-affordance probability map of one
image against its binary ground truth, errors weighted by their distance to
the ground truth's boundary.

"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shmp.core.errors import ConfigError
from shmp.core.labels import NOT_APPLICABLE_RANK

__all__ = ["EPS", "MAX_RANK", "weighted_fmeasure", "weighted_fmeasure_maps", "rank_weights", "rank_weighted_fmeasure"]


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


_G1 = _gaussian_7x7_sigma5_1d()


def _mask_terms(gt: np.ndarray):
    """The parts of WFb.m that depend on the mask only: the mask, the index of every pixel's nearest mask
    pixel and the pixel importance ``B``."""
    # [Dst, IDXT] = bwdist(dGT): distance to, and index of, the nearest GT pixel.
    dst, idx = ndimage.distance_transform_edt(~gt, return_indices=True)
    # B(~GT) = 2 - exp(log(1 - 0.5) / 5 .* Dst(~GT)); B(GT) = 1
    B = np.where(gt, 1.0, 2.0 - np.exp(np.log(0.5) / 5.0 * dst))
    return gt, idx, B


def _wfb_terms(fg: np.ndarray, terms, beta2: float) -> float:
    """WFb.m of ``fg`` (float64 in [0, 1]) against the mask of ``terms`` (:func:`_mask_terms`)."""
    gt, idx, B = terms
    dgt = gt.astype(np.float64)
    E = np.abs(fg - dgt)
    # Et(~GT) = Et(IDXT(~GT)): background takes the error of its nearest GT pixel.
    Et = E[idx[0], idx[1]]
    # EA = imfilter(Et, fspecial('gaussian', 7, 5)): correlation, zero padding,
    # 'same' size; the kernel is separable and symmetric.
    EA = ndimage.correlate1d(Et, _G1, axis=0, mode="constant", cval=0.0)
    EA = ndimage.correlate1d(EA, _G1, axis=1, mode="constant", cval=0.0)
    # MIN_E_EA(GT & EA < E) = EA(GT & EA < E)
    min_e_ea = np.where(gt & (EA < E), EA, E)
    Ew = min_e_ea * B
    ew_gt = Ew[gt]
    TPw = dgt.sum() - ew_gt.sum()
    FPw = Ew[~gt].sum()
    R = 1.0 - ew_gt.mean()  # weighted recall
    P = TPw / (EPS + TPw + FPw)  # weighted precision
    return float((1.0 + beta2) * R * P / (EPS + R + beta2 * P))


def _wfb(fg: np.ndarray, gt: np.ndarray, beta2: float) -> float:
    """WFb.m on validated input (``fg`` float64 in [0, 1], ``gt`` bool, not empty)."""
    return _wfb_terms(fg, _mask_terms(gt), beta2)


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


def weighted_fmeasure_maps(preds, gt, beta: float = 1.0) -> np.ndarray:
    """:func:`weighted_fmeasure` of several maps against one mask, its distance transform computed once.

    For scoring candidates (temperatures, thresholds, offsets) of one
    image's map: the result equals ``[weighted_fmeasure(p, gt, beta) for p
    in preds]``, but the Euclidean distance transform of ``gt`` and the pixel
    importance are computed once for all of them.

    Parameters
    ----------
    preds : iterable of array_like, each of shape (H, W)
        Foreground maps with values in ``[0, 1]`` (e.g. an (n, H, W) array);
        taken one at a time, so a generator keeps one map in memory.
    gt : ndarray of bool, shape (H, W)
    beta : float, default 1.0

    Returns
    -------
    ndarray of float64, shape (n,)
        NaN for every map when ``gt`` holds no pixel.

    Raises
    ------
    ConfigError
        As :func:`weighted_fmeasure`, naming the map.
    """
    gt = np.asarray(gt)
    if gt.ndim != 2:
        raise ConfigError(f"gt must be a 2-D mask, got shape {gt.shape}")
    if gt.dtype != bool:
        raise ConfigError(f"gt must be a boolean mask (e.g. labels == k), got dtype {gt.dtype}")
    beta2 = _check_beta(beta) ** 2
    terms = _mask_terms(gt) if gt.any() else None
    out = []
    for i, pred in enumerate(preds):
        pred, _ = _check_2d_pair(pred, gt, pred_name=f"preds[{i}]")
        fg = _check_unit_map(pred, f"preds[{i}]")
        out.append(float("nan") if terms is None else _wfb_terms(fg, terms, beta2))
    return np.asarray(out, dtype=np.float64)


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
