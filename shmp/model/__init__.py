"""The S-HMP model: geometry, superpixels, HMP, SVM and CRF in one estimator.

Thesis chapter 2 (Fig. 2.1): "An RGB-D image is segmented into superpixels,
where each segment serves as a candidate part surface. For each superpixel,
hierarchical sparse codes are extracted from geometric features such as
depth, surface normal, and curvature information. Superpixels' codes are
pooled and then classified using a linear SVM, and the final labeling is
refined using a CRF."

* :mod:`~shmp.model.estimator`: :class:`SHMP`, the scikit-learn style
  estimator (parameters, ``fit``, ``predict``, ``predict_proba``,
  ``predict_parts``, ``save`` / ``load``).
* :mod:`~shmp.model.frame_features`: per-frame extraction
  (:func:`extract_frame_features`) into a cacheable :class:`FrameFeatures`.
* :mod:`~shmp.model.training`: the training steps as plain functions
  (superpixel targets, background subsampling, grouped folds, calibration,
  CRF-weight selection, dictionary learning).
* :mod:`~shmp.classify.domains`: training on synthetic and real frames with
  shared weights plus a deviation per domain (feature augmentation).
* :mod:`~shmp.model.file`: the SHMP layout of the no-pickle model file.
* :mod:`~shmp.model.registry`: :func:`load_estimator` reads a model file of
  any method whose package registered a reader (:func:`register_method`);
  :func:`default_model_path`, the shipped model used without ``--model``.
"""

from shmp.core.features import resolve_features
from shmp.model.estimator import SHMP
from shmp.model.file import shmp_from_content
from shmp.model.frame_features import FrameFeatures, extract_frame_features
from shmp.model.prediction import Prediction, with_roi
from shmp.model.registry import default_model_path, load_estimator, register_method, registered_methods

__all__ = [
    "SHMP",
    "Prediction",
    "FrameFeatures",
    "extract_frame_features",
    "default_model_path",
    "load_estimator",
    "register_method",
    "registered_methods",
    "resolve_features",
]

register_method("SHMP", lambda arrays, meta, path: shmp_from_content(SHMP, arrays, meta, path))
