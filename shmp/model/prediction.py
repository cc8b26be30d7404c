"""What a detector returns for one frame (:class:`Prediction`), and a detector with a region of interest set."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from shmp.core.errors import ConfigError
from shmp.geometry.parts import extract_parts

__all__ = ["Prediction", "with_roi"]


@dataclass(eq=False)
class Prediction:
    """Everything a detector's ``predict_frame`` computes for one frame (S-HMP, the SRF, the CNN)."""

    labels: np.ndarray          # uint8 (H, W), after the CRF when enabled
    proba: np.ndarray           # float32 (H, W, 8), the SVM's calibrated probabilities
    segments: np.ndarray        # int32 (H, W)
    segment_labels: np.ndarray  # int64 (n,)
    segment_proba: np.ndarray   # float64 (n, 8)
    points: np.ndarray          # float32 (H, W, 3), metres, NaN missing
    normals: np.ndarray         # float32 (H, W, 3)
    per_segment: bool = False   # proba is segment_proba[segments] (through float32), as S-HMP's is
    region: str = "whole-frame"  # what was labelled: "whole-frame" or "support-plane" (the rest background)
    materials: np.ndarray | None = None  # uint8 (H, W) material ids (a network with a material stream), else None

    def proba_as(self, dtype) -> np.ndarray:
        """``proba`` in ``dtype``: the same array as ``proba.astype(dtype)``.

        An S-HMP map is its superpixels' rows (``per_segment``), so the rows
        are cast, then indexed: casting 640x480x8 values to float16 pixel by
        pixel costs about 0.13 s (its tiny probabilities are float16
        subnormals), the rows a hundredth of that.
        """
        dtype = np.dtype(dtype)
        if not self.per_segment:
            return self.proba.astype(dtype, copy=False)
        return np.asarray(self.segment_proba).astype(np.float32).astype(dtype)[self.segments]

    def parts(self, intrinsics, min_pixels: int = 20) -> list:
        """The parts a robot can act on (:func:`shmp.geometry.extract_parts`) in these labels and points."""
        return extract_parts(self.labels, self.points, self.normals, self.proba, intrinsics, min_pixels=min_pixels)


def with_roi(model, roi: str):
    """``model`` with a region of interest set: itself for ``"model"`` (or None), else a shallow copy with
    ``roi`` set (``"none"``: the whole frame; ``"auto"``, ``"support-plane"``: the modes of
    :func:`shmp.geometry.region_of_interest`); ``--roi`` of ``shmp predict|evaluate``.

    ``"auto"`` leaves a model without a region of interest (the SRF) as it
    is: it labels the whole frame.

    Raises
    ------
    ConfigError
        ``"support-plane"`` or ``"none"`` for a model without a region of interest (the SRF; S-HMP and the CNN
        have one).
    """

    if roi in (None, "model") or (roi == "auto" and "roi" not in model.get_params()):
        return model
    if "roi" not in model.get_params():
        raise ConfigError(f"--roi {roi} applies to S-HMP and CNN models, not to a {type(model).__name__}")
    return copy.copy(model).set_params(roi=None if roi == "none" else roi)
