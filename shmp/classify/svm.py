"""Superpixel classification: linear SVM -> probabilities -> CRF unaries.

Section 2.5 of the thesis: "we first train a multi-class linear SVM using
spatially max-pooled M-HMP features extracted from superpixel segments. We
use the output of the SVM directly for the unary potential,
Phi(c_i|s_i) = -log P(c_i|s_i)" (eq. 2.3).

:func:`segment_targets` gives each superpixel its training label;
:class:`SuperpixelClassifier` standardises the features, fits a one-vs-rest
linear SVM with class weights, calibrates its decision values into
probabilities over all :data:`~shmp.core.labels.N_CLASSES` labels and returns
the unaries.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.model_selection import GroupKFold, StratifiedKFold
from sklearn.svm import LinearSVC
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from shmp.classify.temperature import fit_temperature, softmax, unaries_from_proba
from shmp.core.errors import ConfigError, ModelFileError
from shmp.core.labels import N_CLASSES
from shmp.core.parallel import fit_on_rows

__all__ = ["SuperpixelClassifier"]


class SuperpixelClassifier(ClassifierMixin, BaseEstimator):
    """Linear SVM over pooled superpixel features with calibrated probabilities.

    Parameters
    ----------
    C : float
        SVM regularisation (liblinear ``C``; larger fits harder); the thesis
        does not state its value. The default 0.01 on standardised features,
        solved in the dual (coordinate descent, tol 1e-3), trains in seconds
        on the demo data where the primal Newton solver took minutes, and
        scored higher held-out balanced accuracy there than 0.1 (0.63 vs
        0.59 on the category-split test superpixels).
    class_weight : "balanced", dict or None
        Per-class weights; ``"balanced"`` (default) weighs each class by
        ``n_samples / (n_classes * count)`` so rare affordances count as much
        as the background.
    calibration : {"softmax", "none"}
        How decision values become probabilities (see Notes).
    cv : int
        Folds for fitting the temperature (grouped by ``groups`` when given).
    max_iter : int
        liblinear iterations.
    random_state : int, RandomState or None
        Seeds liblinear's coordinate order and the folds.
    n_jobs : int or None
        Worker processes for the calibration folds' SVMs and the final SVM,
        which are independent fits; None or 1: one after the other in this
        process, -1: all cores. The result does not depend on it.

    Attributes
    ----------
    classes_ : ndarray of int
        Labels present in training (a subset of 0..7).
    mean_, scale_ : ndarray, shape (n_features,)
        Feature standardisation (``scale_`` is 1 for constant features).
    coef_ : ndarray, shape (n_classes_seen, n_features)
        Weights on the standardised features (one row per class; for two
        classes the rows are ``-w/2, +w/2`` of the binary SVM).
    intercept_ : ndarray, shape (n_classes_seen,)
    temperature_ : float
        Softmax temperature T of the calibration.
    n_features_in_ : int

    Notes
    -----
    **Calibration.** Probabilities are a multinomial softmax over the
    one-vs-rest decision values, ``P(c|s) = softmax(f_c(s) / T)``, with a
    single temperature ``T`` fitted by minimising the negative log-likelihood
    of *held-out* decision values: the data are split into ``cv`` folds
    (:class:`~sklearn.model_selection.GroupKFold` over ``groups``, i.e. tools,
    so views of one tool never sit on both sides; stratified folds without
    groups), an SVM fitted on each training side scores its held-out side,
    and ``T`` is fitted on all the held-out scores (weighted by
    ``sample_weight`` and the class weights). The final SVM is then refitted
    on all the data. Unlike Platt scaling per class this keeps one extra
    number to store, preserves the SVM's ranking of classes (argmax P = argmax
    of the decision values) and sums to one by construction.
    ``calibration="none"`` uses ``T = 1``.

    Labels not seen in training get probability 0 in the 8-column output of
    :meth:`predict_proba`; :meth:`unaries` clips every probability to at
    least :data:`P_MIN` = 1e-6 before ``-log``, so unseen labels cost
    ``-log 1e-6 = 13.8`` and the CRF never picks them unless forced.

    Its numerical steps are the module's functions (:func:`segment_targets`,
    :func:`fit_temperature`) and scikit-learn's ``LinearSVC``.

    References
    ----------
    .. [1] Thesis, section 2.5, eq. 2.3 (unary potential).
    .. [2] C. Guo et al. "On Calibration of Modern Neural Networks", ICML 2017
       (temperature scaling).
    """

    def __init__(self, C: float = 0.01, class_weight="balanced", calibration: str = "softmax", cv: int = 3,
                 max_iter: int = 500, random_state=None, n_jobs=None):
        self.C = C
        self.class_weight = class_weight
        self.calibration = calibration
        self.cv = cv
        self.max_iter = max_iter
        self.random_state = random_state
        self.n_jobs = n_jobs

    # ------------------------------------------------------------------ fitting
    def _validate_params(self):
        if not (isinstance(self.C, (int, float)) and self.C > 0):
            raise ConfigError(f"C must be a positive number, got {self.C!r}")
        if self.calibration not in ("softmax", "none"):
            raise ConfigError(f"calibration must be 'softmax' or 'none', got {self.calibration!r}")
        if not (isinstance(self.cv, (int, np.integer)) and self.cv >= 2):
            raise ConfigError(f"cv must be an int >= 2, got {self.cv!r}")
        if not (self.class_weight is None or self.class_weight == "balanced" or isinstance(self.class_weight, dict)):
            raise ConfigError(f"class_weight must be 'balanced', a dict or None, got {self.class_weight!r}")
        if not (self.n_jobs is None or (isinstance(self.n_jobs, (int, np.integer)) and self.n_jobs != 0)):
            raise ConfigError(f"n_jobs must be None or a non-zero int, got {self.n_jobs!r}")

    @staticmethod
    def _check_X(X, n_features=None, dtype=np.float64) -> np.ndarray:
        """``X`` checked, as ``dtype`` (None: float32 and float64 kept as they are, no copy)."""
        X = np.asarray(X)
        if dtype is not None or X.dtype not in (np.float32, np.float64):
            X = np.asarray(X, dtype=np.float64 if dtype is None else dtype)
        if X.ndim != 2:
            raise ConfigError(f"X must be 2-D (n_segments, n_features), got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ConfigError("X has NaN or inf values")
        if n_features is not None and X.shape[1] != n_features:
            raise ConfigError(f"X has {X.shape[1]} features, the classifier was fitted with {n_features}")
        return X

    def _svm(self, seed):
        cw = self.class_weight
        if isinstance(cw, dict):
            cw = {int(k): float(v) for k, v in cw.items()}
        return LinearSVC(C=float(self.C), class_weight=cw, max_iter=int(self.max_iter), dual=True,
                         random_state=seed, tol=1e-3)

    @staticmethod
    def _full_decision(svm, Xs, classes) -> np.ndarray:
        """Decision values with one column per entry of ``classes``."""
        d = svm.decision_function(Xs)
        k = len(svm.classes_)
        if k == 2:
            d = np.stack([-d / 2.0, d / 2.0], axis=1)
        out = np.full((len(Xs), len(classes)), -1e3)
        cols = np.searchsorted(classes, svm.classes_)
        out[:, cols] = d.reshape(len(Xs), k)
        return out

    def fit(self, X, y, groups=None, sample_weight=None):
        """Standardise, calibrate on held-out folds, fit the final SVM.

        Parameters
        ----------
        X : array-like, shape (n_segments, n_features)
            Pooled superpixel features.
        y : array-like of int, shape (n_segments,)
            Labels in 0..7.
        groups : array-like, shape (n_segments,), optional
            Group (tool) of each sample, for the calibration folds.
        sample_weight : array-like, shape (n_segments,), optional
            E.g. segment purity (see :func:`segment_targets`).

        Returns
        -------
        self

        Raises
        ------
        ConfigError
            Bad parameters, bad shapes, NaN features or labels outside 0..7.
        """
        self._validate_params()
        X = self._check_X(X, dtype=None)  # float32 features stay float32 until the weighted rows are taken
        y = np.asarray(y).astype(np.int64).ravel()
        if len(y) != len(X):
            raise ConfigError(f"X has {len(X)} rows but y has {len(y)}")
        if len(y) == 0:
            raise ConfigError("no training samples")
        if y.min() < 0 or y.max() >= N_CLASSES:
            raise ConfigError(f"labels must lie in 0..{N_CLASSES - 1}")
        sw = np.ones(len(y)) if sample_weight is None else np.asarray(sample_weight, dtype=np.float64).ravel()
        if len(sw) != len(y) or np.any(sw < 0) or not np.all(np.isfinite(sw)):
            raise ConfigError("sample_weight must be finite, >= 0 and one per sample")
        keep = sw > 0
        # memory: only the weighted rows are cast to float64 (a new array, standardised in place below)
        X = X.astype(np.float64) if keep.all() else X[keep].astype(np.float64, copy=False)
        y, sw = y[keep], sw[keep]
        if groups is not None:
            groups = np.asarray(groups).ravel()
            if len(groups) != len(keep):
                raise ConfigError("groups must have one entry per sample")
            groups = groups[keep]
        rng = check_random_state(self.random_state)
        seed = int(rng.randint(np.iinfo(np.int32).max))

        self.n_features_in_ = X.shape[1]
        self.classes_ = np.unique(y)
        mean = X.mean(axis=0)
        std = X.std(axis=0)
        scale = np.where(std > 1e-12, std, 1.0)
        self.mean_, self.scale_ = mean, scale
        Xs = X  # this method's own copy: standardised in place, the same values as (X - mean) / scale
        Xs -= mean
        Xs /= scale

        if len(self.classes_) == 1:
            self.coef_ = np.zeros((1, X.shape[1]))
            self.intercept_ = np.zeros(1)
            self.temperature_ = 1.0
            return self

        self.temperature_ = 1.0
        folds = self._calibration_folds(Xs, y, groups, seed) if self.calibration == "softmax" else []
        # the folds' SVMs and the final one are independent: fitted together
        rows = [tr for tr, _ in folds] + [None]
        svms = fit_on_rows([self._svm(seed) for _ in rows], rows, Xs, y, n_jobs=self.n_jobs, sample_weight=sw)
        svm = svms[-1]
        if folds:
            self.temperature_ = self._temperature_from_folds(folds, svms[:-1], Xs, y, sw)
        if len(self.classes_) == 2:
            w = svm.coef_.ravel()
            self.coef_ = np.stack([-w / 2.0, w / 2.0])
            self.intercept_ = np.array([-svm.intercept_[0] / 2.0, svm.intercept_[0] / 2.0])
        else:
            self.coef_ = svm.coef_.copy()
            self.intercept_ = svm.intercept_.copy()
        return self

    def _calibration_folds(self, Xs, y, groups, seed) -> list:
        """``[(train rows, held-out rows), ...]`` of the temperature fit (see class Notes).

        Folds whose training side holds fewer than two classes are left out.
        """
        classes = self.classes_
        n_splits = self.cv
        if groups is not None:
            n_splits = min(n_splits, len(np.unique(groups)))
            splitter = GroupKFold(n_splits=n_splits) if n_splits >= 2 else None
            split_args = (Xs, y, groups)
        else:
            min_count = np.bincount(np.searchsorted(classes, y)).min()
            n_splits = min(n_splits, int(min_count))
            splitter = StratifiedKFold(n_splits, shuffle=True, random_state=seed) if n_splits >= 2 else None
            split_args = (Xs, y)
        if splitter is None:
            return []
        return [(tr, te) for tr, te in splitter.split(*split_args) if len(np.unique(y[tr])) >= 2]

    def _temperature_from_folds(self, folds, svms, Xs, y, sw) -> float:
        """Temperature minimising the NLL of the folds' held-out decision values."""
        dec = np.zeros((len(y), len(self.classes_)))
        usable = np.zeros(len(y), dtype=bool)
        for (tr, te), svm in zip(folds, svms):
            dec[te] = self._full_decision(svm, Xs[te], self.classes_)
            # a held-out sample of a class its fold never saw says nothing about T
            usable[te] = np.isin(y[te], svm.classes_)
        return self._temperature_from_decisions(dec, y, sw, usable)

    def _temperature_from_decisions(self, dec, y, sw, usable=None) -> float:
        """The temperature minimising the weighted NLL of held-out decision values."""
        if usable is None:
            usable = np.ones(len(y), dtype=bool)
        return fit_temperature(dec[usable], y[usable], sw[usable], self.classes_, self.class_weight)

    def calibrate(self, decisions, y, sample_weight=None, seen=None):
        """Set ``temperature_`` from held-out decision values (e.g. of grouped folds).

        Parameters
        ----------
        decisions : ndarray, shape (n, len(classes_))
            Held-out :meth:`decision_function` values of fold models.
        y : ndarray of int, shape (n,)
        sample_weight : ndarray, shape (n,), optional
        seen : ndarray of bool, shape (n,), optional
            False where the sample's fold never trained on its class.

        Returns
        -------
        self
        """
        check_is_fitted(self, "coef_")
        y = np.asarray(y).astype(np.int64).ravel()
        sw = np.ones(len(y)) if sample_weight is None else np.asarray(sample_weight, dtype=np.float64).ravel()
        ok = np.isin(y, self.classes_) & (sw > 0)
        if seen is not None:
            ok &= np.asarray(seen, dtype=bool)
        self.temperature_ = self._temperature_from_decisions(np.asarray(decisions, dtype=np.float64), y, sw, ok)
        return self

    # --------------------------------------------------------------- inference
    def decision_function(self, X) -> np.ndarray:
        """Decision values on standardised features, shape (n, n_classes_seen)."""
        check_is_fitted(self, "coef_")
        X = self._check_X(X, self.n_features_in_)
        return ((X - self.mean_) / self.scale_) @ self.coef_.T + self.intercept_

    def predict_proba(self, X) -> np.ndarray:
        """Calibrated probabilities over all 8 labels, shape (n, 8), float64.

        Columns are label ids 0..7; labels unseen in training get 0.
        """
        return self.proba_from_decision(self.decision_function(X))

    def proba_from_decision(self, d) -> np.ndarray:
        """:meth:`predict_proba` from decision values already computed (:meth:`decision_function`).

        Training computes each frame's decision values once, before the
        calibration's temperature is known, and its unaries from them.
        """
        check_is_fitted(self, "coef_")
        p = softmax(np.asarray(d) / self.temperature_, axis=1)
        out = np.zeros((len(p), N_CLASSES))
        out[:, self.classes_] = p
        return out

    def predict(self, X) -> np.ndarray:
        """Most probable label id per sample."""
        return np.argmax(self.predict_proba(X), axis=1)

    def unaries(self, X) -> np.ndarray:
        """Unary potentials ``Phi = -log max(P, P_MIN)``, shape (n, 8) (eq. 2.3; :func:`unaries_from_proba`)."""
        return unaries_from_proba(self.predict_proba(X))

    # ------------------------------------------------------------ (de)serialise
    def get_state(self) -> tuple[dict, dict]:
        """Fitted state as plain arrays and JSON metadata (for model files)."""
        check_is_fitted(self, "coef_")
        arrays = {
            "classes": np.asarray(self.classes_, dtype=np.int64),
            "mean": np.asarray(self.mean_, dtype=np.float64),
            "scale": np.asarray(self.scale_, dtype=np.float64),
            "coef": np.asarray(self.coef_, dtype=np.float64),
            "intercept": np.asarray(self.intercept_, dtype=np.float64),
        }
        cw = self.class_weight
        if isinstance(cw, dict):
            cw = {str(int(k)): float(v) for k, v in cw.items()}
        meta = {
            "params": {"C": float(self.C), "class_weight": cw, "calibration": self.calibration,
                       "cv": int(self.cv), "max_iter": int(self.max_iter),
                       "random_state": self.random_state if isinstance(self.random_state, (int, type(None))) else None},
            "temperature": float(self.temperature_),
        }
        return arrays, meta

    @classmethod
    def from_state(cls, arrays: dict, meta: dict) -> SuperpixelClassifier:
        """Rebuild a fitted classifier from :meth:`get_state` output."""
        try:
            params = dict(meta["params"])
            if isinstance(params.get("class_weight"), dict):
                params["class_weight"] = {int(k): v for k, v in params["class_weight"].items()}
            clf = cls(**params)
            clf.classes_ = np.asarray(arrays["classes"], dtype=np.int64)
            clf.mean_ = np.asarray(arrays["mean"], dtype=np.float64)
            clf.scale_ = np.asarray(arrays["scale"], dtype=np.float64)
            clf.coef_ = np.asarray(arrays["coef"], dtype=np.float64)
            clf.intercept_ = np.asarray(arrays["intercept"], dtype=np.float64)
            clf.temperature_ = float(meta["temperature"])
        except (KeyError, TypeError, ValueError) as e:
            raise ModelFileError(None, f"classifier state incomplete or invalid: {e!r}") from None
        clf.n_features_in_ = clf.mean_.shape[0]
        if clf.coef_.shape != (len(clf.classes_), clf.n_features_in_) or clf.intercept_.shape != (len(clf.classes_),):
            raise ModelFileError(None, "classifier arrays have inconsistent shapes")
        return clf
