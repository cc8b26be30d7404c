"""The training steps of :meth:`shmp.model.SHMP.fit_features`, as plain functions.

1. :func:`training_set`: each superpixel's target (its majority ground-truth
   label) and sample weight, the rows of every frame stacked.
2. :func:`drop_background`: at most ``background_ratio`` background
   superpixels per affordance one keep a weight.
3. :func:`grouped_folds`: frames split by tool (GroupKFold) for the held-out
   unaries.
4. :func:`fit_final_and_folds`: the final SVM and one SVM per fold, fitted
   together (independent fits, in processes with ``n_jobs``).
5. :func:`calibrate_on_folds`: the folds' held-out decision values fit the
   final SVM's softmax temperature; the folds' unaries are then held out.
6. :func:`choose_crf_weight`: the CRF weight ``w`` maximising the average
   class accuracy of the CRF labels on those held-out unaries, background
   excluded, the measure Table 2.2 reports (:func:`shmp.crf.select_crf_weight`).

:func:`fit_classifier_and_crf` runs steps 1 to 6 in that order;
:func:`fit_encoder` learns the HMP dictionaries that come before them.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sklearn.model_selection import GroupKFold
from tqdm.auto import tqdm

from shmp.core.parallel import fit_on_rows
from shmp.classify import segment_label_counts, segment_targets, unaries_from_proba
from shmp.crf import DEFAULT_WEIGHT_GRID, select_crf_weight
from shmp.core.labels import BACKGROUND
from shmp.core.errors import ConfigError, DataError
from shmp.classify.domains import AugmentedFrames, check_frame_domain, collapse_classifier

__all__ = [
    "BYTES_PER_VALUE",
    "CRFFrame",
    "FrameScan",
    "TrainingSet",
    "budget_rows",
    "calibrate_on_folds",
    "choose_crf_weight",
    "data_manifest",
    "drop_background",
    "encoder_columns",
    "fit_classifier_and_crf",
    "fit_encoder",
    "fit_final_and_folds",
    "grouped_folds",
    "memory_bytes",
    "scan_frames",
    "subsample_to_budget",
    "training_matrix",
    "training_set",
]


def fit_encoder(frames, kinds, *, preset, n_patches, dict_frames, seed, progress=False, patch_norm="bo"):
    """Learn the HMP dictionaries from the raw feature maps of training frames.

    Parameters
    ----------
    frames : sequence of Frame
    kinds : tuple of str
        Raw feature kinds to code.
    preset, n_patches
        :class:`~shmp.hmp.HMPEncoder` ``preset`` and ``n_patches``.
    patch_norm : {"bo", "channel"}
        Layer-1 patch preprocessing (:attr:`shmp.hmp.HMPConfig.patch_norm`).
    dict_frames : int or None
        At most this many frames, evenly spaced, give their maps (None: all).
    seed : int
    progress : bool

    Returns
    -------
    HMPEncoder
        Fitted.
    """
    from shmp.geometry import raw_feature_maps
    from shmp.hmp import HMPEncoder, get_architecture
    from shmp.model.frame_features import frame_geometry

    n = len(frames)
    k = n if dict_frames is None else min(n, int(dict_frames))
    idx = np.unique(np.linspace(0, n - 1, k).round().astype(int))
    maps_list = []
    for i in tqdm(idx, desc="raw feature maps (dictionaries)", unit="frame", disable=not progress):
        f = frames[int(i)]
        points, normals, _ = frame_geometry(f)
        maps_list.append(raw_feature_maps(f, kinds, points=points, normals=normals))
    cfg = dataclasses.replace(get_architecture(preset), patch_norm=patch_norm)
    enc = HMPEncoder(kinds=kinds, preset=preset, config=cfg, n_patches=n_patches, random_state=seed,
                     progress=progress)
    return enc.fit(maps_list)


def fit_classifier_and_crf(features, columns, new_classifier, *, seed, sample_weight, background_ratio, crf,
                           crf_weight, crf_grid, cv, calibration, n_jobs, frame_weight=None,
                           crf_include_background: bool = False, memory=None, info: dict | None = None,
                           frame_domain=None, target_domain: int | None = None):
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
    seed : int
        Seeds the background draw (and the budget's).
    sample_weight, background_ratio, crf, crf_weight, crf_grid, cv, calibration, n_jobs
        As the :class:`~shmp.model.SHMP` parameters.
    frame_weight : array-like of float, shape (n_frames,), optional
        Multiplies the weights of every superpixel of a frame (e.g. real
        frames weighed above synthetic ones); see :func:`training_set`.
    crf_include_background : bool, default False
        The criterion of :func:`choose_crf_weight`: average class accuracy
        without (default, Table 2.2's measure) or with the background class.
    memory : int or None
        Bytes for the training matrix and one SVM fit's copies of it
        (:func:`budget_rows`); None: no bound.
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
    out = _fit_classifier_and_crf(features, columns, new_classifier, seed=seed, sample_weight=sample_weight,
                                  background_ratio=background_ratio, crf=crf, crf_weight=crf_weight,
                                  crf_grid=crf_grid, cv=cv, calibration=calibration, n_jobs=n_jobs,
                                  frame_weight=frame_weight, crf_include_background=crf_include_background,
                                  memory=memory, info=info)
    if domains is None:
        return out
    return (collapse_classifier(out[0], n_plain, target), *out[1:])


def _fit_classifier_and_crf(features, columns, new_classifier, *, seed, sample_weight, background_ratio, crf,
                            crf_weight, crf_grid, cv, calibration, n_jobs, frame_weight, crf_include_background,
                            memory, info):
    """:func:`fit_classifier_and_crf` on the frames as they are (one domain, or already augmented)."""
    want_cv = bool(crf) and crf_weight == "cv"
    scan = scan_frames(features, sample_weight, frame_weight, crf_terms=want_cv)
    sw = drop_background(scan.y, scan.sample_weight, background_ratio, seed)
    n_weighted = int(np.count_nonzero(sw > 0))
    max_rows = None
    if memory is not None:
        share = want_cv and len(np.unique(scan.frame_groups)) >= 2
        n_fits = 1 + (len(grouped_folds(scan.frame_groups, cv)) if share else 0)
        max_rows = budget_rows(memory, len(columns), n_jobs, n_fits)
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
        U = calibrate_on_folds(classifier, fold_models, folds, ts, calibration)
    else:
        warnings.warn("one tool only: the CRF weight is chosen on in-sample unaries", stacklevel=3)
        U = [classifier.unaries(x) for x in ts.frame_X]
    return (classifier, *choose_crf_weight(U, scan.crf_frames, ts.frame_groups, grid=crf_grid, n_splits=cv,
                                           include_background=crf_include_background))


#: Bytes per value of the training matrix that a budget (``memory``) counts
#: for one SVM fit: the float32 matrix itself (4), the rows of a fold taken
#: from it (4), their standardised float64 copy in
#: :meth:`~shmp.classify.SuperpixelClassifier.fit` (8) and liblinear's own
#: copy, one 16-byte ``feature_node`` per value (16).
BYTES_PER_VALUE = 4 + 4 + 8 + 16


def memory_bytes(value) -> int | None:
    """A memory budget in bytes: None, a number of bytes, or text such as ``"4GB"``, ``"512MiB"``, ``"4e9"``.

    Decimal units (kB, MB, GB, TB: powers of 1000) and binary ones (KiB,
    MiB, GiB, TiB: powers of 1024); case and spaces do not matter.

    Raises
    ------
    ConfigError
        Not a positive size.
    """
    if value is None:
        return None
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        n = int(value)
    else:
        import re

        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([kmgt]i?b?|b)?\s*", str(value).lower())
        if m is None or isinstance(value, bool):
            raise ConfigError(f"memory must be a size such as 4GB, 512MiB or a number of bytes, got {value!r}")
        unit = (m.group(2) or "b").rstrip("b")
        scale = {"": 1, "k": 10**3, "m": 10**6, "g": 10**9, "t": 10**12,
                 "ki": 2**10, "mi": 2**20, "gi": 2**30, "ti": 2**40}[unit]
        n = int(float(m.group(1)) * scale)
    if n < 1:
        raise ConfigError(f"memory must be a positive size, got {value!r}")
    return n


def budget_rows(memory, n_columns: int, n_jobs=None, n_fits: int = 1) -> int:
    """Training rows that fit in ``memory`` bytes (:data:`BYTES_PER_VALUE` per value and fit).

    With ``n_jobs`` local processes, up to ``min(n_jobs, n_fits)`` fits run
    at once, each with its own copies; the float32 matrix is counted once.

    Raises
    ------
    ConfigError
        If not even one row fits.
    """
    memory = memory_bytes(memory)
    import os

    jobs = 1 if n_jobs is None else int(n_jobs) if int(n_jobs) > 0 else (os.cpu_count() or 1)
    par = max(1, min(int(n_fits), jobs))
    per_row = max(1, int(n_columns)) * (4 + par * (BYTES_PER_VALUE - 4))
    rows = memory // per_row
    if rows < 1:
        raise ConfigError(f"memory={memory} bytes holds no training row of {n_columns} features "
                          f"({per_row} bytes a row); give more")
    return int(rows)


def subsample_to_budget(sample_weight, frame_of_row, frame_groups, max_rows: int, seed) -> np.ndarray:
    """Zero the weight of rows beyond ``max_rows``, the same number from every tool where it can.

    The weighted rows of each group (tool) are kept up to a common cap, the
    largest for which the kept rows number at most ``max_rows`` (left-over
    rows go, one each, to the groups above the cap, in sorted order); a
    group's kept rows are drawn at random (seeded), all its classes alike.

    Parameters
    ----------
    sample_weight : ndarray, shape (n,)
        Rows of weight 0 are not counted.
    frame_of_row : ndarray of int, shape (n,)
    frame_groups : ndarray of str, shape (n_frames,)
    max_rows : int
    seed : int
        With the draw's own stream (``default_rng([seed, 1])``).

    Returns
    -------
    ndarray
        ``sample_weight`` itself when it fits, else a copy.
    """
    sw = sample_weight
    live = np.flatnonzero(sw > 0)
    if len(live) <= max_rows:
        return sw
    names, gid = np.unique(np.asarray(frame_groups)[np.asarray(frame_of_row)[live]], return_inverse=True)
    counts = np.bincount(gid, minlength=len(names))
    # the largest common cap q with sum(min(count, q)) <= max_rows
    lo, hi = 0, int(counts.max())
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if np.minimum(counts, mid).sum() <= max_rows else (lo, mid - 1)
    quota = np.minimum(counts, lo)
    spare = int(max_rows - quota.sum())
    for g in np.flatnonzero(counts > lo)[:spare]:
        quota[g] += 1
    rng = np.random.default_rng([int(seed), 1])
    keep = np.zeros(len(sw), dtype=bool)
    for g in range(len(names)):
        rows = live[gid == g]
        keep[rows if quota[g] >= len(rows) else rng.choice(rows, size=int(quota[g]), replace=False)] = True
    out = sw.copy()
    out[~keep] = 0.0
    return out


@dataclass(eq=False)
class CRFFrame:
    """What the CRF weight search needs of a training frame (:func:`choose_crf_weight`), a few kB.

    Attributes
    ----------
    edges : ndarray of int, shape (n_edges, 2)
        The region graph's edges.
    weights : ndarray of float64, shape (n_edges,)
        Their eq. 2.4 weights (:attr:`FrameFeatures.weights`).
    label_counts : ndarray of int64, shape (n_segments, 8)
        :func:`shmp.classify.segment_label_counts`.
    """

    edges: np.ndarray
    weights: np.ndarray
    label_counts: np.ndarray


@dataclass(eq=False)
class FrameScan:
    """The first pass over the training frames (:func:`scan_frames`): no features.

    Attributes
    ----------
    y, sample_weight : ndarray, shape (n_rows,)
        As :class:`TrainingSet`, for every superpixel of every frame.
    frame_of_row : ndarray of int64, shape (n_rows,)
    bounds : ndarray of int, shape (n_frames + 1,)
    frame_groups : ndarray of str, shape (n_frames,)
    crf_frames : list of CRFFrame or None
    """

    y: np.ndarray
    sample_weight: np.ndarray
    frame_of_row: np.ndarray
    bounds: np.ndarray
    frame_groups: np.ndarray
    crf_frames: list | None


def scan_frames(features, sample_weight: str = "purity", frame_weight=None, crf_terms: bool = False) -> FrameScan:
    """Targets and weights of every superpixel, one frame at a time, without their features.

    Each frame's ``labels``, ``segments`` (and, with ``crf_terms``, its
    ``graph``) are read; ``X`` only for its number of rows
    (:attr:`FrameFeatures.n_rows`). The weights are those of
    :func:`training_set`.

    Raises
    ------
    DataError
        A frame without ground-truth labels.
    ConfigError
        A bad ``frame_weight`` (:func:`training_set`).
    """
    fw = check_frame_weight(frame_weight, len(features))
    ys, ws, groups, crf_frames = [], [], [], [] if crf_terms else None
    for i in range(len(features)):
        f = features[i]
        labels, segments = f.labels, f.segments
        if labels is None:
            raise DataError(None, f"frame {f.name or '?'} has no ground-truth labels")
        n = f.n_rows
        y, purity, npx = segment_targets(labels, segments, n)
        w = _inactive_zero(f, {"purity": purity, "pixels": purity * npx, "none": (npx > 0).astype(float)}[sample_weight])
        if fw[i] != 1.0:
            w = w * fw[i]
        ys.append(y)
        ws.append(w)
        groups.append(_group(f))
        if crf_terms:
            crf_frames.append(CRFFrame(np.asarray(f.graph.edges), f.weights, segment_label_counts(labels, segments, n)))
    bounds = np.cumsum([0] + [len(a) for a in ys])
    frame_of_row = np.repeat(np.arange(len(ys), dtype=np.int64), np.diff(bounds))
    return FrameScan(np.concatenate(ys) if ys else np.zeros(0, np.int64), np.concatenate(ws) if ws else np.zeros(0),
                     frame_of_row, bounds, np.array(groups, dtype=str), crf_frames)


class _FrameColumns(Sequence):
    """Every superpixel's features of frame ``i`` (the model's columns, float32), read when indexed."""

    def __init__(self, features, columns):
        self.features, self.columns = features, columns

    def __len__(self):
        return len(self.features)

    def __getitem__(self, i):
        return _frame_columns(self.features[i], self.columns)


def _frame_columns(f, columns) -> np.ndarray:
    X = np.asarray(f.X)
    return np.take(X if X.dtype in (np.float32, np.float64) else X.astype(np.float32), columns, axis=1)


def training_matrix(features, columns, scan: FrameScan, sample_weight) -> TrainingSet:
    """The rows of weight > 0, their features in one float32 matrix, filled frame by frame.

    Returns
    -------
    TrainingSet
        ``X`` holds only the weighted rows (in frame order); ``frame_rows``
        says which superpixels of each frame they are, ``frame_X`` reads a
        frame's features (all its superpixels) when indexed.
    """
    columns = np.asarray(columns, dtype=np.intp)
    kept = np.flatnonzero(np.asarray(sample_weight) > 0)
    bounds = np.searchsorted(kept, scan.bounds)
    X = np.empty((len(kept), len(columns)), dtype=np.float32)
    frame_rows = []
    for i in range(len(scan.bounds) - 1):
        local = kept[bounds[i]:bounds[i + 1]] - scan.bounds[i]
        frame_rows.append(local)
        if len(local):
            X[bounds[i]:bounds[i + 1]] = np.asarray(features[i].X)[local][:, columns]
    groups = scan.frame_groups[scan.frame_of_row[kept]] if len(kept) else np.zeros(0, dtype=str)
    return TrainingSet(X, scan.y[kept], np.asarray(sample_weight)[kept], groups, _FrameColumns(features, columns),
                       bounds, scan.frame_groups, frame_rows)


@dataclass(eq=False)
class TrainingSet:
    """The SVM's training rows: every frame's superpixels, stacked.

    Attributes
    ----------
    X : ndarray, shape (n_rows, n_columns)
        Pooled features (the model's columns only).
    y : ndarray of int64, shape (n_rows,)
        Majority ground-truth label of each superpixel.
    sample_weight : ndarray of float64, shape (n_rows,)
    groups : ndarray of str, shape (n_rows,)
        Group (tool) of each row.
    frame_X : sequence of ndarray
        ``X`` of each frame: views of rows ``bounds[i]:bounds[i + 1]`` of ``X``
        or, from :func:`training_matrix`, every superpixel of frame ``i``
        read when indexed.
    bounds : ndarray of int, shape (n_frames + 1,)
    frame_groups : ndarray of str, shape (n_frames,)
    frame_rows : list of ndarray of int, or None
        Which superpixels of frame ``i`` rows ``bounds[i]:bounds[i + 1]``
        are (:func:`training_matrix`); None: all of them.
    """

    X: np.ndarray
    y: np.ndarray
    sample_weight: np.ndarray
    groups: np.ndarray
    frame_X: list
    bounds: np.ndarray
    frame_groups: np.ndarray
    frame_rows: list | None = None

    def rows(self, frames) -> np.ndarray:
        """Row indices of the frames ``frames`` (in order)."""
        return np.concatenate([np.arange(self.bounds[i], self.bounds[i + 1]) for i in frames])


def training_set(features, columns, sample_weight: str = "purity", frame_weight=None) -> TrainingSet:
    """Targets and weights of the superpixels of labelled frames.

    Parameters
    ----------
    features : list of FrameFeatures
        With ground-truth labels.
    columns : ndarray of int
        Columns of ``FrameFeatures.X`` that the classifier uses.
    sample_weight : {"purity", "pixels", "none"}
        Each superpixel's weight: the fraction of its pixels that carry its
        majority label, its pixel count times that fraction, or 1 (0 for an
        empty segment id); see :func:`shmp.classify.segment_targets`.
    frame_weight : array-like of float, shape (n_frames,), optional
        Multiplies every superpixel weight of a frame (finite, ``>= 0``);
        None weighs every frame 1.

    Returns
    -------
    TrainingSet

    Raises
    ------
    ConfigError
        If ``frame_weight`` has the wrong length or a negative or non-finite
        entry.
    """
    fw = check_frame_weight(frame_weight, len(features))
    columns = np.asarray(columns, dtype=np.intp)
    ys, ws, gs = [], [], []
    for f, fwi in zip(features, fw):
        y, purity, npx = segment_targets(f.labels, f.segments, len(f.X))
        w = _inactive_zero(f, {"purity": purity, "pixels": purity * npx, "none": (npx > 0).astype(float)}[sample_weight])
        if fwi != 1.0:
            w = w * fwi
        ys.append(y)
        ws.append(w)
        gs.append(np.full(len(y), _group(f), dtype=object))
    bounds = np.cumsum([0] + [len(a) for a in ys])
    # memory: one matrix, filled frame by frame; each frame's rows are a view of it (no second copy)
    dtype = np.result_type(*[np.asarray(f.X).dtype for f in features]) if features else np.float64
    X = np.empty((int(bounds[-1]), len(columns)), dtype=dtype)
    frame_X = []
    for i, f in enumerate(features):
        block = X[bounds[i]:bounds[i + 1]]
        np.take(np.asarray(f.X, dtype=dtype), columns, axis=1, out=block)
        frame_X.append(block)
    frame_groups = np.array([_group(f) for f in features], dtype=str)
    return TrainingSet(X, np.concatenate(ys), np.concatenate(ws), np.concatenate(gs).astype(str),
                       frame_X, bounds, frame_groups)


def _inactive_zero(f, w) -> np.ndarray:
    """``w`` with the superpixels outside the frame's region of interest (``f.active`` False) at 0.

    A model with ``roi`` labels them background without coding them
    (:class:`~shmp.model.frame_features.FrameFeatures`); their rows are zero
    and are not trained on.
    """
    active = getattr(f, "active", None)
    return w if active is None else w * np.asarray(active, dtype=bool)


def check_frame_weight(frame_weight, n_frames: int) -> np.ndarray:
    """``frame_weight`` as float64 of length ``n_frames`` (ones for None); ConfigError if invalid."""
    if frame_weight is None:
        return np.ones(n_frames)
    fw = np.asarray(frame_weight, dtype=np.float64).ravel()
    if len(fw) != n_frames:
        raise ConfigError(f"frame_weight has {len(fw)} entries for {n_frames} frames")
    if not np.all(np.isfinite(fw)) or np.any(fw < 0):
        raise ConfigError("frame_weight must be finite and >= 0")
    return fw


def _group(f) -> str:
    return f.group if f.group is not None else f.name


def drop_background(y, sample_weight, ratio, seed) -> np.ndarray:
    """Zero the weight of background superpixels beyond ``ratio`` per affordance one.

    Parameters
    ----------
    y : ndarray of int, shape (n,)
    sample_weight : ndarray, shape (n,)
        Rows of weight 0 count neither way.
    ratio : float or None
        At most ``ceil(ratio * n_affordance)`` background rows keep their
        weight (drawn at random); None keeps all.
    seed : int
        Seeds :func:`numpy.random.default_rng` for the draw.

    Returns
    -------
    ndarray
        ``sample_weight`` itself when nothing is dropped, else a copy.
    """
    sw = sample_weight
    if ratio is None:
        return sw
    bg = np.flatnonzero((y == BACKGROUND) & (sw > 0))
    n_fg = int(np.count_nonzero((y != BACKGROUND) & (sw > 0)))
    keep = int(np.ceil(float(ratio) * max(n_fg, 1)))
    if len(bg) <= keep:
        return sw
    rng = np.random.default_rng(seed)
    drop = rng.choice(bg, size=len(bg) - keep, replace=False)
    sw = sw.copy()
    sw[drop] = 0.0
    return sw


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
        an eighth class, the former criterion. Without the background an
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


#: Which HMP layers a model's features take (:func:`encoder_columns`).
FEATURE_LAYERS = ("tops", "all")


def encoder_columns(encoder, kinds, layers: str = "all") -> np.ndarray:
    """Columns of an HMP encoder's output that code ``kinds`` (in that order).

    ``layers="tops"``: the top layer of each path, P1's layer 2 and P2's
    layer 3, as M-HMP concatenates its paths (Bo et al. 2013; thesis
    section 2.7.1 gives "a 4600 dimensional feature", which the thesis
    architecture's 1000 + 150 top atoms of the four kinds of *All* make).
    ``layers="all"``: every layer's pooled codes, layer 1 included (shmp
    0.1 before this option; 5,050 columns for *All* at the thesis architecture).

    Raises
    ------
    ConfigError
        If the encoder codes none of some kind, or ``layers`` is unknown.
    """
    if layers not in FEATURE_LAYERS:
        raise ConfigError(f"feature_layers must be one of {FEATURE_LAYERS}, got {layers!r}")
    enc_kinds = tuple(encoder.kinds_)
    missing = [k for k in kinds if k not in enc_kinds]
    if missing:
        raise ConfigError(f"encoder has no features of kind(s) {missing} (it codes {enc_kinds})")
    top = None if layers == "all" else [2, 3] if "P2" in encoder.config_.paths else [2]
    if layers == "all" and enc_kinds == tuple(kinds):
        return np.arange(int(encoder.n_features_out_), dtype=np.int64)
    cols = [np.asarray(encoder.columns(kinds=[k], layers=top), dtype=np.int64) for k in kinds]
    return np.concatenate(cols).astype(np.int64)


def data_manifest(frames) -> dict:
    """What a model was trained on, for the model file.

    ``frames.describe()`` when the frames have it (:class:`~shmp.io.UMDDataset`,
    :class:`~shmp.io.MultiDataset`: the datasets, their weights and
    augmentation); otherwise the frame count and what the frames tell.
    """
    describe = getattr(frames, "describe", None)
    if callable(describe):
        return dict(describe())
    m = {"n_frames": len(frames)}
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
