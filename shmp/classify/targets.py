"""The training label of each superpixel: its majority label, and its label counts (thesis section 2.5).
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import N_CLASSES

__all__ = ["segment_targets", "segment_label_counts"]


def segment_targets(labels, segments, n_segments: int | None = None):
    """Training label of each superpixel: the majority ground-truth label.

    Parameters
    ----------
    labels : ndarray of uint8, shape (H, W)
        Pixel labels 0..7 (0 = background, which in the UMD labels also covers
        unlabelled connecting pieces of a tool).
    segments : ndarray of int, shape (H, W)
        Superpixel ids 0..n-1.
    n_segments : int, optional
        Number of segments (default ``segments.max() + 1``).

    Returns
    -------
    y : ndarray of int64, shape (n,)
        Majority label; ties go to the smaller id.
    purity : ndarray of float64, shape (n,)
        Fraction of the segment's pixels that carry label ``y`` (0 for an
        empty segment id).
    n_pixels : ndarray of int64, shape (n,)

    Notes
    -----
    Mixed segments (straddling a part boundary) keep their majority label;
    the caller weights each training sample by its purity (see
    :func:`shmp.model.training.training_set`) so a segment that is half handle
    and half blade counts half. Unlabelled pixels are background (label 0)
    in the UMD ground truth, so a mostly unlabelled segment is background.
    """
    counts = segment_label_counts(labels, segments, n_segments)
    n = len(counts)
    n_pixels = counts.sum(axis=1)
    y = counts.argmax(axis=1)
    purity = np.where(n_pixels > 0, counts[np.arange(n), y] / np.maximum(n_pixels, 1), 0.0)
    return y.astype(np.int64), purity, n_pixels.astype(np.int64)


def segment_label_counts(labels, segments, n_segments: int | None = None) -> np.ndarray:
    """Pixels of each ground-truth label in each superpixel: ``C[s, l]``, shape (n, 8), int64.

    The pixel confusion matrix of a superpixel labelling ``c`` is
    ``M[l, c[s]] += C[s, l]``, so these counts stand for a frame's labels and
    segments wherever only superpixel labels are scored (the CRF weight
    search of :func:`shmp.crf.select_crf_weight` with ``label_counts``).

    Parameters
    ----------
    labels, segments, n_segments
        As :func:`segment_targets` (whose checks they pass).
    """
    labels = np.asarray(labels)
    segments = np.asarray(segments)
    if labels.shape != segments.shape or labels.ndim != 2:
        raise ConfigError(f"labels {labels.shape} and segments {segments.shape} must be the same HxW")
    if segments.size and segments.min() < 0:
        raise ConfigError("segment ids must be >= 0")
    n = int(segments.max()) + 1 if n_segments is None else int(n_segments)
    if labels.size and labels.max() >= N_CLASSES:
        raise ConfigError(f"labels must lie in 0..{N_CLASSES - 1}")
    return np.bincount(segments.ravel().astype(np.int64) * N_CLASSES + labels.ravel().astype(np.int64),
                       minlength=n * N_CLASSES).reshape(n, N_CLASSES)
