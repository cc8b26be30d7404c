"""What ``shmp predict`` writes for each frame, for people and for robots.

* :mod:`~shmp.outputs.files`: the label PNG, the overlay PNG
  (:func:`overlay_labels`), the class probabilities (``.npz``) and the
  labelled point cloud (PLY), each written atomically.
* :mod:`~shmp.outputs.parts`: the JSON file (:func:`write_parts_json`) of
  the parts a robot can act on (:func:`shmp.geometry.extract_parts`).
* :mod:`~shmp.outputs.batch`: what makes an output folder safe for a
  batch left running: the ``--out`` checks, the folder lock, the removal
  of killed runs' temporary files, the per-frame records that reruns
  verify, and the reports (``summary.json``, ``errors.json``,
  ``failures.txt``).
"""

import shmp.cnn  # noqa: F401  (registers the CNN's reader with load_estimator)
import shmp.srf  # noqa: F401  (registers the SRF's reader with load_estimator)
from shmp.model import load_estimator
from shmp.outputs import batch, files, parts
from shmp.outputs.files import (
                                LABEL_COLORS,
                                OUTPUT_SUFFIXES,
                                colorize_labels,
                                overlay_labels,
                                write_label_png,
                                write_overlay_png,
                                write_ply,
                                write_proba_npz,
)
from shmp.outputs.parts import write_parts_json
from shmp.outputs.predict import Batch, predict_batch, predict_one

__all__ = [*files.__all__, *parts.__all__, "load_estimator", "predict_batch", "predict_one", "Batch"]
