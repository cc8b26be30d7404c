"""The CRF weight ``w`` of eq. 2.3, chosen by tool-grouped cross-validation.
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.model_selection import GroupKFold

from shmp.core.errors import ConfigError
from shmp.crf.inference import alpha_expansion
from shmp.crf.pairwise import pairwise_weights
from shmp.evaluation.metrics import class_accuracy_from_confusion, confusion_matrix

__all__ = ["DEFAULT_WEIGHT_GRID", "select_crf_weight"]


#: Grid of CRF weights ``w`` searched by :func:`select_crf_weight`.
DEFAULT_WEIGHT_GRID = (0.0, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0)


def select_crf_weight(unaries, graphs, segments, labels, groups, grid=DEFAULT_WEIGHT_GRID, n_splits: int = 3,
                      weights=None, include_background: bool = True, alpha: float = 1.0, beta: float = 0.05,
                      gamma: float = 0.125, label_counts=None):
    """Choose the CRF weight ``w`` by cross-validation grouped by tool.

    Parameters
    ----------
    unaries : list of ndarray, shape (n_f, 8)
        Per training frame, the unaries of its segments. They should be
        *held-out* unaries (from an SVM that did not see the frame's tool, as
        :func:`shmp.model.training.calibrate_on_folds` computes them); unaries of the
        SVM's own training data are over-confident and favour ``w = 0``.
    graphs : list of RegionGraph
    segments : list of ndarray of int, shape (H, W)
        Superpixel ids of each frame.
    labels : list of ndarray of uint8, shape (H, W)
        Ground-truth pixel labels.
    groups : sequence
        Group (tool) of each frame.
    grid : sequence of float
        Candidate weights.
    n_splits : int
        :class:`~sklearn.model_selection.GroupKFold` folds (reduced to the
        number of groups).
    weights : list of ndarray, optional
        Precomputed :func:`pairwise_weights` per frame.
    include_background : bool
        Whether background is one of the classes averaged (default True: an
        affordance-only mean would reward smoothing affordances into the
        background).
    label_counts : list of ndarray of int, shape (n_f, 8), optional
        Per frame, the pixels of each ground-truth label in each segment
        (:func:`shmp.classify.segment_label_counts`): the same scores
        without holding every frame's pixels (``segments`` and ``labels``
        are then not read and may be None).

    Returns
    -------
    best_w : float
        The grid value with the highest mean fold score (the smallest such
        value on ties).
    scores : ndarray, shape (len(grid), n_folds)
        Average class accuracy (pixels pooled within each fold's held-out
        frames) per weight and fold.

    Notes
    -----
    ``w`` is the only parameter of the CRF, so nothing is fitted inside a
    fold: each fold's held-out frames are labelled with every ``w`` and
    scored; the grouping makes each fold's score one over whole tools,
    and the fold-to-fold spread shows how stable the choice is.
    """

    n = len(unaries)
    if label_counts is not None:
        segments = labels = label_counts
    if not (len(graphs) == len(segments) == len(labels) == len(groups) == n):
        raise ConfigError("unaries, graphs, segments, labels and groups must have one entry per frame")
    if n == 0:
        raise ConfigError("no frames to select the CRF weight on")
    grid = sorted(float(g) for g in grid)
    if not grid or any(not np.isfinite(g) or g < 0 for g in grid):
        raise ConfigError(f"grid must hold finite weights >= 0, got {grid}")
    if weights is None:
        weights = [pairwise_weights(g, alpha, beta, gamma) for g in graphs]
    groups = np.asarray(groups)
    k = min(int(n_splits), len(np.unique(groups)))
    folds = list(GroupKFold(n_splits=k).split(np.zeros(n), groups=groups)) if k >= 2 else [(None, np.arange(n))]
    L = np.asarray(unaries[0]).shape[1]
    cms = np.zeros((len(grid), len(folds), L, L), dtype=np.int64)
    fold_of = np.empty(n, dtype=np.int64)
    for f, (_, te) in enumerate(folds):
        fold_of[te] = f
    for i in range(n):
        edges = np.asarray(graphs[i].edges)
        if label_counts is None:
            gt = np.asarray(labels[i])
            seg = np.asarray(segments[i])
        else:
            counts = np.asarray(label_counts[i], dtype=np.int64)
        for g, wv in enumerate(grid):
            c = alpha_expansion(unaries[i], edges, weights[i], wv)
            if label_counts is None:
                cms[g, fold_of[i]] += confusion_matrix(c[seg], gt, n_classes=L)
            else:  # M[l, c[s]] += C[s, l]: the same integers as the pixels' confusion
                np.add.at(cms[g, fold_of[i]].T, c, counts)
    scores = np.array([[class_accuracy_from_confusion(cms[g, f], include_background=include_background)
                        for f in range(len(folds))] for g in range(len(grid))])
    # a weight whose every fold score is NaN (no class present) gets -inf, silently
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Mean of empty slice", category=RuntimeWarning)
        mean = np.nanmean(scores, axis=1)
    mean = np.where(np.isnan(mean), -np.inf, mean)
    best = int(np.flatnonzero(mean >= mean.max() - 1e-12)[0])
    return grid[best], scores
