"""Average class accuracy of label maps (thesis section 2.7), from the confusion matrix.
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import BACKGROUND, N_CLASSES

__all__ = ["confusion_matrix", "per_class_accuracy", "class_accuracy_from_confusion", "class_accuracy"]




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
