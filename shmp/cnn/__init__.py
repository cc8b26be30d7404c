"""The affordance CNN of thesis section 3.5 (Table 3.1) on the geometric maps of section 3.3.

The third method of chapter 3, beside S-HMP and the SRF, and the best one
of Table 3.3: three convolutions with ReLU (the first two followed by
overlapping max pooling, the third dilated), a 1x1 classifier and a sigmoid
per affordance, on the concatenated Depth, SNorm, PCurv and SI+CV maps,
each channel standardised by its mean and standard deviation over the
training pixels. PyTorch is the optional extra ``shmp[cnn]``; without it
every entry point raises :class:`MissingDependencyError` saying what to
install.

* :mod:`~shmp.cnn.network`: :class:`AffordanceCNN` and :class:`CNNConfig`.
* :mod:`~shmp.cnn.inputs`: the input stack of a frame at the working
  resolution (a 640 x 480 frame becomes 280 x 210, the input size of
  Table 3.1) and its standardisation.
* :mod:`~shmp.cnn.train`: the endless seeded crop stream (synthetic frames
  rendered on the fly, real frames and their augmented copies), the loss,
  the schedule, checkpoints and resuming.
* :mod:`~shmp.cnn.detector`: :class:`CNNDetector`, the scikit-learn style
  estimator (``fit``, ``predict_proba`` -> HxWx8, ``predict``,
  ``predict_frame``, ``save`` / ``load``).
* :mod:`~shmp.cnn.file`: the CNN layout of the no-pickle model file.
* :mod:`~shmp.cnn.material`: :class:`CNNMaterialDetector`, the two-stream
  network of thesis chapter 4 (Fig. 4.1b: a geometry stream and a material
  stream on RGB, ``y_A = y_A0 + F(y_A0) + F(y_M)``), model ``"CNN-material"``.
"""

from shmp.cnn._torch import DEVICES, require_torch
from shmp.cnn.detector import CNNDetector, heldout_fmeasure
from shmp.cnn.file import cnn_from_content
from shmp.cnn.inputs import FEATURE_SETS, INPUT_KINDS, WORKING_FOCAL, input_stack, resolve_kinds, working_frame
from shmp.cnn.material import CNNMaterialDetector
from shmp.cnn.network import (
    TABLE_31_INPUT,
    AffordanceCNN,
    CNNConfig,
    MaterialCNNConfig,
    TwoStreamCNN,
    layer_shapes,
    two_stream_shapes,
)
from shmp.cnn.train import TARGETS, CropStream
from shmp.core.errors import MissingDependencyError
from shmp.model import register_method

__all__ = [
    "AffordanceCNN",
    "CNNConfig",
    "CNNDetector",
    "CNNMaterialDetector",
    "MaterialCNNConfig",
    "TwoStreamCNN",
    "two_stream_shapes",
    "CropStream",
    "DEVICES",
    "FEATURE_SETS",
    "INPUT_KINDS",
    "MissingDependencyError",
    "TABLE_31_INPUT",
    "TARGETS",
    "WORKING_FOCAL",
    "heldout_fmeasure",
    "input_stack",
    "layer_shapes",
    "require_torch",
    "resolve_kinds",
    "working_frame",
]

register_method("CNN", lambda arrays, meta, path: cnn_from_content(CNNDetector, arrays, meta, path))
register_method("CNN-material", lambda arrays, meta, path: cnn_from_content(CNNMaterialDetector, arrays, meta, path))
