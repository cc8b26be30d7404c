"""Structured random forests for tool-part affordances (thesis chapter 3.4).

The second method of chapter 3, beside S-HMP: per-pixel geometric features
(section 3.3: depth with HoG-Depth, surface normals, principal curvatures,
shape index and curvedness, from :func:`shmp.geometry.raw_feature_maps`) on
N x N patches, trees whose splits threshold one feature dimension chosen by
the information gain of eq. 3.2 with the Gini impurity of the structured
labels Pi (k-means of the label patches, |L| = 10), leaves that store
per-pixel confidence patches, and dense inference that averages the K trees'
patches over overlapping positions.

* :mod:`~shmp.srf.forest`: :class:`SRFDetector`, the scikit-learn style
  estimator (``fit(frames)``, ``predict_proba(frame)`` -> HxWx8 like
  :class:`shmp.model.SHMP`, ``predict``, ``save`` / ``load``).
* :mod:`~shmp.srf.features`: channels, cells and the patch feature table.
* :mod:`~shmp.srf.tree`: Pi and the growing of one tree.
* :mod:`~shmp.srf.file`: the SRF layout of the no-pickle model file.
* :mod:`~shmp.srf._kernels`: numba kernels and their numpy twins.

``mode="multilabel"`` (one forest over 8-class label patches) is the
default; ``mode="per_affordance"`` grows one forest per affordance on binary
patches, as the thesis. Measured on the tiny synthetic preset (seed 0),
category split, authors' protocol, K = 8, D_t = 64: multi-label F^w 0.386,
R^w 0.067, tau 0.430 (8 trees, 14 s training); per-affordance F^w 0.381,
R^w 0.067, tau 0.453 (56 trees, 34 s). The multi-label forest is as good
on F^w at a seventh of the trees and of the inference cost, so it is the
default.
"""

from shmp.model import register_method
from shmp.srf.file import srf_from_content
from shmp.srf.forest import MODES, SRFDetector
from shmp.srf.tree import Tree

__all__ = ["MODES", "SRFDetector", "Tree"]

register_method("SRF", lambda arrays, meta, path: srf_from_content(SRFDetector, arrays, meta, path))
