"""Training on two domains (synthetic and real frames) by feature augmentation.

A linear SVM trained on synthetic frames and a few real ones must weigh the
two: pooled together (one weight vector) the many synthetic frames decide,
and weighing the real ones up fits the few real tools. Feature augmentation
(Daume III 2007) gives every domain but the reference one its own copy of
the features::

    reference frame (domain 0):  [x, 0, ..., 0]
    frame of domain d >= 1:      [x, 0, .., x, .., 0]   (x in block d)

so the SVM learns shared weights ``w_0`` from every frame and, for domain
``d``, a deviation ``w_d`` from the frames of that domain alone; the L2
penalty keeps ``w_d`` small unless those frames need it. The classifier of
domain ``d`` is ``w_0 + w_d``: one ordinary linear SVM over ``x``
(:func:`collapse_classifier`), so a model trained this way predicts like any
other.

This is the form with the reference domain's own block dropped: its frames
are scored by the shared weights, which is what the reference (the large,
synthetic set) should decide; Daume's symmetric form adds a block for it
too, at the cost of one more copy of the features.

References
----------
.. [1] H. Daume III. "Frustratingly Easy Domain Adaptation." ACL 2007,
   section 3 (the augmented feature map).
.. [2] J. R. Finkel and C. D. Manning. "Hierarchical Bayesian Domain
   Adaptation." NAACL 2009 (the shared parameters as a prior for each
   domain's: the view taken here).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import numpy as np

from shmp.classify.columns import frame_columns
from shmp.core.errors import ConfigError

__all__ = ["augment_features", "check_frame_domain", "collapse_classifier", "AugmentedFrames"]


def check_frame_domain(frame_domain, n_frames: int) -> np.ndarray | None:
    """``frame_domain`` as int64 of length ``n_frames``; None when every frame is of one domain.

    Raises
    ------
    ConfigError
        The wrong length, or an entry that is not a whole number ``>= 0``.
    """
    if frame_domain is None:
        return None
    d = np.asarray(frame_domain).ravel()
    if len(d) != n_frames:
        raise ConfigError(f"frame_domain has {len(d)} entries for {n_frames} frames")
    if d.size and (not np.issubdtype(d.dtype, np.integer) and not np.all(np.mod(d, 1) == 0)):
        raise ConfigError("frame_domain must hold whole numbers (0: the reference domain)")
    d = d.astype(np.int64)
    if d.size and d.min() < 0:
        raise ConfigError("frame_domain must be >= 0 (0: the reference domain)")
    return d if len(np.unique(d)) > 1 else None


def augment_features(X, domain: int, n_domains: int) -> np.ndarray:
    """The augmented rows of one frame of ``domain``: ``[x, 0, .., x, .., 0]``, ``n_domains`` blocks.

    Parameters
    ----------
    X : ndarray, shape (n, p)
    domain : int
        0 (the reference: shared block only) to ``n_domains - 1``.
    n_domains : int

    Returns
    -------
    ndarray, shape (n, n_domains * p), the dtype of ``X``

    References
    ----------
    .. [1] Daume III 2007, section 3, the map Phi (without the reference
       domain's own block; see the module notes).
    """
    X = np.asarray(X)
    if not 0 <= int(domain) < int(n_domains):
        raise ConfigError(f"domain {domain} outside 0..{n_domains - 1}")
    n, p = X.shape
    out = np.zeros((n, int(n_domains) * p), dtype=X.dtype)
    out[:, :p] = X
    if domain:
        out[:, domain * p:(domain + 1) * p] = X
    return out


class AugmentedFrames(Sequence):
    """Training frames whose ``X`` is the augmented map of ``columns`` (:func:`augment_features`), made when indexed.

    The frames' other fields (labels, segments, graph, ROI) are theirs;
    the model's columns of the augmented rows are ``arange(n_columns)``.
    """

    def __init__(self, features, columns, frame_domain, n_domains: int):
        self.features = features
        self.columns = np.asarray(columns, dtype=np.intp)
        self.frame_domain = np.asarray(frame_domain, dtype=np.int64)
        self.n_domains = int(n_domains)
        self.n_columns = self.n_domains * len(self.columns)

    def __len__(self):
        return len(self.features)

    def __getitem__(self, i):
        f = self.features[i]
        return dataclasses.replace(f, X=augment_features(frame_columns(f, self.columns), int(self.frame_domain[i]),
                                                         self.n_domains))


def collapse_classifier(clf, n_features: int, domain: int):
    """The classifier of ``domain`` over the plain features: shared weights plus the domain's deviation.

    Parameters
    ----------
    clf : SuperpixelClassifier
        Fitted on augmented rows (``n_domains * n_features`` columns).
    n_features : int
        Columns of the plain features.
    domain : int
        The domain whose frames the returned classifier labels.

    Returns
    -------
    SuperpixelClassifier
        A copy with ``n_features`` columns whose decision values on ``x``
        equal ``clf``'s on the augmented row of ``x`` in ``domain`` (to
        rounding); its temperature is ``clf``'s. The weights are folded into
        the raw features (``mean_ = 0``, ``scale_ = 1``).
    """
    W = np.asarray(clf.coef_, dtype=np.float64)
    m = np.asarray(clf.mean_, dtype=np.float64)
    s = np.asarray(clf.scale_, dtype=np.float64)
    p = int(n_features)
    if W.shape[1] % p or not 0 <= domain < W.shape[1] // p:
        raise ConfigError(f"a classifier of {W.shape[1]} columns has no domain {domain} of {p} features")
    blocks = [slice(0, p)] + ([slice(domain * p, (domain + 1) * p)] if domain else [])
    coef = sum(W[:, b] / s[b] for b in blocks)
    # every column's mean is subtracted, the zero blocks' included: a constant of the decision values
    intercept = np.asarray(clf.intercept_, dtype=np.float64) - (W * (m / s)).sum(axis=1)
    out = copy.deepcopy(clf)
    out.coef_, out.intercept_ = coef, intercept
    out.mean_, out.scale_ = np.zeros(p), np.ones(p)
    out.n_features_in_ = p
    return out
