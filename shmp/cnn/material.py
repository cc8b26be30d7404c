"""The two-stream affordance CNN with material cues (thesis chapter 4, section 4.3, Fig. 4.1b) as an estimator.

:class:`CNNMaterialDetector` is :class:`~shmp.cnn.CNNDetector` with the
network of :class:`~shmp.cnn.network.TwoStreamCNN`: the same parameters,
training loop (:func:`shmp.cnn.train.fit_network`), crop stream, model file
layout and inference, plus the material stream's width, loss weight and
fusion. What it adds:

* the input stack carries RGB after the geometric maps
  (:func:`shmp.cnn.inputs.input_stack` with ``rgb=True``), standardised
  with them;
* each crop carries its material ids (the frame's ``materials``,
  :data:`shmp.core.labels.MATERIAL_NAMES`); the loss is the affordance
  BCE on the final ``y_A`` plus ``material_weight`` times the material
  stream's softmax cross-entropy (:func:`shmp.cnn.train.material_loss`).
  Material 0 (``none``: the board, the table, the wall) is a class of its
  own, not ignored: the material map then says where no object is, and
  ``shmp predict``'s material map needs a value for the background. Pixels
  of frames without material labels (real UMD frames, ``materials`` None)
  and the crops' padding are ignored by the material loss only: such
  frames train the affordance output alone;
* the synthetic frames rendered during training are those of the extended
  dataset (``extended=True`` by default: materials, non-tool objects alone
  and beside the tools, the material-aware sensor);
* :meth:`predict_materials` and :meth:`predict_material_proba`, and
  ``Prediction.materials`` from :meth:`predict_frame`.

The affordance output keeps the independent sigmoids of Table 3.1, not the
softmax the thesis puts after ``y_A`` in section 4.3, so that the two
networks of Table 4.1 differ by the material stream only and their
probability maps (and F^w) mean the same.
"""

from __future__ import annotations

import numpy as np
from sklearn.utils.validation import check_is_fitted

from shmp.cnn._torch import require_torch
from shmp.cnn.detector import CNNDetector, _network_bytes
from shmp.cnn.inputs import input_channels
from shmp.cnn.network import MaterialCNNConfig, TwoStreamCNN
from shmp.cnn.train import material_loss
from shmp.core.labels import N_AFFORDANCES, N_MATERIAL_CLASSES
from shmp.core.params import is_int, is_number
from shmp.io.frame import Frame

__all__ = ["CNNMaterialDetector"]


class CNNMaterialDetector(CNNDetector):
    """The two-stream affordance and material CNN of thesis section 4.3 (Fig. 4.1b).

    Parameters
    ----------
    features : str or sequence of str, default "depth+snorm"
        The geometry stream's input kinds (:class:`~shmp.cnn.CNNDetector`);
        Depth + SNorm is the input of both networks of Table 4.1.
    material_widths : tuple of 3 int or None, default None
        ``conv_1``..``conv_3`` of the material stream (None: ``widths``, the
        same structure as the geometry stream).
    material_weight : float, default 1.0
        Weight of the material cross-entropy beside the affordance loss.
    fuse_kernel : int, default 1
        Side of the fusion convolutions ``F`` (:class:`~shmp.cnn.network.TwoStreamCNN`).
    material_gradient : bool, default True
        End-to-end training (the affordance loss also trains the material
        stream through ``F(y_M)``); False stops that gradient (section 4.3's
        alternative), the material stream then learns from its own loss only.
    extended : bool, default True
        Render the extended dataset's synthetic frames during training.
    **others
        Every other parameter of :class:`~shmp.cnn.CNNDetector`, with the
        same meaning and default.

    Attributes
    ----------
    config_ : MaterialCNNConfig
    network_ : TwoStreamCNN
    input_mean_, input_std_ : ndarray of float32, shape (C + 3,)
        The standardisation of the geometric channels, then of R, G, B.
    (and those of :class:`~shmp.cnn.CNNDetector`)

    References
    ----------
    Thesis section 4.3, Fig. 4.1b (the network), section 4.4.1 (materials,
    non-tool objects), Table 4.1 (``make table41``).
    """

    MODEL_NAME = "CNN-material"
    METHOD = "cnn-material"
    USES_RGB = True

    def __init__(self, features="depth+snorm", widths=(64, 128, 256), n_steps: int = 3000, batch_size: int = 8,
                 crop_size: int = 96, learning_rate: float = 1e-3, weight_decay: float = 0.0,
                 synthetic_fraction: float = 0.5, synthetic_tools=None, randomize: str = "default",
                 augment_fraction: float = 0.5, augmentation=None, positive_fraction: float = 0.8,
                 targets: str = "label", stat_frames: int = 16, checkpoint=None, checkpoint_every: int = 500,
                 eval_every: int = 250, device: str = "auto", progress: bool = False, random_state: int = 0,
                 roi=None, memory=None, warm_start: bool = False, extended: bool = True, synthetic_objects=None,
                 object_fraction: float = 0.2, material_widths=None, material_weight: float = 1.0,
                 fuse_kernel: int = 1, material_gradient: bool = True, part_ranges=None,
                 capture_fraction: float = 0.0):
        super().__init__(features=features, widths=widths, n_steps=n_steps, batch_size=batch_size,
                         crop_size=crop_size, learning_rate=learning_rate, weight_decay=weight_decay,
                         synthetic_fraction=synthetic_fraction, synthetic_tools=synthetic_tools,
                         randomize=randomize, augment_fraction=augment_fraction, augmentation=augmentation,
                         positive_fraction=positive_fraction, targets=targets, stat_frames=stat_frames,
                         checkpoint=checkpoint, checkpoint_every=checkpoint_every, eval_every=eval_every,
                         device=device, progress=progress, random_state=random_state, roi=roi, memory=memory,
                         warm_start=warm_start, extended=extended, synthetic_objects=synthetic_objects,
                         object_fraction=object_fraction, part_ranges=part_ranges,
                         capture_fraction=capture_fraction)
        self.material_widths = material_widths
        self.material_weight = material_weight
        self.fuse_kernel = fuse_kernel
        self.material_gradient = material_gradient

    # ------------------------------------------------------------- the hooks
    def _extra_checks(self) -> list:
        mw = self.material_widths
        return [
            ("material_widths", mw is None or (isinstance(mw, (tuple, list)) and len(mw) == 3
                                               and all(is_int(w, 1) for w in mw)), "None or 3 ints >= 1"),
            ("material_weight", is_number(self.material_weight) and self.material_weight >= 0, "a number >= 0"),
            ("fuse_kernel", is_int(self.fuse_kernel, 1) and self.fuse_kernel % 2 == 1, "an odd int >= 1"),
            ("material_gradient", isinstance(self.material_gradient, (bool, np.bool_)), "True or False"),
        ]

    def _config(self, kinds) -> MaterialCNNConfig:
        mw = self.widths if self.material_widths is None else self.material_widths
        return MaterialCNNConfig(geometry_channels=input_channels(kinds), widths=tuple(self.widths),
                                 material_widths=tuple(mw), n_outputs=N_AFFORDANCES, n_materials=N_MATERIAL_CLASSES,
                                 fuse_kernel=int(self.fuse_kernel), material_gradient=bool(self.material_gradient))

    def _new_network(self, config) -> TwoStreamCNN:
        return TwoStreamCNN(config)

    def _loss(self):
        return material_loss(float(self.material_weight))

    def _step_bytes(self, kinds) -> int:
        c = self._config(kinds)
        s, b = int(self.crop_size), int(self.batch_size)
        fuse = 4 * 3 * b * N_AFFORDANCES * s * s  # y_A beside y_A0, with its gradient
        return _network_bytes(c.geometry(), s, b) + _network_bytes(c.material(), s, b) + fuse

    def _forward(self, net, x) -> dict:
        out = net.streams(x)
        return {"affordance": out["affordance"], "material": out["material"]}

    def _prediction_extras(self, outputs: dict) -> dict:
        return {"materials": np.argmax(outputs["material"], axis=0).astype(np.uint8)}

    # ------------------------------------------------------------- materials
    def predict_material_proba(self, frame: Frame) -> np.ndarray:
        """Material probabilities, float32 HxWx10: the softmax of the material stream's logits ``y_M``
        upsampled to the frame (channel ``m`` is material id ``m``, 0 ``none``)."""
        t = require_torch()
        check_is_fitted(self, "network_")
        z = t.from_numpy(self._outputs(frame)["material"])
        return np.ascontiguousarray(t.softmax(z, dim=0).permute(1, 2, 0).numpy())

    def predict_materials(self, frame: Frame) -> np.ndarray:
        """Material ids (uint8 HxW, 0..9, :data:`shmp.core.labels.MATERIAL_NAMES`): the most probable
        class of the material stream at every pixel (the whole frame, whatever ``roi``)."""
        check_is_fitted(self, "network_")
        return self._prediction_extras(self._outputs(frame))["materials"]
