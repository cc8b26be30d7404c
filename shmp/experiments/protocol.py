"""Evaluation protocols and the per-test-set accumulator of the metrics.

Two protocols decide which pixels of a frame are scored:

``authors``
    The authors' published evaluation code: crop rows 40:469 and columns
    20:589 (1-based, inclusive; ``[39:469, 19:589]`` 0-based) of a 640x480
    frame, resize by 0.5 as MATLAB's ``imresize`` does (nearest neighbour for
    label and rank maps, bilinear with antialiasing for probability maps),
    crop to the bounding box of all labelled pixels, and score each
    affordance's F^w only on images whose ground truth contains it. Frames
    that are not 640x480 (the square crops of the real samples, say) skip the
    fixed crop but are still resized and cropped to their labels.
``full``
    The whole frame at full resolution; an affordance's F^w is still only
    scored on images whose ground truth contains it.

:func:`prepare` applies a protocol to one frame's arrays;
:class:`Evaluation` accumulates F^w, R^w, Kendall tau and class accuracy over
a test set and writes ``metrics.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from shmp.data.labels import AFFORDANCES, BACKGROUND, LABEL_NAMES, N_AFFORDANCES, N_CLASSES
from shmp.errors import ConfigError
from shmp.metrics import (
    class_accuracy_from_confusion,
    confusion_matrix,
    pixel_kendall_tau,
    rank_weighted_fmeasure,
    weighted_fmeasure,
)

__all__ = ["Protocol", "AUTHORS", "FULL", "PROTOCOLS", "get_protocol", "imresize", "label_box", "prepare", "Evaluation"]


@dataclass(frozen=True)
class Protocol:
    """How a frame is cropped and resized before it is scored.

    Parameters
    ----------
    name : str
        Name used in reports and ``metrics.json``.
    crop : ((int, int), (int, int)) or None
        Fixed crop ``((row0, row1), (col0, col1))``, 0-based half-open, applied
        only to frames of shape ``crop_frame_shape``.
    crop_frame_shape : (int, int)
        ``(H, W)`` of the frames the fixed crop is meant for.
    scale : float
        Resize factor after the fixed crop (MATLAB ``imresize`` semantics;
        1 = no resize).
    crop_to_labels : bool
        Crop to the bounding box of the labelled (non-background) pixels.
    resize_all : bool
        Resize frames of other shapes too (default); if False only frames of
        ``crop_frame_shape`` are resized, e.g. for low-resolution synthetic
        presets.

    Notes
    -----
    Under every protocol an affordance's F^w is scored only on images whose
    ground truth (after cropping) contains it: F^w of an empty mask is
    undefined (:func:`shmp.metrics.weighted_fmeasure` returns NaN).
    """

    name: str
    crop: tuple[tuple[int, int], tuple[int, int]] | None = None
    crop_frame_shape: tuple[int, int] = (480, 640)
    scale: float = 1.0
    crop_to_labels: bool = False
    resize_all: bool = True

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"Protocol.name must be a non-empty string, got {self.name!r}")
        if self.crop is not None:
            try:
                (r0, r1), (c0, c1) = self.crop
                ok = all(isinstance(v, (int, np.integer)) for v in (r0, r1, c0, c1))
            except (TypeError, ValueError):
                ok = False
            if not ok or not (0 <= r0 < r1 <= self.crop_frame_shape[0] and 0 <= c0 < c1 <= self.crop_frame_shape[1]):
                raise ConfigError(f"Protocol.crop must be ((row0, row1), (col0, col1)) inside "
                                  f"{self.crop_frame_shape}, got {self.crop!r}")
        s = float(self.scale)
        if not (math.isfinite(s) and 0 < s <= 1):
            raise ConfigError(f"Protocol.scale must be in (0, 1], got {self.scale!r}")


#: The authors' protocol (MATLAB: ``im(40:469, 20:589)``, ``imresize(., 0.5)``,
#: bounding box of the labels).
AUTHORS = Protocol("authors", crop=((39, 469), (19, 589)), scale=0.5, crop_to_labels=True)
#: Whole frames at full resolution.
FULL = Protocol("full")
#: The named protocols, by name.
PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (AUTHORS, FULL)}


def get_protocol(protocol) -> Protocol:
    """A :class:`Protocol` from its name (``'authors'``, ``'full'``) or itself."""
    if isinstance(protocol, Protocol):
        return protocol
    try:
        return PROTOCOLS[str(protocol).strip().lower()]
    except KeyError:
        raise ConfigError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}") from None


# --------------------------------------------------------------------------
# MATLAB imresize along one axis
# --------------------------------------------------------------------------

def _box(x):
    return ((-0.5 <= x) & (x < 0.5)).astype(np.float64)


def _triangle(x):
    return (1 + x) * ((-1 <= x) & (x < 0)) + (1 - x) * ((0 <= x) & (x <= 1))


@lru_cache(maxsize=64)
def _contributions(in_len: int, scale: float, method: str):
    """Indices (0-based) and weights of MATLAB ``imresize`` along one axis.

    Follows ``imresize>contributions``: output pixel ``x`` (1-based) samples
    the input at ``u = x / scale + 0.5 (1 - 1 / scale)``; when shrinking
    with antialiasing (the default of every method but ``'nearest'``) the
    kernel is stretched by ``1 / scale``; weights are normalised per output
    pixel; indices outside the image are mirrored (edge repeated).
    """
    out_len = int(math.ceil(scale * in_len))
    if method == "nearest":
        kernel, width, antialias = _box, 1.0, False
    elif method == "bilinear":
        kernel, width, antialias = _triangle, 2.0, True
    else:  # pragma: no cover - internal
        raise ValueError(method)
    if scale < 1 and antialias:
        def h(x):
            return scale * kernel(scale * x)
        width = width / scale
    else:
        h = kernel
    x = np.arange(1, out_len + 1, dtype=np.float64)
    u = x / scale + 0.5 * (1 - 1 / scale)
    left = np.floor(u - width / 2)
    P = int(math.ceil(width)) + 2
    ind = left[:, None] + np.arange(P)[None, :]
    w = h(u[:, None] - ind)
    w = w / w.sum(axis=1, keepdims=True)
    aux = np.concatenate([np.arange(in_len), np.arange(in_len - 1, -1, -1)])
    ind = aux[np.mod(ind.astype(np.int64) - 1, aux.size)]  # 1-based -> mirrored 0-based
    ind.setflags(write=False)
    w.setflags(write=False)
    return ind, w


def _resize_axis(a: np.ndarray, axis: int, scale: float, method: str) -> np.ndarray:
    ind, w = _contributions(a.shape[axis], float(scale), method)
    if method == "nearest":
        pick = ind[np.arange(ind.shape[0]), np.argmax(w, axis=1)]
        return np.take(a, pick, axis=axis)
    a = np.moveaxis(a, axis, 0)
    out = np.zeros((ind.shape[0],) + a.shape[1:], dtype=np.float64)
    shape = (-1,) + (1,) * (a.ndim - 1)
    for t in range(ind.shape[1]):
        out += w[:, t].reshape(shape) * a[ind[:, t]]
    return np.moveaxis(out, 0, axis)


def imresize(a, scale: float, method: str = "nearest") -> np.ndarray:
    """Resize the first two axes of ``a`` like MATLAB's ``imresize(a, scale, method)``.

    Parameters
    ----------
    a : ndarray, shape (H, W) or (H, W, C)
    scale : float
        Factor in (0, 1]; the output is ``ceil(scale * H) x ceil(scale * W)``.
    method : {'nearest', 'bilinear'}
        ``'nearest'`` keeps values and dtype (use it for label and rank
        maps); ``'bilinear'`` returns float64 and, as MATLAB does when it
        shrinks, antialiases (for ``scale = 0.5`` each output pixel is the
        ``[1, 3, 3, 1] / 8`` weighted mean of 4x4 input pixels).

    Returns
    -------
    ndarray
        The resized array. Bilinear output is clipped to the range of the
        input, so probabilities stay in [0, 1] despite rounding.

    Notes
    -----
    With ``scale = 0.5`` and ``'nearest'``, MATLAB (and this function) picks
    the 0-based rows and columns ``1, 3, 5, ...``.
    """
    a = np.asarray(a)
    scale = float(scale)
    if a.ndim not in (2, 3):
        raise ConfigError(f"imresize expects an (H, W) or (H, W, C) array, got shape {a.shape}")
    if method not in ("nearest", "bilinear"):
        raise ConfigError(f"method must be 'nearest' or 'bilinear', got {method!r}")
    if not (0 < scale <= 1):
        raise ConfigError(f"scale must be in (0, 1], got {scale}")
    if scale == 1 or a.size == 0:
        return a.astype(np.float64) if method == "bilinear" else a
    out = _resize_axis(a, 0, scale, method)
    out = _resize_axis(out, 1, scale, method)
    if method == "bilinear":
        out = np.clip(out, float(a.min()), float(a.max()))
    return out


# --------------------------------------------------------------------------
# Applying a protocol to a frame
# --------------------------------------------------------------------------

def label_box(*label_maps, margin: float = 0.0, min_margin: int = 0):
    """Row and column slices around the labelled pixels of the maps, grown by a margin.

    With no margin, the bounding box of the ``authors`` protocol's last crop;
    :func:`shmp.experiments.report.plot_overlay` adds one around the tool.

    Parameters
    ----------
    *label_maps : ndarray of int, shape (H, W)
    margin : float
        Added on every side, as a fraction of the box's larger side.
    min_margin : int
        At least this many pixels on every side.

    Returns
    -------
    (slice, slice)
        The whole image when no map has a labelled (non-background) pixel.
    """
    h, w = np.asarray(label_maps[0]).shape
    fg = np.zeros((h, w), dtype=bool)
    for m in label_maps:
        fg |= np.asarray(m) != BACKGROUND
    if not fg.any():
        return slice(0, h), slice(0, w)
    rows = np.flatnonzero(fg.any(axis=1))
    cols = np.flatnonzero(fg.any(axis=0))
    pad = max(int(min_margin), int(round(margin * max(rows[-1] - rows[0] + 1, cols[-1] - cols[0] + 1))))
    return (slice(max(0, rows[0] - pad), min(h, rows[-1] + 1 + pad)),
            slice(max(0, cols[0] - pad), min(w, cols[-1] + 1 + pad)))


@dataclass(frozen=True)
class _Window:
    """The crop/resize plan of one frame, shared by all its arrays."""

    crop: tuple[slice, slice] | None
    scale: float
    bbox: tuple[slice, slice] | None

    def labels(self, a):
        if a is None:
            return None
        if self.crop is not None:
            a = a[self.crop]
        a = imresize(a, self.scale, "nearest")
        if self.bbox is not None:
            a = a[self.bbox]
        return np.ascontiguousarray(a)

    def probs(self, a):
        if a is None:
            return None
        if self.crop is not None:
            a = a[self.crop]
        a = imresize(a, self.scale, "bilinear")
        if self.bbox is not None:
            a = a[self.bbox]
        return np.ascontiguousarray(a)


def _window(protocol: Protocol, labels: np.ndarray) -> _Window:
    crop = None
    native = labels.shape[:2] == tuple(protocol.crop_frame_shape)
    if protocol.crop is not None and native:
        (r0, r1), (c0, c1) = protocol.crop
        crop = (slice(r0, r1), slice(c0, c1))
    scale = float(protocol.scale) if (native or protocol.resize_all) else 1.0
    w = _Window(crop, scale, None)
    if not protocol.crop_to_labels:
        return w
    # nothing labelled: the box is the whole (cropped, resized) frame
    return _Window(crop, w.scale, label_box(w.labels(labels)))


def _check_frame_arrays(prob_maps, labels, ranks, pred_labels=None):
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise ConfigError(f"labels must be an (H, W) label map, got shape {labels.shape}")
    if labels.dtype == bool or not np.issubdtype(labels.dtype, np.integer):
        raise ConfigError(f"labels must be integer label ids, got dtype {labels.dtype}")
    if labels.size and (labels.min() < 0 or labels.max() >= N_CLASSES):
        raise ConfigError(f"labels must lie in 0..{N_CLASSES - 1}, got values in [{labels.min()}, {labels.max()}]")
    hw = labels.shape
    if prob_maps is not None:
        prob_maps = np.asarray(prob_maps)
        if prob_maps.shape != hw + (N_CLASSES,):
            raise ConfigError(f"prob_maps must have shape {hw + (N_CLASSES,)} (one map per label id), "
                              f"got {prob_maps.shape}")
        if not np.issubdtype(prob_maps.dtype, np.floating):
            raise ConfigError(f"prob_maps must be floating point, got dtype {prob_maps.dtype}")
        if prob_maps.size:
            lo, hi = float(prob_maps.min()), float(prob_maps.max())
            if not (math.isfinite(lo) and math.isfinite(hi)) or lo < 0 or hi > 1:
                raise ConfigError(f"prob_maps must be finite probabilities in [0, 1], got values in [{lo:g}, {hi:g}]")
    if ranks is not None:
        ranks = np.asarray(ranks)
        if ranks.shape != hw + (N_AFFORDANCES,):
            raise ConfigError(f"ranks must have shape {hw + (N_AFFORDANCES,)}, got {ranks.shape}")
        if ranks.dtype == bool or not np.issubdtype(ranks.dtype, np.integer):
            raise ConfigError(f"ranks must be integer ranks, got dtype {ranks.dtype}")
    if pred_labels is not None:
        pred_labels = np.asarray(pred_labels)
        if pred_labels.shape != hw:
            raise ConfigError(f"pred_labels must have shape {hw}, got {pred_labels.shape}")
        if pred_labels.dtype == bool or not np.issubdtype(pred_labels.dtype, np.integer):
            raise ConfigError(f"pred_labels must be integer label ids, got dtype {pred_labels.dtype}")
        if pred_labels.size and (pred_labels.min() < 0 or pred_labels.max() >= N_CLASSES):
            raise ConfigError(f"pred_labels must lie in 0..{N_CLASSES - 1}")
    return prob_maps, labels, ranks, pred_labels


def prepare(protocol, prob_maps, labels, ranks):
    """Crop and resize one frame's maps as a protocol says.

    Parameters
    ----------
    protocol : Protocol or {'authors', 'full'}
    prob_maps : ndarray, shape (H, W, 8), or None
        Predicted probability of each label id (background first), in [0, 1].
    labels : ndarray of int, shape (H, W)
        Ground-truth label ids.
    ranks : ndarray of int, shape (H, W, 7), or None
        Ground-truth ranks of the seven affordances.

    Returns
    -------
    probs : ndarray of float64, shape (h, w, 8), or None
        Resized bilinearly (MATLAB ``imresize`` with antialiasing).
    labels : ndarray, shape (h, w)
        Resized by nearest neighbour.
    ranks : ndarray, shape (h, w, 7), or None
        Resized by nearest neighbour.

    Raises
    ------
    ConfigError
        On an unknown protocol or arrays of the wrong shape, type or range.

    Notes
    -----
    The probability maps are resized bilinearly because the authors' code
    calls ``imresize`` with MATLAB's default method on its continuous maps;
    labels and ranks must keep their integer values, hence nearest
    neighbour (the 0-based odd rows and columns at scale 0.5). When a frame
    has no labelled pixel, the bounding-box crop keeps the whole frame.
    """
    protocol = get_protocol(protocol)
    prob_maps, labels, ranks, _ = _check_frame_arrays(prob_maps, labels, ranks)
    w = _window(protocol, labels)
    return w.probs(prob_maps), w.labels(labels), w.labels(ranks)


# --------------------------------------------------------------------------
# Accumulating the metrics over a test set
# --------------------------------------------------------------------------

_METRICS = ("fw", "rw", "tau", "accuracy")


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return None if not math.isfinite(x) else x
    if isinstance(x, np.integer):
        return int(x)
    return x


def _nanmean(a) -> float:
    a = np.asarray(a, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


class Evaluation:
    """Accumulate the thesis's metrics over the frames of a test set.

    Parameters
    ----------
    protocol : Protocol or {'authors', 'full'}, default 'authors'
        How frames are cropped and resized before scoring.
    beta : float, default 1.0
        ``beta`` of F^w and R^w.
    rw_images : {'all', 'present'}, default 'all'
        Which images enter an affordance's mean R^w: every ranked test image
        (an image where the affordance has no rank-r pixels contributes 0 for
        that rank), or only images whose ground truth contains the
        affordance, as F^w.

    Attributes
    ----------
    confusion_ : ndarray of int64, shape (8, 8)
        Pixel confusion matrix pooled over all frames (rows ground truth).
    n_frames_ : int
        Frames added.

    Notes
    -----
    Per affordance ``k`` (label id ``k``, ``k = 1..7``):

    - ``fw``: mean over images whose ground truth contains ``k`` of
      ``weighted_fmeasure(P[..., k], labels == k)`` (eq. 3.3);
    - ``rw``: mean over images of
      ``rank_weighted_fmeasure(P[..., k], ranks[..., k - 1])`` (eq. 3.4).
      The default ``rw_images='all'`` is our reading of the authors' code:
      Table 3.3 has ``R^w`` far below ``w_1 F^w`` for rare affordances
      (cut: 0.043 against 0.5 x 0.373), which only an average over all test
      images, most of which lack the affordance, explains;
    - ``tau``: Kendall tau-b between ``P[..., 1:]`` and the ranks, averaged
      over the labelled pixels whose ground-truth label is ``k`` (pixels of
      all images pooled); ``tau_all_pixels`` pools every labelled pixel;
    - ``accuracy``: the recall of class ``k`` from the pooled confusion
      matrix (chapter 2); ``class_accuracy`` is their mean over the
      affordances present (background excluded) and
      ``class_accuracy_with_background`` includes class 0.

    The ``mean`` entry averages each metric over the affordances that have
    a value. F^w values that are NaN (no ground truth) are skipped.

    References
    ----------
    .. [1] Thesis, sections 2.7 and 3.6.3 (eq. 3.3, 3.4), Tables 2.2 and 3.3.
    """

    def __init__(self, protocol="authors", beta: float = 1.0, rw_images: str = "all"):
        self.protocol = get_protocol(protocol)
        beta = float(beta)
        if not (math.isfinite(beta) and beta > 0):
            raise ConfigError(f"beta must be a positive number, got {beta!r}")
        if rw_images not in ("all", "present"):
            raise ConfigError(f"rw_images must be 'all' or 'present', got {rw_images!r}")
        self.beta = beta
        self.rw_images = rw_images
        self.confusion_ = np.zeros((N_CLASSES, N_CLASSES), dtype=np.int64)
        self.n_frames_ = 0
        self._rows: list[dict] = []
        self._tau_sum = np.zeros(N_CLASSES, dtype=np.float64)  # by GT label id
        self._tau_n = np.zeros(N_CLASSES, dtype=np.int64)

    # ---------------------------------------------------------------- adding
    def add(self, pred_labels, prob_maps, gt_labels, gt_ranks=None, tool=None, category=None) -> dict:
        """Score one frame and add it to the totals.

        Parameters
        ----------
        pred_labels : ndarray of int, shape (H, W)
            Predicted label ids (after the CRF, or the arg-max of the SVM).
        prob_maps : ndarray of float, shape (H, W, 8), or None
            Predicted probability per label id; without them only the class
            accuracy is scored.
        gt_labels : ndarray of int, shape (H, W)
            Ground-truth label ids.
        gt_ranks : ndarray of int, shape (H, W, 7), or None
            Ground-truth ranks; without them R^w and tau are not scored.
        tool, category : str, optional
            Recorded with the frame's row (for per-tool breakdowns).

        Returns
        -------
        dict
            The frame's row: ``fw`` and ``rw`` (7 values each, NaN where not
            scored), its own class ``accuracy``, ``tau`` (mean over its
            labelled pixels), ``shape`` after the protocol.
        """
        prob_maps, gt_labels, gt_ranks, pred_labels = _check_frame_arrays(prob_maps, gt_labels, gt_ranks,
                                                                          pred_labels)
        w = _window(self.protocol, gt_labels)
        probs = w.probs(prob_maps)
        gt = w.labels(gt_labels)
        ranks = w.labels(gt_ranks)
        pred = w.labels(pred_labels)

        cm = confusion_matrix(pred, gt, N_CLASSES)
        fw = np.full(N_AFFORDANCES, np.nan)
        rw = np.full(N_AFFORDANCES, np.nan)
        tau_frame = float("nan")
        present = np.array([(gt == k).any() for k in range(1, N_CLASSES)])
        if probs is not None:
            for i, k in enumerate(range(1, N_CLASSES)):
                if present[i]:
                    fw[i] = weighted_fmeasure(probs[..., k], gt == k, beta=self.beta)
                if ranks is not None and (present[i] or self.rw_images == "all"):
                    rw[i] = rank_weighted_fmeasure(probs[..., k], ranks[..., i], beta=self.beta)
            if ranks is not None:
                taus, mask = pixel_kendall_tau(probs[..., 1:], ranks)
                ok = np.isfinite(taus)
                lab = gt[mask]
                self._tau_sum += np.bincount(lab[ok], weights=taus[ok], minlength=N_CLASSES)
                self._tau_n += np.bincount(lab[ok], minlength=N_CLASSES)
                tau_frame = float(taus[ok].mean()) if ok.any() else float("nan")

        self.confusion_ += cm
        self.n_frames_ += 1
        row = {
            "tool": tool,
            "category": category,
            "shape": tuple(int(s) for s in gt.shape),
            "fw": fw,
            "rw": rw,
            "tau": tau_frame,
            "accuracy": class_accuracy_from_confusion(cm),
            "present": present,
        }
        self._rows.append(row)
        return row

    def add_frame(self, frame, pred_labels, prob_maps=None) -> dict:
        """:meth:`add` for a :class:`shmp.data.Frame` with ground truth."""
        if frame.labels is None:
            where = "" if frame.id is None else f" of {frame.id.tool} (frame {frame.id.frame})"
            raise ConfigError(f"the frame{where} has no ground-truth labels to evaluate against")
        tool = None if frame.id is None else frame.id.tool
        category = None if frame.id is None else frame.id.category
        return self.add(pred_labels, prob_maps, frame.labels, frame.ranks, tool=tool, category=category)

    def merge(self, other: "Evaluation") -> "Evaluation":
        """Add the frames of another evaluation (same protocol and beta) to this one."""
        if not isinstance(other, Evaluation):
            raise ConfigError(f"can only merge an Evaluation, got {type(other).__name__}")
        if other.protocol != self.protocol or other.beta != self.beta or other.rw_images != self.rw_images:
            raise ConfigError("cannot merge evaluations with different protocol, beta or rw_images")
        self.confusion_ += other.confusion_
        self.n_frames_ += other.n_frames_
        self._rows.extend(other._rows)
        self._tau_sum += other._tau_sum
        self._tau_n += other._tau_n
        return self

    # --------------------------------------------------------------- results
    def per_affordance(self) -> dict[str, dict[str, float]]:
        """``{affordance: {'fw', 'rw', 'tau', 'accuracy', 'n_images', 'n_pixels'}}``."""
        fw = np.array([r["fw"] for r in self._rows]).reshape(-1, N_AFFORDANCES)
        rw = np.array([r["rw"] for r in self._rows]).reshape(-1, N_AFFORDANCES)
        support = self.confusion_.sum(axis=1)
        diag = np.diag(self.confusion_)
        out = {}
        for i, name in enumerate(AFFORDANCES):
            k = i + 1
            out[name] = {
                "fw": _nanmean(fw[:, i]),
                "rw": _nanmean(rw[:, i]),
                "tau": float(self._tau_sum[k] / self._tau_n[k]) if self._tau_n[k] else float("nan"),
                "accuracy": float(diag[k] / support[k]) if support[k] else float("nan"),
                "n_images": int(np.isfinite(fw[:, i]).sum()),
                "n_pixels": int(support[k]),
            }
        return out

    def summary(self) -> dict[str, float]:
        """The ``mean`` over affordances of each metric, plus the pooled scores."""
        per = self.per_affordance()
        mean = {m: _nanmean([per[a][m] for a in AFFORDANCES]) for m in _METRICS}
        n_tau = int(self._tau_n.sum())
        mean.update({
            "class_accuracy": class_accuracy_from_confusion(self.confusion_),
            "class_accuracy_with_background": class_accuracy_from_confusion(self.confusion_,
                                                                            include_background=True),
            "tau_all_pixels": float(self._tau_sum.sum() / n_tau) if n_tau else float("nan"),
        })
        return mean

    def rows(self) -> list[dict]:
        """One flat dict per frame (for CSV): tool, category, fw_<aff>, rw_<aff>, tau, accuracy."""
        out = []
        for r in self._rows:
            d = {"tool": r["tool"], "category": r["category"], "height": r["shape"][0], "width": r["shape"][1]}
            for i, name in enumerate(AFFORDANCES):
                d[f"fw_{name}"] = float(r["fw"][i])
            for i, name in enumerate(AFFORDANCES):
                d[f"rw_{name}"] = float(r["rw"][i])
            d["tau"] = r["tau"]
            d["accuracy"] = r["accuracy"]
            out.append(d)
        return out

    def to_dict(self) -> dict:
        """JSON-ready results (NaN written as ``null``): the content of ``metrics.json``.

        Keys: ``protocol``, ``beta``, ``rw_images``, ``n_frames``,
        ``affordances`` (per affordance: ``fw``, ``rw``, ``tau``,
        ``accuracy``, ``n_images``, ``n_pixels``), ``mean`` (same metrics
        averaged over affordances, plus ``class_accuracy``,
        ``class_accuracy_with_background`` and ``tau_all_pixels``),
        ``labels`` (names by id) and ``confusion`` (pooled pixel counts, rows
        ground truth).
        """
        return _nan_to_none({
            "protocol": self.protocol.name,
            "beta": self.beta,
            "rw_images": self.rw_images,
            "n_frames": self.n_frames_,
            "affordances": self.per_affordance(),
            "mean": self.summary(),
            "labels": list(LABEL_NAMES),
            "confusion": self.confusion_.tolist(),
        })

    def __repr__(self) -> str:
        return (f"Evaluation(protocol={self.protocol.name!r}, beta={self.beta}, "
                f"rw_images={self.rw_images!r}, n_frames={self.n_frames_})")
