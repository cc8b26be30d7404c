"""Evaluation measures of the thesis: class accuracy, F^w, R^w and Kendall tau.

Chapter 2 (section 2.7) reports the *average class accuracy* of the label
maps (:mod:`~shmp.evaluation.metrics.accuracy`); chapter 3 (section 3.6.3)
scores the per-affordance probability maps with the weighted F-measure
``F^w_beta`` of Margolin et al. (eq. 3.3) and its rank-weighted version
``R^w_beta`` (eq. 3.4) (:mod:`~shmp.evaluation.metrics.fmeasure`), and the
per-pixel Kendall rank correlation ``tau_k`` between predicted affordance
scores and the human rankings (:mod:`~shmp.evaluation.metrics.ranking`).

All functions take arrays for one image and return plain floats (or small
arrays); :class:`shmp.evaluation.Evaluation` accumulates them over a test set
under one of the evaluation protocols (:mod:`shmp.evaluation`).
"""

from shmp.evaluation.metrics.accuracy import (
    class_accuracy,
    class_accuracy_from_confusion,
    confusion_matrix,
    per_class_accuracy,
)
from shmp.evaluation.metrics.fmeasure import (
    EPS,
    MAX_RANK,
    rank_weighted_fmeasure,
    rank_weights,
    weighted_fmeasure,
    weighted_fmeasure_maps,
)
from shmp.evaluation.metrics.ranking import TAU_ITEMS, kendall_tau, pixel_kendall_tau

__all__ = [
    "weighted_fmeasure",
    "weighted_fmeasure_maps",
    "rank_weighted_fmeasure",
    "rank_weights",
    "kendall_tau",
    "pixel_kendall_tau",
    "TAU_ITEMS",
    "confusion_matrix",
    "per_class_accuracy",
    "class_accuracy",
    "class_accuracy_from_confusion",
    "EPS",
    "MAX_RANK",
]
