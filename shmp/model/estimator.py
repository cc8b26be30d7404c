"""The S-HMP estimator: geometry, superpixels, HMP, SVM and CRF in one object.

:class:`SHMP` follows scikit-learn: ``__init__`` stores parameters, ``fit``
learns (``encoder_``, ``classifier_``, ``crf_weight_``), ``predict`` /
``predict_proba`` / ``predict_parts`` work on one :class:`~shmp.io.Frame`,
:meth:`SHMP.save` / :meth:`SHMP.load` use the no-pickle model file of
:mod:`shmp.model.file`. The training steps are the plain functions of
:mod:`shmp.model.training`; per-frame extraction is
:mod:`shmp.model.frame_features`.
"""

from __future__ import annotations

import tempfile
from functools import partial

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from shmp.classify import SuperpixelClassifier, unaries_from_proba
from shmp.core.errors import ConfigError, DataError
from shmp.core.features import resolve_features
from shmp.core.options import memory_bytes
from shmp.core.params import check_params
from shmp.crf import alpha_expansion, crf_marginals
from shmp.evaluation import Evaluation
from shmp.geometry import ROI_MODES
from shmp.io.dataset import data_manifest
from shmp.io.frame import Frame
from shmp.model import training
from shmp.model.file import read_shmp, write_shmp
from shmp.model.frame_features import FrameFeatures, SpilledFeatures, _features_and_geometry, extract_frames
from shmp.model.prediction import Prediction

__all__ = ["SHMP", "TRAINING_CHECK_FRAMES"]

#: Training frames :meth:`SHMP.fit` labels with the fitted model (:meth:`SHMP.training_check`).
TRAINING_CHECK_FRAMES = 4


def _as_sequence(frames):
    if hasattr(frames, "__len__") and hasattr(frames, "__getitem__"):
        return frames
    return list(frames)


def _is_shape(shape) -> bool:
    try:
        h, w = shape
    except (TypeError, ValueError):
        return False
    return all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1 for v in (h, w))


def _check_params(est):
    """The raw kinds of an :class:`SHMP`'s ``features``; :class:`ConfigError` for a bad parameter."""
    kinds = resolve_features(est.features)
    cw, br, df = est.crf_weight, est.background_ratio, est.dict_frames
    checks = [
        ("crf", isinstance(est.crf, (bool, np.bool_)), "True or False"),
        ("crf_weight", cw == "cv" or (isinstance(cw, (int, float, np.floating)) and not isinstance(cw, bool)
                                      and np.isfinite(cw) and cw >= 0), "'cv' or a number >= 0"),
        ("n_segments", isinstance(est.n_segments, (int, np.integer)) and est.n_segments >= 1, "a positive int"),
        ("segment_reference", est.segment_reference is None or _is_shape(est.segment_reference),
         "None or a frame size (H, W)"),
        ("crf_proba", isinstance(est.crf_proba, (bool, np.bool_)), "True or False"),
        ("feature_layers", est.feature_layers in training.FEATURE_LAYERS, f"one of {training.FEATURE_LAYERS}"),
        ("roi", est.roi in ROI_MODES, f"one of {ROI_MODES}"),
        ("background_ratio", br is None or (isinstance(br, (int, float)) and not isinstance(br, bool) and br > 0),
         "a positive number or None"),
        ("sample_weight", est.sample_weight in ("purity", "pixels", "none"), "'purity', 'pixels' or 'none'"),
        ("cv", isinstance(est.cv, (int, np.integer)) and est.cv >= 2, "an int >= 2"),
        ("dict_frames", df is None or (isinstance(df, (int, np.integer)) and df >= 1), "a positive int or None"),
        ("n_jobs", isinstance(est.n_jobs, (int, np.integer)) and est.n_jobs != 0, "a non-zero int"),
    ]
    check_params(est, checks)
    memory_bytes(est.memory)  # ConfigError naming memory
    return kinds


class SHMP(BaseEstimator):
    """Superpixel hierarchical matching pursuit for tool-part affordances.

    Parameters
    ----------
    features : str or sequence of str
        Raw features to code: ``"all"`` (gray, depth, normal, curvature),
        ``"appearance"`` (rgb, gray), ``"geometry"`` (depth, normal,
        curvature) or any list of kinds (see :func:`shmp.core.features.resolve_features`).
    crf : bool
        Refine the SVM labels with the CRF of eq. 2.3.
    crf_weight : "cv" or float
        The CRF weight ``w``: chosen by cross-validation on the training data
        grouped by tool (:func:`shmp.crf.select_crf_weight`), or fixed.
    crf_grid : sequence of float or None
        Candidates for ``"cv"`` (default :data:`shmp.crf.DEFAULT_WEIGHT_GRID`).
    crf_proba : bool, default True
        With the CRF, the probability maps (:meth:`predict_proba`, the maps
        that F^w, R^w and tau score) are the CRF's marginals
        (:func:`shmp.crf.crf_marginals`, mean-field on the energy whose
        minimiser gives the labels), so "All + CRF" is scored on what the CRF
        produces; False keeps the SVM's calibrated probabilities.
    feature_layers : {"tops", "all"}, default "tops"
        Which HMP layers a superpixel's feature takes
        (:func:`shmp.model.training.encoder_columns`): the top layer of
        each path (P1's layer 2, P2's layer 3), as M-HMP concatenates its
        paths; 4,600 dimensions for *All* at the thesis architecture, as
        section 2.7.1 reports; or ``"all"`` layers, layer 1 included (5,050).
    hmp_preset : {"thesis", "demo", "tiny"}
        Architecture of the HMP encoder (:class:`shmp.hmp.HMPEncoder`).
    roi : {None, "auto", "support-plane"}, default None
        Code only the superpixels touching the points off the dominant
        support plane and label the rest background
        (:func:`shmp.model.frame_features.extract_frame_features`): the
        coded superpixels get exactly their whole-frame features, at the
        cost of the tool's window alone. ``"auto"``: only where the region
        serves, else the whole frame (:func:`shmp.geometry.region_of_interest`);
        :attr:`Prediction.region <shmp.model.Prediction>` says which a frame got.
        None here (``shmp train`` stores ``"auto"``); its effect on
        accuracy is measured in ``bench/bench_inference.py``.
    hmp_patches : int or None
        Layer-1 training patches per kind for dictionary learning (default:
        the preset's; fewer trains faster with the same architecture).
    n_segments : int
        Target number of superpixels of a frame of ``segment_reference``
        size (thesis: about 300 for its 640x480 frames).
    segment_reference : tuple (H, W) or None, default (480, 640)
        Frames of any other size get superpixels of the same size in pixels
        (:func:`shmp.superpixels.segments_for_shape`): HMP's patches and
        pooling grids are in pixels, so a native-resolution crop around a
        tool is segmented, coded and labelled like the same region of the
        full frame. None gives every frame ``n_segments``.
    slic_alpha, slic_beta, slic_gamma : float
        Eq. 2.1 weights of the RGB-D SLIC (thesis: 1, 0.05, 0.125); the CRF's
        ``||s_i - s_j||`` uses the same ones.
    slic_sigma : float, default 2.0
        Gaussian smoothing (pixels) of the colour before SLIC
        (:func:`shmp.superpixels.rgbd_slic`): with eq. 2.1's weights in Lab
        units, sensor colour noise would break the superpixels (about 40 of
        300 at noise sigma 4); 0 keeps the unsmoothed colour.
    C : float
        SVM regularisation (see :class:`~shmp.classify.SuperpixelClassifier`).
    class_weight : "balanced", dict or None
        SVM class weights (balanced by default, for the rare affordances).
    calibration : {"softmax", "none"}
        See :class:`shmp.classify.SuperpixelClassifier`.
    cv : int
        Folds (grouped by tool) for the probability calibration and for the
        held-out unaries on which ``w`` is chosen.
    sample_weight : {"purity", "pixels", "none"}
        Weight of each training superpixel: the fraction of its pixels that
        carry its majority label (default), its pixel count times that
        fraction (closer to pixel accuracy), or 1.
    background_ratio : float or None
        At most this many background superpixels per affordance superpixel
        enter the SVM (drawn at random, seeded); None keeps all. Background
        covers most of a UMD frame, so this shrinks training several-fold;
        the class weights already balance the classes, so the decision
        function hardly changes.
    dict_frames : int or None
        Training frames (evenly spaced) whose raw maps are given to
        :meth:`HMPEncoder.fit` for dictionary learning; None uses all
        (memory grows with it).
    memory : int, str or None, default None
        A memory budget for training (bytes, or a size such as ``"4GB"``,
        :func:`shmp.core.options.memory_bytes`): the SVM's training matrix
        and one fit's copies of it stay within it
        (:func:`shmp.model.training.budget_rows`), superpixels of every tool
        being left out alike (seeded) where the weighted ones do not fit,
        and :meth:`fit` keeps the frames' features in a temporary folder
        (``$TMPDIR``) rather than in memory, reading them back one at a
        time. None (default): no bound, every feature in memory. Not stored
        in the model file; what the budget kept is ``training_info_``.
    n_jobs : int
        Processes for per-frame feature extraction (joblib/loky), and for
        the independent SVM fits of training (the final SVM and its
        cross-validation folds). Results do not depend on it.
    progress : bool
        Show a tqdm bar per training stage.
    random_state : int or None
        Seeds the HMP dictionaries and the SVM; same data and seed give the
        same predictions and the same model file bytes.

    Attributes
    ----------
    kinds_ : tuple of str
    encoder_ : HMPEncoder
    columns_ : ndarray of int64
        Columns of the encoder's output that the classifier uses.
    classifier_ : SuperpixelClassifier
    crf_weight_ : float
        The CRF weight used at prediction (0 when ``crf=False``).
    crf_scores_ : ndarray or None
        Cross-validation scores (grid x folds) when ``crf_weight="cv"``.
    crf_grid_ : ndarray or None
        The sorted candidate weights (rows of ``crf_scores_``).
    data_manifest_ : dict
        What the model was trained on (:func:`shmp.io.dataset.data_manifest`
        and :meth:`fit`'s ``manifest``); after :meth:`fit`, also
        ``training_check``: what the fitted model labels on up to
        :data:`TRAINING_CHECK_FRAMES` of its own training frames
        (:meth:`training_check`), ``all_background`` true when that is
        background only.
    training_info_ : dict
        Superpixels seen, weighted after the background draw, and kept in
        the training matrix (``n_rows``, ``n_weighted``, ``n_train``), the
        budget's row limit (``max_rows``, None without ``memory``) and the
        matrix's bytes (:func:`shmp.model.training.fit_classifier_and_crf`);
        with ``frame_domain``, also the frames per domain (``domains``) and
        the ``target_domain`` whose classifier the model keeps.
    recalibration_ : dict
        Set by :meth:`recalibrate` only: its criterion, frames and
        temperatures (also in ``data_manifest_["recalibration"]``).

    Notes
    -----
    Training runs in stages that can be reused apart: :meth:`fit_encoder`
    learns the HMP dictionaries, :meth:`extract` turns a frame into a
    :class:`~shmp.model.FrameFeatures`, and :meth:`fit_features` trains the
    SVM and chooses the CRF weight from such features, so an experiment can
    cache features and train one SVM per feature kind
    (``SHMP(features=["depth"]).fit_features(cached, encoder=shared)``)
    without recomputing HMP.

    Its steps are functions of :mod:`shmp.model.training`,
    :mod:`shmp.model.frame_features` and :mod:`shmp.model.file`.
    """

    def __init__(self, features="all", crf: bool = True, crf_weight="cv", crf_grid=None, crf_proba: bool = True,
                 feature_layers: str = "tops", hmp_preset: str = "thesis", roi=None, hmp_patches: int | None = None, n_segments: int = 300,
                 segment_reference=(480, 640), slic_alpha: float = 1.0,
                 slic_beta: float = 0.05, slic_gamma: float = 0.125, slic_sigma: float = 2.0,
                 C: float = 0.01, class_weight="balanced", calibration: str = "softmax", cv: int = 3,
                 sample_weight: str = "purity", background_ratio: float | None = 4.0,
                 dict_frames: int | None = 50, memory=None, n_jobs: int = 1, progress: bool = True,
                 random_state=0):
        self.features = features
        self.crf = crf
        self.crf_weight = crf_weight
        self.crf_grid = crf_grid
        self.crf_proba = crf_proba
        self.feature_layers = feature_layers
        self.hmp_preset = hmp_preset
        self.roi = roi
        self.hmp_patches = hmp_patches
        self.n_segments = n_segments
        self.segment_reference = segment_reference
        self.slic_alpha = slic_alpha
        self.slic_beta = slic_beta
        self.slic_gamma = slic_gamma
        self.slic_sigma = slic_sigma
        self.C = C
        self.class_weight = class_weight
        self.calibration = calibration
        self.cv = cv
        self.sample_weight = sample_weight
        self.background_ratio = background_ratio
        self.dict_frames = dict_frames
        self.memory = memory
        self.n_jobs = n_jobs
        self.progress = progress
        self.random_state = random_state

    # ---------------------------------------------------------------- params
    def _validate(self):
        """Check the parameters (:class:`ConfigError` naming the bad one); the raw kinds."""
        return _check_params(self)

    def _seeds(self):
        """``(encoder seed, SVM seed)`` drawn from ``random_state``."""
        rng = check_random_state(self.random_state)
        return int(rng.randint(2**31 - 1)), int(rng.randint(2**31 - 1))

    def _segmentation(self) -> dict:
        ref = self.segment_reference
        return {"n_segments": self.n_segments, "slic_alpha": self.slic_alpha, "slic_beta": self.slic_beta,
                "slic_gamma": self.slic_gamma, "slic_sigma": self.slic_sigma,
                "segment_reference": None if ref is None else tuple(ref)}

    # ------------------------------------------------------------- per frame
    def extract(self, frame: Frame, encoder=None) -> FrameFeatures:
        """Superpixels, region graph and pooled HMP features of one frame.

        ``encoder`` defaults to the fitted ``encoder_``; see
        :func:`shmp.model.frame_features.extract_frame_features`.
        """
        if encoder is None:
            check_is_fitted(self, "encoder_")
            encoder = self.encoder_
        return self._extract(frame, encoder)[0]

    def _extract(self, frame: Frame, encoder, i: int = 0):
        """``(FrameFeatures, points, normals)`` of one frame."""
        return _features_and_geometry(frame, encoder, i, self.roi, **self._segmentation())

    def extract_all(self, frames, encoder=None) -> list[FrameFeatures]:
        """:meth:`extract` over frames (joblib over ``n_jobs``), with a progress bar."""
        encoder = self.encoder_ if encoder is None else encoder
        return extract_frames(_as_sequence(frames), encoder, n_jobs=self.n_jobs, progress=self.progress,
                              roi=self.roi, **self._segmentation())

    # --------------------------------------------------------------- training
    def fit_encoder(self, frames, kinds=None):
        """Learn the HMP dictionaries (sets ``encoder_``) from training frames.

        Parameters
        ----------
        frames : sequence of Frame
        kinds : sequence of str, optional
            Kinds to learn (default this model's); pass all five to share one
            encoder among ablation models.
        """
        model_kinds = self._validate()
        kinds = model_kinds if kinds is None else resolve_features(kinds)
        frames = _as_sequence(frames)
        if len(frames) == 0:
            raise DataError(None, "no training frames")
        enc_seed, _ = self._seeds()
        self.encoder_ = training.fit_encoder(frames, kinds, preset=self.hmp_preset, n_patches=self.hmp_patches,
                                             dict_frames=self.dict_frames, seed=enc_seed, progress=self.progress)
        return self

    def fit(self, frames, y=None, *, frame_weight=None, frame_domain=None, manifest: dict | None = None):
        """Learn dictionaries, SVM and CRF weight from labelled frames.

        Parameters
        ----------
        frames : iterable of Frame
            E.g. the training side of :meth:`UMDDataset.split`. Every frame
            needs ground-truth labels; ``frame.id.tool`` groups the folds.
        y : None
            Ignored (labels come with the frames).
        frame_weight : array-like of float, shape (n_frames,), optional
            Multiplies the SVM weight of every superpixel of a frame (e.g. a
            few real frames among many synthetic ones); None: all 1.
        frame_domain : array-like of int, shape (n_frames,), optional
            The domain of each frame: 0 for the reference (e.g. synthetic
            frames), 1 for another (e.g. real frames). With two or more
            domains the SVM shares weights across them and learns a
            deviation for each (feature augmentation,
            :mod:`shmp.classify.domains`); the model labels frames as the
            highest domain's classifier does. None: one domain.
        manifest : dict, optional
            Extra data description stored in the model file (e.g. the split).

        Returns
        -------
        self
        """
        self._validate()
        frames = _as_sequence(frames)
        base = data_manifest(frames)
        base.update(manifest or {})
        self.fit_encoder(frames)
        if self.memory is None:
            feats = self.extract_all(frames)
            self.fit_features(feats, frame_weight=frame_weight, frame_domain=frame_domain)
            base["training_check"] = self.training_check(feats)
        else:  # bounded: the features wait on disk, training reads them one frame at a time
            with tempfile.TemporaryDirectory(prefix="shmp-train-features-") as tmp:
                feats = SpilledFeatures.extract(frames, self.encoder_, tmp, n_jobs=self.n_jobs,
                                                progress=self.progress, roi=self.roi, **self._segmentation())
                self.fit_features(feats, frame_weight=frame_weight, frame_domain=frame_domain)
                base["training_check"] = self.training_check(feats)
        self.data_manifest_ = base
        return self

    def training_check(self, features, n_frames: int | None = None) -> dict:
        """What the fitted model labels on a few of the frames whose features are ``features``.

        Meant for the model's own training frames: a model that labels them
        all background has learned nothing it can use (e.g. an SVM whose
        weights vanished). Costs :meth:`predict_features` on at most
        ``n_frames`` frames; no feature is extracted.

        Parameters
        ----------
        features : sequence of FrameFeatures
        n_frames : int, optional
            Frames checked, evenly spread (default
            :data:`TRAINING_CHECK_FRAMES`).

        Returns
        -------
        dict
            ``n_frames`` (checked), ``frames`` (their names), ``labels``
            (the labels the model gives their superpixels, sorted) and
            ``all_background`` (``labels`` is ``[0]``).
        """
        check_is_fitted(self, "classifier_")
        n = TRAINING_CHECK_FRAMES if n_frames is None else int(n_frames)
        k = min(max(n, 1), len(features))
        idx = np.unique(np.linspace(0, len(features) - 1, k).round().astype(int)) if k else []
        labels, names = set(), []
        for i in idx:
            ff = features[int(i)]
            _, c = self.predict_features(ff)
            labels.update(int(v) for v in np.unique(c))
            names.append(ff.name)
        return {"n_frames": len(names), "frames": names, "labels": sorted(labels),
                "all_background": bool(names) and labels <= {0}}

    def _new_classifier(self, seed, n_jobs=None):
        return SuperpixelClassifier(C=self.C, class_weight=self.class_weight, calibration=self.calibration,
                                    cv=int(self.cv), random_state=seed, n_jobs=n_jobs)

    def fit_features(self, features, encoder=None, *, frame_weight=None, frame_domain=None):
        """Train the SVM (and choose the CRF weight) from extracted features.

        Parameters
        ----------
        features : sequence of FrameFeatures
            With ground-truth labels; e.g. from :meth:`extract_all` or a cache.
            Indexed one frame at a time (never all held here), so it may be a
            sequence that reads each frame when indexed
            (:meth:`shmp.experiments.bank.CachedFeatures.frames`,
            :class:`~shmp.model.frame_features.SpilledFeatures`).
        encoder : HMPEncoder, optional
            The encoder that made ``features`` (default ``encoder_``). When it
            codes more kinds than this model's ``features``, only their
            columns (``columns_``) are used.
        frame_weight, frame_domain : array-like, shape (n_frames,), optional
            As in :meth:`fit`.

        Returns
        -------
        self

        Notes
        -----
        The steps of :func:`shmp.model.training.fit_classifier_and_crf`:
        superpixel targets and weights, background subsampling, grouped
        folds whose held-out decision values calibrate the SVM, and the CRF
        weight that maximises average class accuracy on held-out unaries.
        """
        kinds = self._validate()
        if encoder is not None:
            self.encoder_ = encoder
        check_is_fitted(self, "encoder_")
        feats = _as_sequence(features)
        if not len(feats):
            raise DataError(None, "no training frames")
        memory = memory_bytes(self.memory)
        self.kinds_ = kinds
        self.columns_ = training.encoder_columns(self.encoder_, kinds, self.feature_layers)
        _, svm_seed = self._seeds()
        info: dict = {}
        settings = training.FitSettings(
            seed=svm_seed, sample_weight=self.sample_weight, background_ratio=self.background_ratio, crf=self.crf,
            crf_weight=self.crf_weight, crf_grid=self.crf_grid, cv=self.cv, calibration=self.calibration,
            n_jobs=self.n_jobs, memory=memory)
        self.classifier_, self.crf_weight_, self.crf_scores_, self.crf_grid_ = training.fit_classifier_and_crf(
            feats, self.columns_, partial(self._new_classifier, svm_seed), settings, frame_weight=frame_weight,
            info=info, frame_domain=frame_domain)
        self.training_info_ = info
        if not hasattr(self, "data_manifest_"):
            self.data_manifest_ = {"n_frames": len(feats)}
        return self

    # -------------------------------------------------------------- inference
    def recalibrate(self, features, *, criterion: str = "fw", temperatures=None):
        """Refit the softmax temperature on labelled frames the SVM did not train on (e.g. a few real ones).

        The SVM, its columns and the CRF weight stay as they are; only
        ``classifier_.temperature_`` changes, so the labels of "All" (the
        arg-max) do not, while the probability maps and, through the CRF's
        unaries, its labels and marginals may.

        Parameters
        ----------
        features : sequence of FrameFeatures
            With ground truth, extracted by this model's encoder; frames of
            the domain the model will label (a model trained on synthetic
            frames, recalibrated on real ones).
        criterion : {"fw", "nll"}
            ``"fw"`` (default): the temperature of ``temperatures`` whose
            probability maps (the CRF's marginals with ``crf_proba``, else
            the SVM's) score the highest mean F^w over the seven affordances
            on these frames (each affordance over the frames that have it,
            whole frames: thesis section 3.6.3's measure); ties go to the
            higher temperature. ``"nll"``: the temperature minimising the
            negative log-likelihood of the superpixels' labels (weighted by
            ``sample_weight`` and the class weights, as in training).
        temperatures : sequence of float, optional
            Candidates of ``"fw"`` (default 16 values from 0.05 to 4,
            log-spaced, and the current one).

        Returns
        -------
        self

        Notes
        -----
        ``recalibration_`` holds the criterion, the number of frames, the
        temperature before and after and, for ``"fw"``, the candidates with
        their scores; :meth:`save` keeps it in the data manifest.
        """

        check_is_fitted(self, "classifier_")
        if criterion not in ("fw", "nll"):
            raise ConfigError(f"criterion must be 'fw' or 'nll', got {criterion!r}")
        feats = _as_sequence(features)
        if not len(feats):
            raise DataError(None, "no frames to recalibrate on")
        clf = self.classifier_
        before = float(clf.temperature_)
        dec = []
        for i in range(len(feats)):
            f = feats[i]
            if f.labels is None:
                raise DataError(None, f"frame {f.name or '?'} has no ground-truth labels")
            dec.append(clf.decision_function(np.asarray(f.X)[:, self.columns_]))
        info = {"criterion": criterion, "n_frames": len(feats), "temperature_before": before}
        if criterion == "nll":  # the superpixels' targets and weights of training (sample_weight, ROI)
            scan = training.scan_frames(feats, self.sample_weight)
            clf.calibrate(np.concatenate(dec), scan.y, scan.sample_weight)
        else:
            grid = np.geomspace(0.05, 4.0, 16) if temperatures is None else np.asarray(temperatures, dtype=float)
            if grid.size == 0 or not np.all(np.isfinite(grid)) or np.any(grid <= 0):
                raise ConfigError("temperatures must be positive finite numbers")
            grid = np.unique(np.append(grid, before))
            scores = []
            for t in grid:
                clf.temperature_ = float(t)
                ev = Evaluation("full")
                for i in range(len(feats)):
                    P, c = self._proba_from_decision(feats[i], dec[i])
                    seg = feats[i].segments
                    ev.add(c[seg].astype(np.uint8), P[seg].astype(np.float32), feats[i].labels)
                fw = ev.to_dict()["mean"]["fw"]
                scores.append(-1.0 if fw is None else float(fw))
            scores = np.asarray(scores)
            best = int(np.flatnonzero(scores >= scores.max() - 1e-12)[-1])   # ties: the highest temperature
            clf.temperature_ = float(grid[best])
            info.update(temperatures=grid.tolist(), scores=scores.tolist())
        info["temperature"] = float(clf.temperature_)
        self.recalibration_ = info
        if hasattr(self, "data_manifest_"):
            self.data_manifest_ = {**self.data_manifest_, "recalibration": info}
        return self

    def predict_features(self, ff: FrameFeatures, *, use_crf: bool = True):
        """Segment probabilities and labels from extracted features: ``(P, c)``.

        ``c`` are the SVM's labels or, with the CRF, the minimiser of eq. 2.3
        (alpha-expansion); ``P`` the calibrated SVM probabilities or, with the
        CRF and ``crf_proba``, the CRF's marginals. ``use_crf=False`` gives
        the SVM's labels and probabilities of a model with a CRF (the "All"
        beside its "All + CRF").
        """
        check_is_fitted(self, "classifier_")
        return self._proba_from_decision(ff, self.classifier_.decision_function(np.asarray(ff.X)[:, self.columns_]),
                                         use_crf=use_crf)

    def _proba_from_decision(self, ff: FrameFeatures, decision, *, use_crf: bool = True):
        """:meth:`predict_features` from the SVM's decision values on ``ff`` (computed once by :meth:`recalibrate`)."""
        P = self.classifier_.proba_from_decision(decision)
        if ff.active is not None:  # outside the region of interest: background
            P[~np.asarray(ff.active, bool)] = np.eye(P.shape[1])[0]
        U = unaries_from_proba(P)
        if use_crf and self.crf and self.crf_weight_ > 0:
            edges = np.asarray(ff.graph.edges)
            c = alpha_expansion(U, edges, ff.weights, self.crf_weight_)
            if self.crf_proba:
                P = crf_marginals(U, edges, ff.weights, self.crf_weight_, init=P)
        else:
            c = np.argmin(U, axis=1)
        return P, c

    def predict_frame(self, frame: Frame) -> Prediction:
        """Labels, probabilities, superpixels and 3D points of one frame."""
        check_is_fitted(self, "classifier_")
        ff, points, normals = self._extract(frame, self.encoder_)
        P, c = self.predict_features(ff)
        seg = ff.segments
        return Prediction(c[seg].astype(np.uint8), P[seg].astype(np.float32), seg, c, P,
                          np.asarray(points, dtype=np.float32), np.asarray(normals, dtype=np.float32),
                          per_segment=True, region="whole-frame" if ff.active is None else "support-plane")

    def predict(self, frame: Frame) -> np.ndarray:
        """Pixel labels (uint8 HxW, 0..7): SVM then, with ``crf``, the CRF."""
        return self.predict_frame(frame).labels

    def predict_proba(self, frame: Frame) -> np.ndarray:
        """Probability maps, float32 HxWx8: the SVM's, or the CRF's marginals (``crf_proba``)."""
        return self.predict_frame(frame).proba

    def predict_parts(self, frame: Frame, min_pixels: int = 20, prediction: Prediction | None = None):
        """Parts a robot can act on (:meth:`Prediction.parts <shmp.model.Prediction.parts>`)."""
        pred = self.predict_frame(frame) if prediction is None else prediction
        return pred.parts(frame.intrinsics, min_pixels)

    # ------------------------------------------------------------ model files
    def save(self, path) -> str:
        """Write the fitted model to a no-pickle ``.npz`` model file.

        Returns the file's SHA-256 content hash. The layout is described in
        :mod:`shmp.model.file`.
        """
        check_is_fitted(self, "classifier_")
        return write_shmp(self, path)

    @classmethod
    def load(cls, path) -> "SHMP":
        """Read a model file written by :meth:`save` (verified, no pickle).

        Raises
        ------
        ModelFileError
            Missing, altered, not a model file, or of another format version.
        """
        return read_shmp(cls, path)
