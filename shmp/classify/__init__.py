"""Superpixel classification (thesis section 2.4): linear SVM -> probabilities -> CRF unaries.

- :mod:`shmp.classify.svm`: :class:`SuperpixelClassifier`, the linear SVM;
- :mod:`shmp.classify.targets`: each superpixel's training label;
- :mod:`shmp.classify.temperature`: decision values -> probabilities -> unaries;
- :mod:`shmp.classify.columns`: the model's feature columns, frame by frame;
- :mod:`shmp.classify.domains`: training on synthetic and real frames at once
  by feature augmentation.
"""

from shmp.classify.svm import SuperpixelClassifier
from shmp.classify.targets import segment_label_counts, segment_targets
from shmp.classify.temperature import P_MIN, fit_temperature, softmax, unaries_from_proba

__all__ = ["SuperpixelClassifier", "segment_targets", "segment_label_counts", "unaries_from_proba", "softmax",
           "fit_temperature", "P_MIN"]
