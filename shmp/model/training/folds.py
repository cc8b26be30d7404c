"""Tool-grouped folds: the final SVM and one per fold, their held-out unaries, and the CRF weight.

- :func:`grouped_folds`: frames split by tool (GroupKFold);
- :func:`fit_final_and_folds`: the final SVM and one SVM per fold, fitted
  together (independent fits, in processes with ``n_jobs``);
- :func:`calibrate_on_folds`: the folds' held-out decision values fit the
  final SVM's softmax temperature; the folds' unaries are then held out;
- :func:`choose_crf_weight`: the CRF weight ``w`` maximising the average
  class accuracy of the CRF labels on those held-out unaries, background
  excluded, the measure Table 2.2 reports (:func:`shmp.crf.select_crf_weight`).

"""

from __future__ import annotations

import numpy as np
from sklearn.model_selection import GroupKFold

from shmp.classify import unaries_from_proba
from shmp.core.parallel import fit_on_rows
from shmp.crf import DEFAULT_WEIGHT_GRID, select_crf_weight
from shmp.model.training.frames import CRFFrame, TrainingSet

__all__ = ["grouped_folds", "fit_final_and_folds", "calibrate_on_folds", "choose_crf_weight"]


def grouped_folds(frame_groups, n_splits: int) -> list:
    """``[(train frames, held-out frames), ...]``: GroupKFold over the frames' groups.

    ``n_splits`` is reduced to the number of groups (which must be >= 2).
    """
    k = min(int(n_splits), len(np.unique(frame_groups)))
    return list(GroupKFold(n_splits=k).split(np.zeros(len(frame_groups)), groups=frame_groups))


def fit_final_and_folds(new_classifier, ts: TrainingSet, folds, n_jobs=None) -> list:
    """The final SVM (all rows) and one SVM per fold (its training frames), uncalibrated.

    Parameters
    ----------
    new_classifier : callable
        Returns a new, seeded :class:`~shmp.classify.SuperpixelClassifier`.
    ts : TrainingSet
    folds : list
        From :func:`grouped_folds`.
    n_jobs : int or None
        Processes for the independent fits (:func:`shmp.core.parallel.fit_on_rows`).

    Returns
    -------
    list of SuperpixelClassifier
        The final one first, then one per fold.
    """
    rows = [None] + [ts.rows(tr) for tr, _ in folds]
    return fit_on_rows([new_classifier().set_params(calibration="none") for _ in rows], rows, ts.X, ts.y,
                       n_jobs=n_jobs, groups=ts.groups, sample_weight=ts.sample_weight)


def calibrate_on_folds(final, fold_models, folds, ts: TrainingSet, calibration: str) -> list:
    """Calibrate ``final`` on the folds' held-out decision values; held-out unaries per frame.

    With ``calibration="softmax"`` the final SVM's temperature is fitted on
    the decision values that each fold's SVM gives its held-out frames
    (:meth:`~shmp.classify.SuperpixelClassifier.calibrate`); every fold SVM
    then shares that temperature, so the unaries it gives its held-out
    frames are calibrated like the final model's.

    Returns
    -------
    list of ndarray, shape (n_f, 8)
        Held-out unaries ``-log P`` of each frame.
    """
    y = ts.y
    dec = np.full((len(y), len(final.classes_)), -1e3)
    seen = np.zeros(len(y), dtype=bool)
    pairs = [(fold, te) for (_, te), fold in zip(folds, fold_models)]
    D = [None] * len(ts.frame_groups)  # each frame's decision values: its features are read once
    for fold, te in pairs:
        cols = np.searchsorted(final.classes_, fold.classes_)
        for i in te:
            sl = slice(ts.bounds[i], ts.bounds[i + 1])
            D[i] = fold.decision_function(ts.frame_X[i])
            dec[sl, cols] = D[i] if ts.frame_rows is None else D[i][ts.frame_rows[i]]
            seen[sl] = np.isin(y[sl], fold.classes_)
    if calibration == "softmax":
        final.calibrate(dec, y, ts.sample_weight, seen)
        final.set_params(calibration="softmax")
    U = [None] * len(D)
    for fold, te in pairs:
        fold.temperature_ = final.temperature_
        for i in te:
            U[i] = unaries_from_proba(fold.proba_from_decision(D[i]))
    return U


def choose_crf_weight(unaries, features, frame_groups, grid=None, n_splits: int = 3,
                      include_background: bool = False):
    """The CRF weight of the best grouped-CV score on held-out unaries.

    Parameters
    ----------
    unaries : list of ndarray
        Held-out unaries per frame (:func:`calibrate_on_folds`).
    features : list of FrameFeatures or of CRFFrame
        The frames' graphs, eq. 2.4 weights and ground truth; a
        :class:`CRFFrame` holds them in a few kB (its label counts give the
        same scores as the pixels).
    frame_groups : ndarray of str
    grid : sequence of float or None
        Candidates (default :data:`shmp.crf.DEFAULT_WEIGHT_GRID`).
    n_splits : int
    include_background : bool, default False
        The score of a weight: average class accuracy of the CRF labels
        (pixels pooled per fold) over the seven affordances, background
        excluded (default), the "average affordance accuracy" that Table 2.2
        reports (:func:`shmp.evaluation.metrics.class_accuracy` with its default
        ``include_background=False``); or, if True, with the background as
        an eighth class. Without the background an
        affordance label spread into the background costs nothing, so a
        larger ``w`` is chosen where smoothing grows the parts; the
        criterion is nevertheless the thesis's measure, on which the CRF's
        effect is reported.

    Returns
    -------
    weight : float
    scores : ndarray, shape (len(grid), n_folds)
    grid : ndarray of float64
        The candidates, sorted (the rows of ``scores``).

    References
    ----------
    .. [1] Thesis, section 2.7 and Table 2.2 (average class accuracy).
    """
    grid = tuple(DEFAULT_WEIGHT_GRID if grid is None else grid)
    common = {"grid": grid, "n_splits": int(n_splits), "weights": [f.weights for f in features],
              "include_background": bool(include_background)}
    if all(isinstance(f, CRFFrame) for f in features):
        best, scores = select_crf_weight(unaries, features, None, None, frame_groups,
                                         label_counts=[f.label_counts for f in features], **common)
    else:
        best, scores = select_crf_weight(unaries, [f.graph for f in features], [f.segments for f in features],
                                         [f.labels for f in features], frame_groups, **common)
    return float(best), scores, np.array(sorted(float(g) for g in grid))
