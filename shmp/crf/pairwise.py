"""The pairwise term of the CRF (thesis section 2.5, eq. 2.4): contrast-sensitive Potts weights on the region graph.

    Psi = B(s_i, s_j) / (1 + ||s_i - s_j||) * [c_i != c_j]                        (eq. 2.4)

``B`` is the length of the shared boundary in pixels and ``||s_i - s_j||``
the distance of eq. 2.1 between the two superpixels' mean features.
"""

from __future__ import annotations

import numpy as np

from shmp.core.errors import ConfigError

__all__ = ["segment_distance", "pairwise_weights"]


def _graph_arrays(graph, *names):
    out = []
    for n in names:
        if not hasattr(graph, n):
            raise ConfigError(f"graph has no attribute {n!r}; expected a shmp.superpixels.RegionGraph")
        out.append(np.asarray(getattr(graph, n)))
    return out


def segment_distance(centroid, mean_lab, mean_normal, edges, alpha: float = 1.0, beta: float = 0.05,
                     gamma: float = 0.125) -> np.ndarray:
    """||s_i - s_j|| of eq. 2.4: the eq. 2.1 distance between segment means.

    Parameters
    ----------
    centroid : ndarray, shape (n, 3)
        Mean 3D position of each segment, metres (NaN if none has depth).
    mean_lab : ndarray, shape (n, 3)
        Mean CIELAB colour.
    mean_normal : ndarray, shape (n, 3)
        Mean surface normal (need not be unit; NaN if unknown).
    edges : ndarray of int, shape (E, 2)
    alpha, beta, gamma : float
        The weights of eq. 2.1 (thesis values 1, 0.05, 0.125).

    Returns
    -------
    ndarray of float64, shape (E,)
        ``sqrt((d_c / alpha)^2 + (d_s / beta)^2 + (d_n / gamma)^2)`` with
        ``d_c`` the Lab distance, ``d_s`` the 3D distance in metres and
        ``d_n`` the angle between mean normals in radians. A term whose
        inputs are missing (NaN) contributes 0.

    Notes
    -----
    The thesis takes eq. 2.4 from [30], where ``||s_i - s_j||`` is the norm
    of the colour difference of two superpixels. Our superpixels are built
    on the feature ``f = (x, c, n)`` of section 2.3, so the difference is
    measured in the same space and units in which the segments were formed,
    eq. 2.1: two segments that SLIC found alike (small ``D``) are cheap to
    keep apart only when their boundary is short.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    c = np.asarray(centroid, dtype=np.float64)
    lab = np.asarray(mean_lab, dtype=np.float64)
    nrm = np.asarray(mean_normal, dtype=np.float64)
    i, j = e[:, 0], e[:, 1]
    d_c = np.linalg.norm(lab[i] - lab[j], axis=1)
    d_s = np.linalg.norm(c[i] - c[j], axis=1)
    ni = nrm[i] / np.linalg.norm(nrm[i], axis=1, keepdims=True).clip(1e-12)
    nj = nrm[j] / np.linalg.norm(nrm[j], axis=1, keepdims=True).clip(1e-12)
    d_n = np.arccos(np.clip(np.sum(ni * nj, axis=1), -1.0, 1.0))
    terms = np.stack([d_c / alpha, d_s / beta, d_n / gamma], axis=1)
    terms = np.where(np.isfinite(terms), terms, 0.0)
    return np.sqrt(np.sum(terms**2, axis=1))


def pairwise_weights(graph, alpha: float = 1.0, beta: float = 0.05, gamma: float = 0.125) -> np.ndarray:
    """Edge weights ``B(s_i, s_j) / (1 + ||s_i - s_j||)`` of eq. 2.4.

    Parameters
    ----------
    graph : RegionGraph
        From :func:`shmp.superpixels.region_adjacency`: ``edges``,
        ``boundary_length`` (pixels), ``centroid``, ``mean_lab``,
        ``mean_normal``.
    alpha, beta, gamma : float
        Eq. 2.1 weights used for ``||s_i - s_j||`` (:func:`segment_distance`).

    Returns
    -------
    ndarray of float64, shape (E,)

    References
    ----------
    .. [1] Thesis, eq. 2.4; B is "the length of the shared boundary between
       s_i and s_j".
    """
    edges, blen, cen, lab, nrm = _graph_arrays(graph, "edges", "boundary_length", "centroid", "mean_lab",
                                               "mean_normal")
    if len(blen) != len(edges):
        raise ConfigError("graph.boundary_length must have one entry per edge")
    dist = segment_distance(cen, lab, nrm, edges, alpha, beta, gamma)
    return np.asarray(blen, dtype=np.float64) / (1.0 + dist)
