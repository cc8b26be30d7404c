"""Steps 1 to 6 of training, in order: the SVM of the superpixels and the CRF weight (:func:`fit_classifier_and_crf`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from shmp.classify.domains import AugmentedFrames, check_frame_domain, collapse_classifier
from shmp.core.errors import ConfigError
from shmp.model.training.budget import budget_rows, subsample_to_budget
from shmp.model.training.folds import calibrate_on_folds, choose_crf_weight, fit_final_and_folds, grouped_folds
from shmp.model.training.frames import drop_background, scan_frames, training_matrix

__all__ = ["FitSettings", "fit_classifier_and_crf"]


@dataclass(frozen=True)
class FitSettings:
    """How steps 1 to 6 fit the SVM and choose the CRF weight: the :class:`~shmp.model.SHMP` parameters they read.

    Attributes
    ----------
    seed : int
        Seeds the background draw (and the memory budget's).
    sample_weight, background_ratio, crf, crf_weight, crf_grid, cv, calibration, n_jobs
        As the :class:`~shmp.model.SHMP` parameters.
    crf_include_background : bool
        The criterion of :func:`choose_crf_weight`: average class accuracy
        without (default, Table 2.2's measure) or with the background class.
    memory : int or None
        Bytes for the training matrix and one SVM fit's copies of it
        (:func:`budget_rows`); None: no bound.
    """

    seed: int
    sample_weight: str = "purity"
    background_ratio: float | None = 4.0
    crf: bool = True
    crf_weight: object = "cv"
    crf_grid: object = None
    cv: int = 3
    calibration: str = "softmax"
    n_jobs: int | None = None
    crf_include_background: bool = False
    memory: int | None = None


def fit_classifier_and_crf(features, columns, new_classifier, settings: FitSettings, *, frame_weight=None,
                           info: dict | None = None, frame_domain=None, target_domain: int | None = None):
    """Steps 1 to 6: the SVM of the superpixels and the CRF weight, streamed over the frames.

    The frames are read three times, one at a time (so ``features`` may be
    a sequence that loads each frame when indexed, e.g.
    :meth:`shmp.experiments.bank.CachedFeatures.frames`): first their
    targets, weights and the CRF's few numbers per superpixel
    (:func:`scan_frames`), from which the background rows
    (:func:`drop_background`) and, beyond ``memory``, rows of every tool
    (:func:`subsample_to_budget`) are dropped; then the kept rows' features
    fill the one float32 training matrix (:func:`training_matrix`); last,
    each frame's held-out decision values (:func:`calibrate_on_folds`).
    Without a budget the model is the one the in-memory steps
    (:func:`training_set`, then :func:`drop_background`) give, to the byte.

    Parameters
    ----------
    features : sequence of FrameFeatures
        With ground-truth labels; indexed, never all held by this function.
    columns : ndarray of int
        Columns of the features the SVM uses.
    new_classifier : callable
        ``new_classifier(n_jobs=None)`` returns a new, seeded
        :class:`~shmp.classify.SuperpixelClassifier`.
    settings : FitSettings
        The SVM's, the background draw's, the CRF weight's and the memory
        budget's parameters.
    frame_weight : array-like of float, shape (n_frames,), optional
        Multiplies the weights of every superpixel of a frame (e.g. real
        frames weighed above synthetic ones); see :func:`training_set`.
    info : dict, optional
        Filled with ``n_rows`` (superpixels of the frames), ``n_weighted``
        (after the background draw), ``n_train`` (rows of the matrix),
        ``max_rows`` (the budget's, or None) and ``matrix_bytes``.
    frame_domain : array-like of int, shape (n_frames,), optional
        The domain of each frame (0: the reference, e.g. synthetic; 1: real
        frames). With more than one domain the SVM is trained on augmented
        features (:mod:`shmp.classify.domains`: weights shared by all frames
        plus a deviation per domain) and the returned classifier is that of
        ``target_domain`` (default: the highest), over the plain columns.
        The held-out unaries of the CRF weight search are those of each
        frame's own domain.

    Returns
    -------
    classifier : SuperpixelClassifier
    weight : float
        The CRF weight (0 without the CRF).
    scores, grid : ndarray or None
        :func:`choose_crf_weight`'s, when ``crf_weight="cv"``.

    Raises
    ------
    DataError
        A frame without ground-truth labels.
    ConfigError
        A ``memory`` too small for one training row.

    Warns
    -----
    UserWarning
        When every frame is of one tool: the CRF weight is then chosen on
        the unaries of the SVM's own training data.
    """
    columns = np.asarray(columns, dtype=np.intp)
    domains = check_frame_domain(frame_domain, len(features))
    if domains is not None:
        target = int(domains.max()) if target_domain is None else int(target_domain)
        if target not in domains:
            raise ConfigError(f"target_domain {target} is not among the frames' domains {np.unique(domains).tolist()}")
        features = AugmentedFrames(features, columns, domains, int(domains.max()) + 1)
        n_plain, columns = len(columns), np.arange(features.n_columns, dtype=np.intp)
        if info is not None:
            info.update(domains=np.bincount(domains).tolist(), target_domain=target)
    out = _fit_one_domain(features, columns, new_classifier, settings, frame_weight, info)
    if domains is None:
        return out
    return (collapse_classifier(out[0], n_plain, target), *out[1:])


def _fit_one_domain(features, columns, new_classifier, s: FitSettings, frame_weight, info):
    """:func:`fit_classifier_and_crf` on the frames as they are (one domain, or already augmented)."""
    seed, crf, crf_weight, cv, n_jobs = s.seed, s.crf, s.crf_weight, s.cv, s.n_jobs
    want_cv = bool(crf) and crf_weight == "cv"
    scan = scan_frames(features, s.sample_weight, frame_weight, crf_terms=want_cv)
    sw = drop_background(scan.y, scan.sample_weight, s.background_ratio, seed)
    n_weighted = int(np.count_nonzero(sw > 0))
    max_rows = None
    if s.memory is not None:
        share = want_cv and len(np.unique(scan.frame_groups)) >= 2
        n_fits = 1 + (len(grouped_folds(scan.frame_groups, cv)) if share else 0)
        max_rows = budget_rows(s.memory, len(columns), n_jobs, n_fits)
        sw = subsample_to_budget(sw, scan.frame_of_row, scan.frame_groups, max_rows, seed)
    ts = training_matrix(features, columns, scan, sw)
    if info is not None:
        info.update(n_rows=len(scan.y), n_weighted=n_weighted, n_train=len(ts.y), max_rows=max_rows,
                    matrix_bytes=int(ts.X.nbytes))
    # with the CRF weight chosen by grouped CV, the fold SVMs' held-out
    # decision values also calibrate the final SVM: one fit per fold
    share = want_cv and len(np.unique(ts.frame_groups)) >= 2
    if share:
        folds = grouped_folds(ts.frame_groups, cv)
        classifier, *fold_models = fit_final_and_folds(new_classifier, ts, folds, n_jobs=n_jobs)
    else:
        classifier = new_classifier(n_jobs=n_jobs).fit(ts.X, ts.y, groups=ts.groups, sample_weight=ts.sample_weight)
    if not crf:
        return classifier, 0.0, None, None
    if crf_weight != "cv":
        return classifier, float(crf_weight), None, None
    if share:
        U = calibrate_on_folds(classifier, fold_models, folds, ts, s.calibration)
    else:
        warnings.warn("one tool only: the CRF weight is chosen on in-sample unaries", stacklevel=3)
        U = [classifier.unaries(x) for x in ts.frame_X]
    return (classifier, *choose_crf_weight(U, scan.crf_frames, ts.frame_groups, grid=s.crf_grid, n_splits=cv,
                                           include_background=s.crf_include_background))
