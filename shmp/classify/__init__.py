"""Superpixel classification (thesis section 2.4): linear SVM -> probabilities -> CRF unaries.

- :mod:`shmp.classify.svm`: :class:`SuperpixelClassifier`, the linear SVM with
  a softmax temperature, and the per-superpixel targets;
- :mod:`shmp.classify.domains`: training on synthetic and real frames at once
  by feature augmentation.
"""

from shmp.classify.svm import (
    P_MIN,
    SuperpixelClassifier,
    fit_temperature,
    segment_label_counts,
    segment_targets,
    softmax,
    unaries_from_proba,
)

__all__ = ["SuperpixelClassifier", "segment_targets", "segment_label_counts", "unaries_from_proba", "softmax",
           "fit_temperature", "P_MIN"]
