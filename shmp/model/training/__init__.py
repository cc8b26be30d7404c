"""The training steps of :meth:`shmp.model.SHMP.fit_features`, as plain functions.

- :mod:`~shmp.model.training.encoder`: the HMP dictionaries (:func:`fit_encoder`)
  and the encoder columns the SVM takes (:func:`encoder_columns`);
- :mod:`~shmp.model.training.frames`: each superpixel's target and weight,
  the background kept, the training matrix (:func:`scan_frames`,
  :func:`drop_background`, :func:`training_matrix`);
- :mod:`~shmp.model.training.budget`: the rows that fit a memory budget;
- :mod:`~shmp.model.training.folds`: tool-grouped folds, the calibration on
  their held-out decision values and the CRF weight;
- :mod:`~shmp.model.training.fit`: :func:`fit_classifier_and_crf`, those
  steps in order.
"""

from shmp.model.training.budget import BYTES_PER_VALUE, budget_rows, subsample_to_budget
from shmp.model.training.encoder import FEATURE_LAYERS, encoder_columns, fit_encoder
from shmp.model.training.fit import FitSettings, fit_classifier_and_crf
from shmp.model.training.folds import calibrate_on_folds, choose_crf_weight, fit_final_and_folds, grouped_folds
from shmp.model.training.frames import (
    CRFFrame,
    FrameScan,
    TrainingSet,
    check_frame_weight,
    drop_background,
    scan_frames,
    training_matrix,
    training_set,
)

__all__ = [
    "BYTES_PER_VALUE",
    "CRFFrame",
    "FEATURE_LAYERS",
    "FitSettings",
    "FrameScan",
    "TrainingSet",
    "budget_rows",
    "calibrate_on_folds",
    "check_frame_weight",
    "choose_crf_weight",
    "drop_background",
    "encoder_columns",
    "fit_classifier_and_crf",
    "fit_encoder",
    "fit_final_and_folds",
    "grouped_folds",
    "scan_frames",
    "subsample_to_budget",
    "training_matrix",
    "training_set",
]
