"""From SVM decision values to probabilities and CRF unaries: a softmax with one fitted temperature.

The unary potential of eq. 2.3 is ``Phi(c_i|s_i) = -log P(c_i|s_i)``, with
probabilities clipped to at least :data:`P_MIN`.

"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar

__all__ = ["P_MIN", "unaries_from_proba", "softmax", "fit_temperature"]


#: Probabilities are clipped to at least this before taking -log (unaries <= 13.8).
P_MIN = 1e-6


def unaries_from_proba(proba) -> np.ndarray:
    """Unary potentials ``Phi(c_i|s_i) = -log P(c_i|s_i)`` of eq. 2.3.

    Probabilities are clipped to at least :data:`P_MIN` first, so a label
    of probability 0 costs ``-log P_MIN = 13.8`` rather than infinity.
    """
    return -np.log(np.maximum(proba, P_MIN))


def softmax(z, axis: int = -1) -> np.ndarray:
    """Numerically stable softmax."""
    z = np.asarray(z, dtype=np.float64)
    z = z - z.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def fit_temperature(decisions, y, sample_weight, classes, class_weight=None) -> float:
    """The softmax temperature that minimises the weighted NLL of held-out decision values.

    ``T = argmin_T - sum_i w_i log softmax(d_i / T)[y_i]`` over ``T`` in
    ``[1e-3, 1e3]`` (bounded scalar search on ``log T``), with each held-out
    sample weighted as the SVM weighs it: its sample weight times its class
    weight (``"balanced"``: ``n / (n_classes * count)``), normalised to sum 1.

    Parameters
    ----------
    decisions : ndarray, shape (n, len(classes))
        Held-out decision values (columns in the order of ``classes``).
    y : ndarray of int, shape (n,)
        True labels, each in ``classes``.
    sample_weight : ndarray, shape (n,)
    classes : ndarray of int
    class_weight : "balanced", dict or None

    Returns
    -------
    float
        1 when there is no sample.

    References
    ----------
    .. [1] C. Guo et al. "On Calibration of Modern Neural Networks", ICML 2017.
    """
    if len(y) == 0:
        return 1.0
    dec, y, sw = np.asarray(decisions, dtype=np.float64), np.asarray(y), np.asarray(sample_weight, dtype=np.float64)
    idx = np.searchsorted(classes, y)
    if class_weight == "balanced":
        cnt = np.bincount(idx, minlength=len(classes)).astype(np.float64)
        cw = len(y) / (len(classes) * np.maximum(cnt, 1))
        wts = sw * cw[idx]
    elif isinstance(class_weight, dict):
        wts = sw * np.array([float(class_weight.get(int(c), 1.0)) for c in classes])[idx]
    else:
        wts = sw
    wts = wts / wts.sum()

    def nll(logt):
        p = softmax(dec / np.exp(logt), axis=1)[np.arange(len(y)), idx]
        return -np.sum(wts * np.log(np.maximum(p, P_MIN)))

    res = minimize_scalar(nll, bounds=(np.log(1e-3), np.log(1e3)), method="bounded", options={"xatol": 1e-4})
    return float(np.exp(res.x))
