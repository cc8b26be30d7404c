"""The S-HMP estimator: geometry, superpixels, HMP, SVM and CRF in one object.

Thesis chapter 2 (Fig. 2.1): "An RGB-D image is segmented into superpixels,
where each segment serves as a candidate part surface. For each superpixel,
hierarchical sparse codes are extracted from geometric features such as
depth, surface normal, and curvature information. Superpixels' codes are
pooled and then classified using a linear SVM, and the final labeling is
refined using a CRF."

:class:`SHMP` follows scikit-learn: ``__init__`` stores parameters, ``fit``
learns (``encoder_``, ``classifier_``, ``crf_weight_``), ``predict`` /
``predict_proba`` / ``predict_parts`` work on one :class:`~shmp.data.Frame`.
:meth:`SHMP.save` / :meth:`SHMP.load` use the no-pickle model file of
:mod:`shmp._modelfile`.

Training runs in stages that can be reused apart: :meth:`SHMP.fit_encoder`
learns the HMP dictionaries, :meth:`SHMP.extract` turns a frame into a
:class:`FrameFeatures` (superpixels, region graph, pooled features, ground
truth), and :meth:`SHMP.fit_features` trains the SVM and chooses the CRF
weight from such features. An experiment can cache :class:`FrameFeatures`
on disk (:meth:`FrameFeatures.to_arrays`) and train one SVM per feature kind
(``SHMP(features=["depth"]).fit_features(cached, encoder=shared)``) without
recomputing HMP.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.model_selection import GroupKFold
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from tqdm.auto import tqdm

from shmp._parallel import fit_on_rows
from shmp.classify import SuperpixelClassifier, segment_targets
from shmp.crf import DEFAULT_WEIGHT_GRID, alpha_expansion, pairwise_weights, select_crf_weight
from shmp.data.frame import Frame
from shmp.data.labels import BACKGROUND
from shmp.errors import ConfigError, DataError, ModelFileError

__all__ = ["FEATURE_SETS", "resolve_features", "FrameFeatures", "Prediction", "SHMP"]

#: Named raw-feature sets of thesis section 2.7.2.
FEATURE_SETS = {
    "all": ("gray", "depth", "normal", "curvature"),
    "appearance": ("rgb", "gray"),
    "geometry": ("depth", "normal", "curvature"),
}


def resolve_features(features) -> tuple[str, ...]:
    """Raw feature kinds of a ``features`` option.

    ``"all"`` is (gray, depth, normal, curvature), the thesis's *All*
    (section 2.7.2: "we find grayscale, depth, normal, and curvature to be
    the most effective features. We concatenate these M-HMP features and
    refer to this final feature representation as All"); ``"appearance"``
    is (rgb, gray); ``"geometry"`` (depth, normal, curvature); a single kind
    name, a comma-separated string or a list of kinds is taken as given
    (duplicates dropped, order kept).
    """
    from shmp.geometry import RAW_FEATURE_KINDS

    if isinstance(features, str):
        key = features.strip().lower()
        if key in FEATURE_SETS:
            return FEATURE_SETS[key]
        kinds = [k.strip() for k in key.split(",") if k.strip()]
    else:
        try:
            kinds = [str(k).strip().lower() for k in features]
        except TypeError:
            raise ConfigError(f"features must be a name or a list of kinds, got {features!r}") from None
    kinds = list(dict.fromkeys(kinds))
    bad = [k for k in kinds if k not in RAW_FEATURE_KINDS]
    if not kinds or bad:
        raise ConfigError(f"unknown feature kind(s) {bad or features!r}; use 'all', 'appearance', 'geometry' "
                          f"or kinds from {RAW_FEATURE_KINDS}")
    return tuple(kinds)


@dataclass(eq=False)
class FrameFeatures:
    """Everything the SVM and CRF need from one frame (cacheable).

    Attributes
    ----------
    X : ndarray of float32, shape (n_segments, n_features)
        Pooled HMP features (all kinds of the encoder that made them).
    segments : ndarray of int32, shape (H, W)
    graph : RegionGraph
    labels : ndarray of uint8, shape (H, W), or None
        Ground truth.
    group : str or None
        The tool, for grouped folds.
    name : str
    """

    X: np.ndarray
    segments: np.ndarray
    graph: object
    labels: np.ndarray | None = None
    group: str | None = None
    name: str = ""
    _weights: np.ndarray | None = field(default=None, repr=False)

    def to_arrays(self) -> dict:
        """Plain arrays (for ``np.savez``; rebuild with :meth:`from_arrays`)."""
        g = self.graph
        out = {"X": self.X, "segments": self.segments,
               "graph_n_segments": np.int64(len(np.asarray(g.n_pixels))),
               "graph_edges": np.asarray(g.edges), "graph_boundary_length": np.asarray(g.boundary_length),
               "graph_n_pixels": np.asarray(g.n_pixels), "graph_centroid": np.asarray(g.centroid),
               "graph_mean_lab": np.asarray(g.mean_lab), "graph_mean_normal": np.asarray(g.mean_normal)}
        if self.labels is not None:
            out["labels"] = self.labels
        return out

    @classmethod
    def from_arrays(cls, arrays, group=None, name="") -> "FrameFeatures":
        from types import SimpleNamespace

        try:
            from shmp.superpixels import RegionGraph  # type: ignore
        except Exception:  # noqa: BLE001
            RegionGraph = None
        kw = {k[len("graph_"):]: np.asarray(arrays[k]) for k in arrays if k.startswith("graph_")}
        if "n_segments" in kw:
            kw["n_segments"] = int(kw["n_segments"])
        graph = None
        if RegionGraph is not None:
            try:
                graph = RegionGraph(**kw)
            except TypeError:
                graph = None
        if graph is None:
            graph = SimpleNamespace(**kw)
        labels = np.asarray(arrays["labels"]) if "labels" in arrays else None
        return cls(np.asarray(arrays["X"]), np.asarray(arrays["segments"]), graph, labels, group, name)

    @property
    def weights(self) -> np.ndarray:
        """Edge weights of eq. 2.4 (computed once)."""
        if self._weights is None:
            self._weights = pairwise_weights(self.graph)
        return self._weights


@dataclass(eq=False)
class Prediction:
    """Everything :meth:`SHMP.predict_frame` computes for one frame."""

    labels: np.ndarray          # uint8 (H, W), after the CRF when enabled
    proba: np.ndarray           # float32 (H, W, 8), the SVM's calibrated probabilities
    segments: np.ndarray        # int32 (H, W)
    segment_labels: np.ndarray  # int64 (n,)
    segment_proba: np.ndarray   # float64 (n, 8)
    points: np.ndarray          # float32 (H, W, 3), metres, NaN missing
    normals: np.ndarray         # float32 (H, W, 3)


def _as_sequence(frames):
    if hasattr(frames, "__len__") and hasattr(frames, "__getitem__"):
        return frames
    return list(frames)


def _frame_group(frame: Frame, i: int) -> str:
    return frame.id.tool if frame.id is not None else f"frame{i}"


def _data_manifest(frames) -> dict:
    """What the model was trained on, for the model file."""
    m = {"n_frames": int(len(frames))}
    root = getattr(frames, "root", None)
    if root is not None:
        m["dataset"] = Path(root).name
    recs = getattr(frames, "records", None)
    if recs is not None:
        m["tools"] = sorted({r.tool for r in recs})
    man = getattr(frames, "manifest", None)
    if isinstance(man, dict) and man:
        m["manifest"] = man
    return m


#: The model shipped with shmp (``make default-model``): All + CRF, demo
#: HMP preset, trained on the training tools of ``category_split`` of the
#: synthetic demo dataset (seed 0).
DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "default.npz"


def default_model_path() -> Path:
    """Path of the shipped default model; :class:`ModelFileError` if it is absent."""
    if not DEFAULT_MODEL.is_file():
        raise ModelFileError(DEFAULT_MODEL, "the default model is not installed; build it with "
                                            "`make default-model` or pass --model")
    return DEFAULT_MODEL


class SHMP(BaseEstimator):
    """Superpixel hierarchical matching pursuit for tool-part affordances.

    Parameters
    ----------
    features : str or sequence of str
        Raw features to code: ``"all"`` (gray, depth, normal, curvature),
        ``"appearance"`` (rgb, gray), ``"geometry"`` (depth, normal,
        curvature) or any list of kinds (see :func:`resolve_features`).
    crf : bool
        Refine the SVM labels with the CRF of eq. 2.3.
    crf_weight : "cv" or float
        The CRF weight ``w``: chosen by cross-validation on the training data
        grouped by tool (:func:`shmp.crf.select_crf_weight`), or fixed.
    crf_grid : sequence of float or None
        Candidates for ``"cv"`` (default :data:`shmp.crf.DEFAULT_WEIGHT_GRID`).
    hmp_preset : {"thesis", "demo", "tiny"}
        Architecture of the HMP encoder (:class:`shmp.hmp.HMPEncoder`).
    hmp_patches : int or None
        Layer-1 training patches per kind for dictionary learning (default:
        the preset's; fewer trains faster with the same architecture).
    n_segments : int
        Target number of superpixels per frame (thesis: about 300).
    slic_alpha, slic_beta, slic_gamma : float
        Eq. 2.1 weights of the RGB-D SLIC (thesis: 1, 0.05, 0.125); the CRF's
        ``||s_i - s_j||`` uses the same ones.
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
    data_manifest_ : dict
    """

    def __init__(self, features="all", crf: bool = True, crf_weight="cv", crf_grid=None, hmp_preset: str = "thesis",
                 hmp_patches: int | None = None, n_segments: int = 300, slic_alpha: float = 1.0,
                 slic_beta: float = 0.05, slic_gamma: float = 0.125,
                 C: float = 0.01, class_weight="balanced", calibration: str = "softmax", cv: int = 3,
                 sample_weight: str = "purity", background_ratio: float | None = 4.0,
                 dict_frames: int | None = 50, n_jobs: int = 1, progress: bool = True, random_state=0):
        self.features = features
        self.crf = crf
        self.crf_weight = crf_weight
        self.crf_grid = crf_grid
        self.hmp_preset = hmp_preset
        self.hmp_patches = hmp_patches
        self.n_segments = n_segments
        self.slic_alpha = slic_alpha
        self.slic_beta = slic_beta
        self.slic_gamma = slic_gamma
        self.C = C
        self.class_weight = class_weight
        self.calibration = calibration
        self.cv = cv
        self.sample_weight = sample_weight
        self.background_ratio = background_ratio
        self.dict_frames = dict_frames
        self.n_jobs = n_jobs
        self.progress = progress
        self.random_state = random_state

    # ---------------------------------------------------------------- params
    def _validate(self):
        kinds = resolve_features(self.features)
        if not isinstance(self.crf, (bool, np.bool_)):
            raise ConfigError(f"crf must be True or False, got {self.crf!r}")
        cw = self.crf_weight
        if not (cw == "cv" or (isinstance(cw, (int, float, np.floating)) and not isinstance(cw, bool)
                               and np.isfinite(cw) and cw >= 0)):
            raise ConfigError(f"crf_weight must be 'cv' or a number >= 0, got {cw!r}")
        if not (isinstance(self.n_segments, (int, np.integer)) and self.n_segments >= 1):
            raise ConfigError(f"n_segments must be a positive int, got {self.n_segments!r}")
        br = self.background_ratio
        if br is not None and not (isinstance(br, (int, float)) and not isinstance(br, bool) and br > 0):
            raise ConfigError(f"background_ratio must be a positive number or None, got {br!r}")
        if self.sample_weight not in ("purity", "pixels", "none"):
            raise ConfigError(f"sample_weight must be 'purity', 'pixels' or 'none', got {self.sample_weight!r}")
        if not (isinstance(self.cv, (int, np.integer)) and self.cv >= 2):
            raise ConfigError(f"cv must be an int >= 2, got {self.cv!r}")
        if self.dict_frames is not None and not (isinstance(self.dict_frames, (int, np.integer)) and self.dict_frames >= 1):
            raise ConfigError(f"dict_frames must be a positive int or None, got {self.dict_frames!r}")
        if not isinstance(self.n_jobs, (int, np.integer)) or self.n_jobs == 0:
            raise ConfigError(f"n_jobs must be a non-zero int, got {self.n_jobs!r}")
        return kinds

    def _seeds(self):
        rng = check_random_state(self.random_state)
        return int(rng.randint(2**31 - 1)), int(rng.randint(2**31 - 1))

    # ------------------------------------------------------------- per frame
    def _geometry(self, frame: Frame):
        from shmp.geometry import backproject, clean_depth, rgb_to_lab, surface_normals

        if not isinstance(frame, Frame):
            raise DataError(None, f"expected a shmp.data.Frame, got {type(frame).__name__}")
        filled, _ = clean_depth(frame.depth)
        points = backproject(filled, frame.intrinsics)
        normals = surface_normals(points)
        lab = rgb_to_lab(frame.rgb)
        return points, normals, lab

    def _maps(self, frame, kinds, points, normals):
        from shmp.geometry import raw_feature_maps

        return raw_feature_maps(frame, kinds, points=points, normals=normals)

    def segment(self, frame: Frame):
        """Superpixels of a frame (section 2.3): ``(segments, graph, points, normals)``."""
        from shmp.superpixels import region_adjacency, rgbd_slic

        points, normals, lab = self._geometry(frame)
        segments = rgbd_slic(frame.rgb, points, normals, n_segments=int(self.n_segments),
                             alpha=float(self.slic_alpha), beta=float(self.slic_beta), gamma=float(self.slic_gamma),
                             intrinsics=frame.intrinsics, lab=lab)
        segments = np.ascontiguousarray(segments, dtype=np.int32)
        graph = region_adjacency(segments, points, lab, normals)
        return segments, graph, points, normals

    def _extract(self, frame: Frame, encoder, i: int = 0):
        segments, graph, points, normals = self.segment(frame)
        maps = self._maps(frame, encoder_kinds(encoder), points, normals)
        X = np.asarray(encoder.encode(maps, segments), dtype=np.float32)
        ff = FrameFeatures(X, segments, graph, frame.labels, _frame_group(frame, i), frame.name)
        return ff, points, normals

    def extract(self, frame: Frame) -> FrameFeatures:
        """Superpixels, region graph and pooled HMP features of one frame."""
        check_is_fitted(self, "encoder_")
        return self._extract(frame, self.encoder_)[0]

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
        from shmp.hmp import HMPEncoder

        model_kinds = self._validate()
        kinds = model_kinds if kinds is None else resolve_features(kinds)
        frames = _as_sequence(frames)
        n = len(frames)
        if n == 0:
            raise DataError(None, "no training frames")
        enc_seed, _ = self._seeds()
        k = n if self.dict_frames is None else min(n, int(self.dict_frames))
        idx = np.unique(np.linspace(0, n - 1, k).round().astype(int))
        maps_list = []
        for i in tqdm(idx, desc="raw feature maps (dictionaries)", unit="frame", disable=not self.progress):
            f = frames[int(i)]
            points, normals, _ = self._geometry(f)
            maps_list.append(self._maps(f, kinds, points, normals))
        enc = HMPEncoder(kinds=kinds, preset=self.hmp_preset, n_patches=self.hmp_patches, random_state=enc_seed)
        _set_progress(enc, self.progress)
        self.encoder_ = enc.fit(maps_list)
        return self

    def extract_all(self, frames, encoder=None) -> list[FrameFeatures]:
        """:meth:`extract` over frames (joblib over ``n_jobs``), with a progress bar."""
        encoder = self.encoder_ if encoder is None else encoder
        frames = _as_sequence(frames)
        n = len(frames)
        it = range(n)
        if self.n_jobs == 1 or n <= 1:
            out = [self._extract(frames[i], encoder, i)[0]
                   for i in tqdm(it, desc="superpixels + HMP features", unit="frame", disable=not self.progress)]
        else:
            from joblib import Parallel, delayed

            par = Parallel(n_jobs=int(self.n_jobs), backend="loky", return_as="generator")
            gen = par(delayed(_extract_task)(self, frames[i], encoder, i) for i in it)
            out = list(tqdm(gen, total=n, desc="superpixels + HMP features", unit="frame",
                            disable=not self.progress))
        return out

    def fit(self, frames, y=None, *, manifest: dict | None = None):
        """Learn dictionaries, SVM and CRF weight from labelled frames.

        Parameters
        ----------
        frames : iterable of Frame
            E.g. the training side of :meth:`UMDDataset.split`. Every frame
            needs ground-truth labels; ``frame.id.tool`` groups the folds.
        y : None
            Ignored (labels come with the frames).
        manifest : dict, optional
            Extra data description stored in the model file (e.g. the split).

        Returns
        -------
        self
        """
        self._validate()
        frames = _as_sequence(frames)
        base = _data_manifest(frames)
        base.update(manifest or {})
        self.fit_encoder(frames)
        feats = self.extract_all(frames)
        self.fit_features(feats)
        self.data_manifest_ = base
        return self

    def _columns(self, encoder, kinds) -> np.ndarray:
        enc_kinds = encoder_kinds(encoder)
        if tuple(enc_kinds) == tuple(kinds):
            return np.arange(encoder_n_features(encoder), dtype=np.int64)
        missing = [k for k in kinds if k not in enc_kinds]
        if missing:
            raise ConfigError(f"encoder has no features of kind(s) {missing} (it codes {enc_kinds})")
        cols = []
        for k in kinds:
            if hasattr(encoder, "columns"):
                cols.append(np.asarray(encoder.columns(kinds=[k]), dtype=np.int64))
            else:
                for sl in _kind_slices(encoder, k):
                    cols.append(np.arange(encoder_n_features(encoder))[sl])
        return np.concatenate(cols).astype(np.int64)

    def _new_classifier(self, seed, n_jobs=None):
        return SuperpixelClassifier(C=self.C, class_weight=self.class_weight, calibration=self.calibration,
                                    cv=int(self.cv), random_state=seed, n_jobs=n_jobs)

    def fit_features(self, features, encoder=None):
        """Train the SVM (and choose the CRF weight) from extracted features.

        Parameters
        ----------
        features : list of FrameFeatures
            With ground-truth labels; e.g. from :meth:`extract_all` or a cache.
        encoder : HMPEncoder, optional
            The encoder that made ``features`` (default ``encoder_``). When it
            codes more kinds than this model's ``features``, only their
            columns (``feature_slices_``) are used.

        Returns
        -------
        self

        Notes
        -----
        Each superpixel's target is its majority ground-truth label and its
        weight follows ``sample_weight`` (:func:`shmp.classify.segment_targets`).
        With ``crf_weight="cv"`` the frames are split by tool into ``cv``
        folds (GroupKFold); an SVM trained on the other folds gives each
        frame held-out unaries, and :func:`shmp.crf.select_crf_weight` picks
        the ``w`` that maximises average class accuracy of the CRF labels.
        """
        kinds = self._validate()
        if encoder is not None:
            self.encoder_ = encoder
        check_is_fitted(self, "encoder_")
        feats = list(features)
        if not feats:
            raise DataError(None, "no training frames")
        for f in feats:
            if f.labels is None:
                raise DataError(None, f"frame {f.name or '?'} has no ground-truth labels")
        self.kinds_ = kinds
        self.columns_ = self._columns(self.encoder_, kinds)
        _, svm_seed = self._seeds()
        Xs, ys, ws, gs = [], [], [], []
        for f in feats:
            y, purity, npx = segment_targets(f.labels, f.segments, len(f.X))
            w = {"purity": purity, "pixels": purity * npx, "none": (npx > 0).astype(float)}[self.sample_weight]
            Xs.append(np.asarray(f.X)[:, self.columns_])
            ys.append(y)
            ws.append(w)
            gs.append(np.full(len(y), f.group if f.group is not None else f.name, dtype=object))
        X = np.concatenate(Xs)
        y = np.concatenate(ys)
        sw = np.concatenate(ws)
        groups = np.concatenate(gs).astype(str)
        sw = self._drop_background(y, sw, svm_seed)
        frame_groups = np.array([f.group if f.group is not None else f.name for f in feats], dtype=str)
        ug = np.unique(frame_groups)
        # With the CRF weight chosen by grouped CV, the fold SVMs' held-out
        # decision values also calibrate the final SVM: one fit per fold.
        share = self.crf and self.crf_weight == "cv" and len(ug) >= 2
        if share:
            # the final SVM and the CV folds' SVMs are independent fits: together
            k = min(int(self.cv), len(ug))
            bounds = np.cumsum([0] + [len(a) for a in ys])
            splits = list(GroupKFold(n_splits=k).split(np.zeros(len(feats)), groups=frame_groups))
            rows = [None] + [np.concatenate([np.arange(bounds[i], bounds[i + 1]) for i in tr]) for tr, _ in splits]
            fitted = fit_on_rows([self._new_classifier(svm_seed).set_params(calibration="none") for _ in rows],
                                 rows, X, y, n_jobs=self.n_jobs, groups=groups, sample_weight=sw)
            self.classifier_ = fitted[0]
        else:
            self.classifier_ = self._new_classifier(svm_seed, n_jobs=self.n_jobs).fit(
                X, y, groups=groups, sample_weight=sw)

        self.crf_scores_ = None
        self.crf_grid_ = None
        if not self.crf:
            self.crf_weight_ = 0.0
        elif self.crf_weight != "cv":
            self.crf_weight_ = float(self.crf_weight)
        else:
            U = [None] * len(feats)
            if share:
                main = self.classifier_
                dec = np.full((len(y), len(main.classes_)), -1e3)
                seen = np.zeros(len(y), dtype=bool)
                folds = [(fold, te) for (_, te), fold in zip(splits, fitted[1:])]
                for fold, te in folds:
                    cols = np.searchsorted(main.classes_, fold.classes_)
                    for i in te:
                        sl = slice(bounds[i], bounds[i + 1])
                        dec[sl, cols] = fold.decision_function(Xs[i])
                        seen[sl] = np.isin(y[sl], fold.classes_)
                if self.calibration == "softmax":
                    main.calibrate(dec, y, sw, seen)
                    main.set_params(calibration="softmax")
                for fold, te in folds:
                    fold.temperature_ = main.temperature_
                    for i in te:
                        U[i] = fold.unaries(Xs[i])
            else:
                warnings.warn("one tool only: the CRF weight is chosen on in-sample unaries", stacklevel=2)
                U = [self.classifier_.unaries(x) for x in Xs]
            grid = tuple(DEFAULT_WEIGHT_GRID if self.crf_grid is None else self.crf_grid)
            best, scores = select_crf_weight(U, [f.graph for f in feats], [f.segments for f in feats],
                                             [f.labels for f in feats], frame_groups, grid=grid,
                                             n_splits=int(self.cv), weights=[f.weights for f in feats])
            self.crf_weight_ = float(best)
            self.crf_scores_ = scores
            self.crf_grid_ = np.array(sorted(float(g) for g in grid))
        if not hasattr(self, "data_manifest_"):
            self.data_manifest_ = {"n_frames": len(feats)}
        return self

    def _drop_background(self, y, sw, seed) -> np.ndarray:
        """Zero the weight of background superpixels beyond ``background_ratio`` per affordance one."""
        if self.background_ratio is None:
            return sw
        bg = np.flatnonzero((y == BACKGROUND) & (sw > 0))
        n_fg = int(np.count_nonzero((y != BACKGROUND) & (sw > 0)))
        keep = int(np.ceil(float(self.background_ratio) * max(n_fg, 1)))
        if len(bg) <= keep:
            return sw
        rng = np.random.default_rng(seed)
        drop = rng.choice(bg, size=len(bg) - keep, replace=False)
        sw = sw.copy()
        sw[drop] = 0.0
        return sw

    # -------------------------------------------------------------- inference
    def predict_features(self, ff: FrameFeatures):
        """Segment probabilities and labels from extracted features."""
        check_is_fitted(self, "classifier_")
        X = np.asarray(ff.X)[:, self.columns_]
        P = self.classifier_.predict_proba(X)
        U = -np.log(np.maximum(P, 1e-6))
        if self.crf and self.crf_weight_ > 0:
            c = alpha_expansion(U, np.asarray(ff.graph.edges), ff.weights, self.crf_weight_)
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
                          np.asarray(points, dtype=np.float32), np.asarray(normals, dtype=np.float32))

    def predict(self, frame: Frame) -> np.ndarray:
        """Pixel labels (uint8 HxW, 0..7): SVM then, with ``crf``, the CRF."""
        return self.predict_frame(frame).labels

    def predict_proba(self, frame: Frame) -> np.ndarray:
        """Calibrated SVM probabilities per pixel, float32 HxWx8 (before the CRF)."""
        return self.predict_frame(frame).proba

    def predict_parts(self, frame: Frame, min_pixels: int = 20, prediction: Prediction | None = None):
        """Parts a robot can act on (:func:`shmp.parts.extract_parts`)."""
        from shmp.parts import extract_parts

        pred = self.predict_frame(frame) if prediction is None else prediction
        return extract_parts(pred.labels, pred.points, pred.normals, pred.proba, frame.intrinsics,
                             min_pixels=min_pixels)

    # ------------------------------------------------------------ model files
    def _json_params(self) -> dict:
        p = self.get_params()
        f = p["features"]
        p["features"] = f if isinstance(f, str) else list(f)
        if p["crf_grid"] is not None:
            p["crf_grid"] = [float(g) for g in p["crf_grid"]]
        cw = p["class_weight"]
        if isinstance(cw, dict):
            p["class_weight"] = {str(int(k)): float(v) for k, v in cw.items()}
        if not isinstance(p["random_state"], (int, type(None))):
            p["random_state"] = None
        return p

    def save(self, path) -> str:
        """Write the fitted model to a no-pickle ``.npz`` model file.

        Returns the file's SHA-256 content hash. See :mod:`shmp._modelfile`.
        """
        from shmp._modelfile import save_model

        check_is_fitted(self, "classifier_")
        enc_arrays, enc_meta = self.encoder_.get_state()
        clf_arrays, clf_meta = self.classifier_.get_state()
        arrays = {f"hmp/{k}": v for k, v in enc_arrays.items()}
        arrays.update({f"svm/{k}": v for k, v in clf_arrays.items()})
        arrays["columns"] = np.asarray(self.columns_, dtype=np.int64)
        if self.crf_scores_ is not None:
            arrays["crf/scores"] = np.asarray(self.crf_scores_, dtype=np.float64)
            arrays["crf/grid"] = np.asarray(self.crf_grid_, dtype=np.float64)
        meta = {
            "model": "SHMP",
            "params": self._json_params(),
            "kinds": list(self.kinds_),
            "hmp": _jsonable(enc_meta),
            "svm": clf_meta,
            "crf_weight": float(self.crf_weight_),
            "data": _jsonable(self.data_manifest_),
        }
        return save_model(path, arrays, meta)

    @classmethod
    def load(cls, path) -> "SHMP":
        """Read a model file written by :meth:`save` (verified, no pickle).

        Raises
        ------
        ModelFileError
            Missing, altered, not a model file, or of another format version.
        """
        from shmp._modelfile import load_model
        from shmp.hmp import HMPEncoder

        arrays, meta = load_model(path)
        try:
            if meta.get("model") != "SHMP":
                raise ModelFileError(path, f"holds a {meta.get('model')!r}, not an SHMP model")
            params = dict(meta["params"])
            if isinstance(params.get("class_weight"), dict):
                params["class_weight"] = {int(k): v for k, v in params["class_weight"].items()}
            model = cls(**params)
            enc = {k[4:]: v for k, v in arrays.items() if k.startswith("hmp/")}
            svm = {k[4:]: v for k, v in arrays.items() if k.startswith("svm/")}
            model.encoder_ = HMPEncoder.from_state(enc, meta["hmp"])
            model.classifier_ = SuperpixelClassifier.from_state(svm, meta["svm"])
            model.columns_ = np.asarray(arrays["columns"], dtype=np.int64)
            model.kinds_ = tuple(meta["kinds"])
            model.crf_weight_ = float(meta["crf_weight"])
            model.crf_scores_ = arrays.get("crf/scores")
            model.crf_grid_ = arrays.get("crf/grid")
            model.data_manifest_ = meta.get("data", {})
            model.model_meta_ = meta
        except ModelFileError as e:
            raise ModelFileError(path, e.problem) from None
        except (KeyError, TypeError, ValueError, ConfigError) as e:
            raise ModelFileError(path, f"model content is inconsistent: {type(e).__name__}: {e}") from None
        if model.columns_.size and model.columns_.max() >= encoder_n_features(model.encoder_):
            raise ModelFileError(path, "feature columns exceed the encoder's output")
        return model


# ---------------------------------------------------------------------------
# helpers around the HMP encoder's interface
# ---------------------------------------------------------------------------
def _extract_task(model, frame, encoder, i):
    return model._extract(frame, encoder, i)[0]


def _set_progress(enc, progress):
    if "progress" in enc.get_params():
        enc.set_params(progress=progress)


def encoder_kinds(encoder) -> tuple[str, ...]:
    """Raw feature kinds an HMP encoder codes, in its output order."""
    kinds = getattr(encoder, "kinds_", None) or getattr(encoder, "kinds")
    return tuple(kinds)


def _slices_items(encoder):
    fs = encoder.feature_slices_
    return list(fs.items()) if isinstance(fs, dict) else list(fs)


def _key_kind(key) -> str:
    if isinstance(key, tuple):
        return str(key[0])
    s = str(key)
    for sep in ("/", ":", ".", " "):
        if sep in s:
            return s.split(sep, 1)[0]
    return s


def _kind_slices(encoder, kind) -> list:
    out = []
    for key, sl in _slices_items(encoder):
        if _key_kind(key) == kind:
            out.append(sl if isinstance(sl, slice) else slice(int(sl[0]), int(sl[1])))
    if not out:
        raise ConfigError(f"encoder.feature_slices_ has no columns of kind {kind!r}")
    return out


def encoder_n_features(encoder) -> int:
    n = getattr(encoder, "n_features_", None) or getattr(encoder, "n_features_out_", None)
    if n is not None:
        return int(n)
    stops = []
    for _, sl in _slices_items(encoder):
        stops.append(sl.stop if isinstance(sl, slice) else int(sl[1]))
    return int(max(stops))


def _jsonable(x):
    """Make numpy scalars/tuples in metadata JSON-friendly."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    return x
