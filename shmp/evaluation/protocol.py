"""Evaluation protocols: which pixels of a frame are scored, at which size.

Two protocols decide which pixels of a frame are scored:

``authors``
    The authors' published evaluation code: crop rows 40:469 and columns
    20:589 (1-based, inclusive; ``[39:469, 19:589]`` 0-based) of a 640x480
    frame, resize by 0.5 as MATLAB's ``imresize`` does (nearest neighbour for
    label and rank maps, bilinear with antialiasing for probability maps,
    :func:`shmp.evaluation.resize.imresize`), crop to the bounding box of all
    labelled pixels (:func:`label_box`), and score each affordance's F^w only
    on images whose ground truth contains it. Frames that are not 640x480
    (the square crops of the real samples, say) skip the fixed crop but are
    still resized and cropped to their labels.
``full``
    The whole frame at full resolution; an affordance's F^w is still only
    scored on images whose ground truth contains it.

:func:`prepare` applies a protocol to one frame's arrays; the accumulator
:class:`shmp.evaluation.accumulator.Evaluation` applies it to every frame it
scores (through this module's ``_window`` and ``_check_frame_arrays``, which
stay inside the package).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import BACKGROUND, N_AFFORDANCES, N_CLASSES
from shmp.evaluation.resize import imresize

__all__ = ["Protocol", "AUTHORS", "FULL", "PROTOCOLS", "get_protocol", "label_box", "prepare"]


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
    undefined (:func:`shmp.evaluation.metrics.weighted_fmeasure` returns NaN).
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
# Applying a protocol to a frame
# --------------------------------------------------------------------------

def label_box(*label_maps, margin: float = 0.0, min_margin: int = 0):
    """Row and column slices around the labelled pixels of the maps, grown by a margin.

    With no margin, the bounding box of the ``authors`` protocol's last crop;
    :func:`shmp.experiments.plots.plot_overlay` adds one around the tool.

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
        """A label or rank map (or None) through the window, by nearest neighbour."""
        return self._apply(a, "nearest")

    def probs(self, a):
        """Probability maps (or None) through the window, bilinearly."""
        return self._apply(a, "bilinear")

    def _apply(self, a, method: str):
        if a is None:
            return None
        if self.crop is not None:
            a = a[self.crop]
        a = imresize(a, self.scale, method)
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


