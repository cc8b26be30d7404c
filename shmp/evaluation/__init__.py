"""Evaluation: score predicted label and probability maps against the ground truth.

The last stage of the pipeline. A protocol decides which pixels of a frame
are scored and at which size; the accumulator scores every frame of a test
set with the measures of :mod:`shmp.evaluation.metrics` (class accuracy, F^w, R^w,
Kendall tau; thesis sections 2.7 and 3.6.3) and pools them into the content
of ``metrics.json``.

- :mod:`shmp.evaluation.protocol`: the ``authors`` and ``full`` protocols
  (:class:`Protocol`, :data:`PROTOCOLS`, :func:`get_protocol`), applied to one
  frame by :func:`prepare`; :func:`label_box`, the bounding box of the
  labelled pixels;
- :mod:`shmp.evaluation.resize`: :func:`imresize`, MATLAB's ``imresize`` as
  the authors' evaluation code calls it;
- :mod:`shmp.evaluation.accumulator`: :class:`Evaluation`, the per-test-set
  accumulator;
- :mod:`shmp.evaluation.bootstrap`: :func:`bootstrap_intervals`, intervals
  over frames (tools) of its per-affordance means.
"""

from shmp.evaluation.accumulator import Evaluation
from shmp.evaluation.bootstrap import bootstrap_intervals
from shmp.evaluation.protocol import AUTHORS, FULL, PROTOCOLS, Protocol, get_protocol, label_box, prepare
from shmp.evaluation.resize import imresize

__all__ = ["Protocol", "AUTHORS", "FULL", "PROTOCOLS", "get_protocol", "prepare", "label_box", "imresize",
           "Evaluation", "bootstrap_intervals"]
