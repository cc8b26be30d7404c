"""Multipath hierarchical matching pursuit (M-HMP) features pooled per superpixel.

Thesis sections 2.4 and 2.7.1 (eq. 2.2), after Bo, Ren and Fox, "Unsupervised
feature learning for RGB-D based object recognition" (ISER 2012) and
"Multipath sparse coding using hierarchical matching pursuit" (CVPR 2013).

For every raw feature map (rgb, gray, depth, normal, curvature; see
:func:`shmp.geometry.raw_feature_maps`) two paths of sparse-coding layers run:

* layer 1: dense 5x5 patches, the mean of each channel removed, coded by
  Batch-OMP (sparsity 4) on a K-SVD dictionary of 75 atoms (1-channel maps)
  or 150 atoms (multi-channel maps); absolute codes; 4x4 max-pooling
  (non-overlapping).
* path P1, layer 2: 4x4 neighbourhoods of the pooled layer-1 codes,
  contrast-normalised ``x / max(||x||, 0.1)``, coded on 1000 atoms with
  sparsity 10 (receptive field 16x16 pixels in the thesis's words).
* path P2: P1's two layers, then 3x3 max-pooling of the layer-2 codes and 3x3
  neighbourhoods of them (contrast-normalised) coded by a layer 3
  (1000 atoms, sparsity 10 by default; receptive field 36x36 pixels).

Per superpixel, the absolute codes of each pooled layer are max-pooled over
the segment's positions at that layer's resolution (eq. 2.2's codes "max-pooled
within each superpixel", section 2.4).

Output layout
-------------
For each kind, in the encoder's kind order, three blocks (columns listed by
``feature_slices_[(kind, path, layer)]``):

=========================  =========================  =========================
key                        what                       width (``"thesis"``)
=========================  =========================  =========================
``(kind, "P1", 1)``        layer-1 codes (both paths  75 (1 channel) or 150
                           share layer 1)
``(kind, "P1", 2)``        layer-2 codes: P1's top    1000
                           layer (and P2's second)
``(kind, "P2", 3)``        layer-3 codes: P2's top    150
=========================  =========================  =========================

With the thesis's *All* kinds (gray, depth, normal, curvature) that is
75 + 75 + 150 + 150 + 4 x 1150 = 5050 columns. The thesis reports "a 4600
dimensional feature" (section 2.7.1) without its layout or dictionary
sizes: with Bo et al.'s 1000-atom second layer, 4 x (1000 + 150) is the
top layer of both paths of every kind, which is what M-HMP concatenates and
what :class:`shmp.SHMP` takes by default (``feature_layers="tops"``); the
third layer's 150 atoms are chosen to make that width. ``"all"`` adds the
layer-1 codes (5050). Feature ablations pick
columns with :meth:`HMPEncoder.columns`.

Grids and superpixels
---------------------
Patches and neighbourhoods are taken at "valid" positions (no padding). Each
layer's positions have a receptive-field centre in pixel coordinates,
``origin + step * i``; a superpixel label image is mapped to a layer's grid by
the label at the rounded centre. A segment that covers no position of a coarse
layer takes the position nearest its centroid.

Modules
-------
:mod:`~shmp.hmp.config`
    :class:`LayerConfig`, :class:`HMPConfig` and the named architectures
    (:data:`ARCHITECTURES`, :func:`get_architecture`; what the command line's
    ``--preset`` and model files name).
:mod:`~shmp.hmp.encoder`
    :class:`HMPEncoder`, the estimator.
:mod:`~shmp.hmp.learning`
    ``fit``'s steps: input sampling per layer and K-SVD per kind.
:mod:`~shmp.hmp.coding`
    ``encode``'s steps: patches, Batch-OMP per layer, paths P1/P2, pooling
    into cells and superpixels, the output layout.
:mod:`~shmp.hmp.maps`, :mod:`~shmp.hmp.parallel`, :mod:`~shmp.hmp.state`
    Input maps, the kinds spread over threads, the fitted state (no pickle).
:mod:`shmp.hmp._kernels`
    The numba kernels (fused patch coding, pooling, centroids) and their
    numpy twins.
"""

from . import config
from .config import ARCHITECTURES, HMPConfig, LayerConfig, get_architecture
from .encoder import HMPEncoder

__all__ = [*config.__all__, "HMPEncoder"]
