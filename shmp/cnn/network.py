"""The affordance CNN of thesis section 3.5, layer by layer as Table 3.1, and the two-stream network of Fig. 4.1b.

=========  ===================  ======  =========================  ==========================
name       kernel (dilation)    stride  padding                    output at 210 x 280 input
=========  ===================  ======  =========================  ==========================
conv_1     7 x 7                2       3                          64 x 105 x 140
pool_1     3 x 3 max            2       0, ceil mode (Caffe)       64 x 52 x 70
conv_2     5 x 5                1       2                          128 x 52 x 70
pool_2     3 x 3 max            1       0                          128 x 50 x 68
conv_3     3 x 3 (2)            1       2                          256 x 50 x 68
conv_class 1 x 1                1       0                          7 x 50 x 68
=========  ===================  ======  =========================  ==========================

Each convolution but ``conv_class`` is followed by a ReLU; the sigmoid of
Table 3.1 is left to the caller (:class:`AffordanceCNN` returns logits, so
that training uses the numerically stable ``BCEWithLogitsLoss``). The
paddings are the ones that reproduce every size of Table 3.1 from a
210 x 280 input (the thesis gives the sizes, not the paddings): ``conv_1``
padded by 3 gives ``ceil(H / 2)``; ``pool_1`` only gives 52 x 70 from
105 x 140 when rounding up, as Caffe's pooling does; ``conv_2`` and
``conv_3`` keep the size, ``pool_2`` trims one pixel a side.

:class:`TwoStreamCNN` (thesis section 4.3, Fig. 4.1b) is two networks of
these layers side by side, one on the geometric maps and one on RGB, whose
outputs are combined as ``y_A = y_A0 + F(y_A0) + F(y_M)``
(:class:`MaterialCNNConfig`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from shmp.cnn._torch import require_torch, torch
from shmp.core.errors import ConfigError
from shmp.core.labels import N_AFFORDANCES, N_MATERIAL_CLASSES
from shmp.core.params import is_int

if torch is not None:
    from torch import nn
    from torch.nn import functional as F
else:  # without shmp[cnn]: AffordanceCNN() raises MissingDependencyError
    nn = F = None

__all__ = ["CNNConfig", "LAYERS", "AffordanceCNN", "TABLE_31_INPUT", "layer_shapes", "output_size",
           "bilinear_matrix", "upsample", "OUTPUT_STRIDE", "OUTPUT_OFFSET", "MIN_INPUT", "MaterialCNNConfig",
           "TwoStreamCNN", "two_stream_shapes"]

#: The input size (H, W) at which every layer has the output size of Table 3.1.
TABLE_31_INPUT = (210, 280)

#: The smallest input side the layers of Table 3.1 take (pool_2 needs 3 x 3).
MIN_INPUT = 11

#: Table 3.1: (name, kind, kernel, stride, padding, dilation); widths from :class:`CNNConfig`.
LAYERS = (
    ("conv_1", "conv", 7, 2, 3, 1),
    ("pool_1", "pool", 3, 2, 0, 1),
    ("conv_2", "conv", 5, 1, 2, 1),
    ("pool_2", "pool", 3, 1, 0, 1),
    ("conv_3", "conv", 3, 1, 2, 2),
    ("conv_class", "conv", 1, 1, 0, 1),
)



@dataclass(frozen=True)
class CNNConfig:
    """Architecture of :class:`AffordanceCNN` (thesis Table 3.1).

    Parameters
    ----------
    in_channels : int, default 8
        Channels of the input stack (:func:`shmp.cnn.inputs.input_channels`;
        8 for Depth + SNorm + PCurv + SI/CV).
    widths : tuple of 3 int, default (64, 128, 256)
        Output channels of ``conv_1``, ``conv_2``, ``conv_3`` (Table 3.1);
        smaller widths make the quick networks of the tests.
    n_outputs : int, default 7
        Independent logistic outputs of ``conv_class``, one per affordance.
    """

    in_channels: int = 8
    widths: tuple = (64, 128, 256)
    n_outputs: int = N_AFFORDANCES

    def __post_init__(self):
        w = self.widths
        if not (isinstance(w, (tuple, list)) and len(w) == 3 and all(is_int(v, 1) for v in w)):
            raise ConfigError(f"CNNConfig.widths must be 3 ints >= 1, got {w!r}")
        object.__setattr__(self, "widths", tuple(int(v) for v in w))
        for name in ("in_channels", "n_outputs"):
            if not is_int(getattr(self, name), 1):
                raise ConfigError(f"CNNConfig.{name} must be an int >= 1, got {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"] = list(self.widths)
        return d


def _out(n: int, kind: str, k: int, s: int, p: int, d: int) -> int:
    span = d * (k - 1) + 1
    if kind == "pool":  # ceil mode, never starting a window in the padding
        o = math.ceil((n + 2 * p - span) / s) + 1
        return o - 1 if (o - 1) * s >= n + p else o
    return (n + 2 * p - span) // s + 1


def layer_shapes(config: CNNConfig, size) -> list[tuple[str, tuple[int, int, int]]]:
    """(name, (C, H, W)) after every layer of Table 3.1 for an input of ``size = (H, W)``."""
    h, w = (int(v) for v in size)
    c = config.in_channels
    widths = {"conv_1": config.widths[0], "conv_2": config.widths[1], "conv_3": config.widths[2],
              "conv_class": config.n_outputs}
    out = []
    for name, kind, k, s, p, d in LAYERS:
        h, w = _out(h, kind, k, s, p, d), _out(w, kind, k, s, p, d)
        c = widths.get(name, c)
        out.append((name, (c, h, w)))
    return out


def output_size(size) -> tuple[int, int]:
    """(H, W) of the output map for an input of ``size = (H, W)``: about ``H / 4 - 2`` by ``W / 4 - 2``."""
    return layer_shapes(CNNConfig(), size)[-1][1][1:]


def _grid():
    """(stride, offset): output pixel ``j`` is centred on input pixel ``stride * j + offset``."""
    stride, offset = 1.0, 0.0
    for _, _, k, s, p, d in LAYERS:  # x_in = s * x_out - p + d (k - 1) / 2, composed
        offset += stride * (d * (k - 1) / 2 - p)
        stride *= s
    return stride, offset


#: Output pixel j is centred on input pixel ``OUTPUT_STRIDE * j + OUTPUT_OFFSET`` (4 j + 6).
OUTPUT_STRIDE, OUTPUT_OFFSET = _grid()


def bilinear_matrix(n_out: int, n_in: int, scale: float = 1.0) -> np.ndarray:
    """(n_out, n_in) weights of the linear interpolation of the output map at ``n_out`` pixels.

    Pixel ``x`` of the target (an image ``scale`` times the size of the
    network's input, pixel centres kept) samples the output map at
    ``j = ((x + 0.5) / scale - 0.5 - OUTPUT_OFFSET) / OUTPUT_STRIDE``, clamped
    to the map; two-tap linear weights. Applied along rows and columns it
    is the bilinear upsampling of the output map, aligned with the
    receptive-field centres.
    """
    x = np.arange(n_out, dtype=np.float64)
    j = ((x + 0.5) / scale - 0.5 - OUTPUT_OFFSET) / OUTPUT_STRIDE
    j = np.clip(j, 0.0, n_in - 1)
    j0 = np.minimum(np.floor(j).astype(np.int64), n_in - 1)
    j1 = np.minimum(j0 + 1, n_in - 1)
    t = j - j0
    A = np.zeros((n_out, n_in), dtype=np.float32)
    np.add.at(A, (np.arange(n_out), j0), (1.0 - t).astype(np.float32))
    np.add.at(A, (np.arange(n_out), j1), t.astype(np.float32))
    return A


_Module = nn.Module if nn is not None else object


class AffordanceCNN(_Module):
    """The affordance CNN of thesis section 3.5 (Table 3.1), returning logits.

    Three convolutions with ReLU, the first two followed by overlapping 3x3
    max pooling (stride 2, then 1), the third dilated by 2 to widen the
    receptive field (51 pixels) without a further loss of resolution, and a
    1x1 ``conv_class`` to one logit per affordance. The outputs are
    independent logistic classifiers ("in contrast to a softmax layer,
    allows for multiple positive classes"): ``sigmoid(logits)`` is the
    probability of each affordance.

    Input size: a 640 x 480 Primesense frame resampled to 280 x 210
    (factor 7/16, focal length 249.5 px), the size at which every layer has
    the output size of Table 3.1 (64 x 105 x 140 after ``conv_1``; the
    thesis's "about half resolution"); see :data:`TABLE_31_INPUT`. The
    network is fully convolutional and takes any size of at least 11 x 11 (:data:`MIN_INPUT`).

    Parameters
    ----------
    config : CNNConfig, optional

    Notes
    -----
    :meth:`forward` with ``output_size`` returns the logits bilinearly
    upsampled (:func:`bilinear_matrix`) to that size, the frame's; without,
    the output map of Table 3.1 (``7 x 50 x 68`` at 210 x 280). Weights are
    initialised with He's normal initialisation; ``conv_class`` starts at a
    bias of ``log(0.02 / 0.98)``, the prior of an affordance pixel in a
    training crop, so early training is not spent learning that most
    pixels are background.

    References
    ----------
    Thesis section 3.5 and Table 3.1; F. Yu and V. Koltun, "Multi-scale
    context aggregation by dilated convolutions", ICLR 2016.
    """

    def __init__(self, config: CNNConfig | None = None):
        require_torch()
        super().__init__()
        cfg = CNNConfig() if config is None else config
        if not isinstance(cfg, CNNConfig):
            raise ConfigError(f"config must be a CNNConfig, got {type(cfg).__name__}")
        self.config = cfg
        w1, w2, w3 = cfg.widths
        (_, _, k1, s1, p1, d1), (_, _, kp1, sp1, pp1, _), (_, _, k2, s2, p2, d2), \
            (_, _, kp2, sp2, pp2, _), (_, _, k3, s3, p3, d3), _ = LAYERS
        self.conv_1 = nn.Conv2d(cfg.in_channels, w1, k1, s1, p1, d1)
        self.pool_1 = nn.MaxPool2d(kp1, sp1, pp1, ceil_mode=True)
        self.conv_2 = nn.Conv2d(w1, w2, k2, s2, p2, d2)
        self.pool_2 = nn.MaxPool2d(kp2, sp2, pp2)
        self.conv_3 = nn.Conv2d(w2, w3, k3, s3, p3, d3)
        self.conv_class = nn.Conv2d(w3, cfg.n_outputs, 1)
        for conv in (self.conv_1, self.conv_2, self.conv_3):
            nn.init.kaiming_normal_(conv.weight, nonlinearity="relu")
            nn.init.zeros_(conv.bias)
        nn.init.normal_(self.conv_class.weight, std=0.01)
        nn.init.constant_(self.conv_class.bias, math.log(0.02 / 0.98))

    def features(self, x):
        """The output of every layer of Table 3.1, as a list of (name, tensor)."""
        out = []
        x = F.relu(self.conv_1(x))
        out.append(("conv_1", x))
        x = self.pool_1(x)
        out.append(("pool_1", x))
        x = F.relu(self.conv_2(x))
        out.append(("conv_2", x))
        x = self.pool_2(x)
        out.append(("pool_2", x))
        x = F.relu(self.conv_3(x))
        out.append(("conv_3", x))
        out.append(("conv_class", self.conv_class(x)))
        return out

    def forward(self, x, output_size=None, scale=1.0):
        """Logits ``(N, 7, h, w)``: the output map, or upsampled to ``output_size = (H, W)``.

        Parameters
        ----------
        x : torch.Tensor, shape (N, in_channels, H_in, W_in)
            The standardised input stack (:mod:`shmp.cnn.inputs`).
        output_size : (int, int), optional
            Size of the target map; ``scale`` is its size over the input's,
            one number or ``(rows, columns)`` (1: the input's own grid).
        """
        if x.ndim != 4 or x.shape[1] != self.config.in_channels or min(x.shape[2:]) < MIN_INPUT:
            raise ConfigError(f"input must be (N, {self.config.in_channels}, H >= {MIN_INPUT}, W >= {MIN_INPUT}), "
                              f"got {tuple(x.shape)}")
        z = self.features(x)[-1][1]
        if output_size is None:
            return z
        return upsample(z, output_size, scale)


def upsample(z, output_size, scale=1.0):
    """Bilinear, receptive-field aligned upsampling of output maps ``(N, C, h, w)`` to ``output_size``.

    ``scale``: the target's size over the network input's, one number or
    ``(rows, columns)``.
    """
    t = require_torch()
    H, W = (int(v) for v in output_size)
    sh, sw = (float(scale), float(scale)) if np.isscalar(scale) else (float(scale[0]), float(scale[1]))
    Ah = t.from_numpy(bilinear_matrix(H, z.shape[2], sh)).to(z.device, z.dtype)
    Aw = t.from_numpy(bilinear_matrix(W, z.shape[3], sw)).to(z.device, z.dtype)
    return t.matmul(t.matmul(Ah, z), Aw.T)


@dataclass(frozen=True)
class MaterialCNNConfig:
    """Architecture of :class:`TwoStreamCNN` (thesis section 4.3, Fig. 4.1b).

    Parameters
    ----------
    geometry_channels : int, default 4
        Channels of the geometric input stack (Depth + SNorm, the input of
        Table 4.1's networks, is 4; all of section 3.3 is 8).
    widths : tuple of 3 int, default (64, 128, 256)
        ``conv_1``..``conv_3`` of the geometry stream (Table 3.1).
    material_widths : tuple of 3 int, default (64, 128, 256)
        The same layers of the material stream ("the second material stream
        follows the same structure as the first").
    n_outputs : int, default 7
        Affordance logits (one sigmoid each, as Table 3.1).
    n_materials : int, default 10
        Material classes of the material softmax: ``none`` (id 0) and the
        nine materials of section 4.4.1 (:data:`shmp.core.labels.MATERIAL_NAMES`).
    rgb_channels : int, default 3
        Channels of the material stream's input (RGB).
    fuse_kernel : int, default 1
        Side of the convolutions ``F`` (odd).
    material_gradient : bool, default True
        Whether the affordance loss reaches the material stream through
        ``F(y_M)`` (end-to-end training); False detaches ``y_M`` there, the
        thesis's alternative where "gradients are not passed to the material
        stream" by the affordance loss (the material loss still trains it).
    """

    geometry_channels: int = 4
    widths: tuple = (64, 128, 256)
    material_widths: tuple = (64, 128, 256)
    n_outputs: int = N_AFFORDANCES
    n_materials: int = N_MATERIAL_CLASSES
    rgb_channels: int = 3
    fuse_kernel: int = 1
    material_gradient: bool = True

    def __post_init__(self):
        for name in ("widths", "material_widths"):
            w = getattr(self, name)
            if not (isinstance(w, (tuple, list)) and len(w) == 3 and all(is_int(v, 1) for v in w)):
                raise ConfigError(f"MaterialCNNConfig.{name} must be 3 ints >= 1, got {w!r}")
            object.__setattr__(self, name, tuple(int(v) for v in w))
        for name in ("geometry_channels", "n_outputs", "n_materials", "rgb_channels", "fuse_kernel"):
            if not is_int(getattr(self, name), 1):
                raise ConfigError(f"MaterialCNNConfig.{name} must be an int >= 1, got {getattr(self, name)!r}")
        if self.fuse_kernel % 2 != 1:
            raise ConfigError(f"MaterialCNNConfig.fuse_kernel must be odd, got {self.fuse_kernel}")
        if not isinstance(self.material_gradient, (bool, np.bool_)):
            raise ConfigError(f"MaterialCNNConfig.material_gradient must be True or False, "
                              f"got {self.material_gradient!r}")
        object.__setattr__(self, "material_gradient", bool(self.material_gradient))

    @property
    def in_channels(self) -> int:
        """Channels of the whole input: the geometric stack, then RGB."""
        return self.geometry_channels + self.rgb_channels

    def geometry(self) -> CNNConfig:
        """The geometry stream's :class:`CNNConfig`."""
        return CNNConfig(self.geometry_channels, self.widths, self.n_outputs)

    def material(self) -> CNNConfig:
        """The material stream's :class:`CNNConfig` (RGB in, one logit per material class out)."""
        return CNNConfig(self.rgb_channels, self.material_widths, self.n_materials)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"], d["material_widths"] = list(self.widths), list(self.material_widths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MaterialCNNConfig:
        """Inverse of :meth:`to_dict`; ConfigError on unknown or bad keys."""
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"MaterialCNNConfig: unknown keys {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class TwoStreamCNN(_Module):
    """The two-stream affordance and material network of thesis section 4.3 (Fig. 4.1b).

    * ``geometry``: an :class:`AffordanceCNN` (Table 3.1) on the geometric
      maps, whose ``conv_class`` gives the initial affordance map ``y_A0``
      (7 logits a pixel);
    * ``material``: an :class:`AffordanceCNN` of the same layers on RGB,
      whose ``conv_class`` gives the material map ``y_M`` (one logit per
      material class, :attr:`MaterialCNNConfig.n_materials`), trained by its
      own pixel-wise softmax and cross-entropy;
    * ``fuse_affordance``, ``fuse_material``: the convolutions ``F`` of
      ``y_A = y_A0 + F(y_A0) + F(y_M)``.

    The thesis writes one ``F`` for "convolutions of the two stream's
    outputs", which have different depths (7 and 10), so there are two
    convolutions, one from each stream's output to the 7 affordance
    channels; their size is not given: :attr:`MaterialCNNConfig.fuse_kernel`
    (1 x 1 by default: a pixel's material logits shift its affordance
    logits, the "relationships between materials and affordances"), with
    a bias each. ``F`` takes the streams' outputs before their softmax or
    sigmoid (the thesis has the softmax layers after the outputs). Both
    ``F`` start at zero weights and biases, so an untrained fusion is the
    geometry stream's own prediction (``y_A = y_A0``) and training moves
    it only where the material cue helps. The final ``y_A`` is followed by
    the sigmoids of Table 3.1 (see :class:`shmp.cnn.CNNMaterialDetector`
    for the loss), not a softmax.

    The input is one tensor, the geometric channels then the three RGB
    channels (each standardised, :mod:`shmp.cnn.inputs`); both streams
    see the same pixels, so their outputs share the grid of Table 3.1.

    Parameters
    ----------
    config : MaterialCNNConfig, optional

    References
    ----------
    Thesis section 4.3 and Fig. 4.1b; Table 3.1 for each stream.
    """

    def __init__(self, config: MaterialCNNConfig | None = None):
        require_torch()
        super().__init__()
        cfg = MaterialCNNConfig() if config is None else config
        if not isinstance(cfg, MaterialCNNConfig):
            raise ConfigError(f"config must be a MaterialCNNConfig, got {type(cfg).__name__}")
        self.config = cfg
        self.geometry = AffordanceCNN(cfg.geometry())
        self.material = AffordanceCNN(cfg.material())
        k = cfg.fuse_kernel
        self.fuse_affordance = nn.Conv2d(cfg.n_outputs, cfg.n_outputs, k, padding=k // 2)
        self.fuse_material = nn.Conv2d(cfg.n_materials, cfg.n_outputs, k, padding=k // 2)
        for conv in (self.fuse_affordance, self.fuse_material):
            nn.init.zeros_(conv.weight)
            nn.init.zeros_(conv.bias)

    def _check(self, x):
        if x.ndim != 4 or x.shape[1] != self.config.in_channels or min(x.shape[2:]) < MIN_INPUT:
            raise ConfigError(f"input must be (N, {self.config.in_channels}, H >= {MIN_INPUT}, W >= {MIN_INPUT}) "
                              f"(geometric channels then RGB), got {tuple(x.shape)}")

    def streams(self, x, output_size=None, scale=1.0) -> dict:
        """Every output, at the output map or upsampled to ``output_size`` (as :meth:`AffordanceCNN.forward`).

        Returns
        -------
        dict
            ``"affordance0"``: ``y_A0``, the geometry stream's logits
            ``(N, 7, h, w)``; ``"material"``: ``y_M``, the material logits
            ``(N, n_materials, h, w)``; ``"affordance"``: ``y_A = y_A0 +
            F(y_A0) + F(y_M)``.
        """
        self._check(x)
        g = self.config.geometry_channels
        ya0 = self.geometry.features(x[:, :g])[-1][1]
        ym = self.material.features(x[:, g:])[-1][1]
        ym_in = ym if self.config.material_gradient else ym.detach()
        ya = ya0 + self.fuse_affordance(ya0) + self.fuse_material(ym_in)
        out = {"affordance0": ya0, "material": ym, "affordance": ya}
        if output_size is None:
            return out
        return {k: upsample(v, output_size, scale) for k, v in out.items()}

    def forward(self, x, output_size=None, scale=1.0):
        """The final affordance logits ``y_A`` ``(N, 7, h, w)``, as :meth:`AffordanceCNN.forward`."""
        return self.streams(x, output_size, scale)["affordance"]


def two_stream_shapes(config: MaterialCNNConfig, size) -> dict:
    """(name, (C, H, W)) after every layer of each stream (``"geometry"``, ``"material"``) for ``size = (H, W)``."""
    return {"geometry": layer_shapes(config.geometry(), size), "material": layer_shapes(config.material(), size)}
