"""What ``shmp predict`` writes for each frame, for people and for robots.

* :mod:`~shmp.outputs.files`: the label PNG, the overlay PNG
  (:func:`overlay_labels`), the class probabilities (``.npz``) and the
  labelled point cloud (PLY), each written atomically.
* :mod:`~shmp.outputs.parts`: the parts a robot can act on
  (:func:`extract_parts`: connected regions of one affordance with their 3D
  centroid, axes, extent, normal, area and confidence; section 2.1 of the
  thesis) and their JSON file (:func:`write_parts_json`).
* :mod:`~shmp.outputs.batch`: what makes an output folder safe for a
  batch left running: the ``--out`` checks, the folder lock, the removal
  of killed runs' temporary files, the per-frame records that reruns
  verify, and the reports (``summary.json``, ``errors.json``,
  ``failures.txt``).
"""

from shmp.outputs import batch, files, parts
from shmp.outputs.files import (LABEL_COLORS, OUTPUT_SUFFIXES, colorize_labels, overlay_labels, write_label_png,
                                write_overlay_png, write_ply, write_proba_npz)
from shmp.outputs.parts import Part, extract_parts, write_parts_json

__all__ = [*files.__all__, *parts.__all__]
