"""The training frames' superpixels: targets, sample weights, the CRF's terms and the training matrix.

1. :func:`scan_frames` / :func:`training_set`: each superpixel's target (its
   majority ground-truth label) and sample weight, the rows of every frame
   stacked;
2. :func:`drop_background`: at most ``background_ratio`` background
   superpixels per affordance one keep a weight;
3. :func:`training_matrix`: the rows of weight > 0 in one float32 matrix.

"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shmp.classify import segment_label_counts, segment_targets
from shmp.classify.columns import FrameColumns
from shmp.core.errors import ConfigError, DataError
from shmp.core.labels import BACKGROUND

__all__ = ["CRFFrame", "FrameScan", "scan_frames", "training_matrix", "TrainingSet", "training_set", "check_frame_weight", "drop_background"]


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
    return TrainingSet(X, scan.y[kept], np.asarray(sample_weight)[kept], groups, FrameColumns(features, columns),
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
