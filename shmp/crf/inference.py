"""Inference in the CRF over superpixels of thesis section 2.5 (eq. 2.3): MAP labels and marginals.

Each superpixel ``s_i`` of the region graph ``G(S, E)`` takes a label
``c_i``; the labelling minimises

    E(c) = sum_i Phi(c_i | s_i) + w * sum_{(i,j) in E} Psi(c_i, c_j | s_i, s_j)   (eq. 2.3)

with unaries ``Phi = -log P`` from the SVM (:mod:`shmp.classify`) and the
contrast-sensitive Potts term ``Psi`` of eq. 2.4 (:mod:`shmp.crf.pairwise`).
:func:`crf_labels`
solves it with alpha-expansion (gco-wrapper's ``cut_general_graph``),
starting from the unaries' argmin; :func:`icm_labels` and
:func:`brute_force_labels` are plain references for tests.
:func:`crf_marginals` gives the mean-field marginals of the probability maps.
"""

from __future__ import annotations

import itertools

import gco
import numpy as np
from scipy.sparse import coo_matrix

from shmp.classify import softmax
from shmp.core.errors import ConfigError
from shmp.crf.pairwise import _graph_arrays, pairwise_weights

__all__ = ["energy", "alpha_expansion", "crf_labels", "icm_labels", "brute_force_labels", "crf_marginals", "brute_force_marginals"]


#: Largest integer cost handed to gco: int32 energy terms with headroom for
#: the sums alpha-expansion forms on a node's t-links (see :func:`alpha_expansion`).
_INT_COST_MAX = 1 << 20


def _check_problem(unaries, edges, weights):
    U = np.asarray(unaries, dtype=np.float64)
    if U.ndim != 2:
        raise ConfigError(f"unaries must be (n_segments, n_labels), got shape {U.shape}")
    if not np.all(np.isfinite(U)):
        raise ConfigError("unaries must be finite")
    E = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    W = np.asarray(weights, dtype=np.float64).ravel()
    if len(W) != len(E):
        raise ConfigError(f"{len(E)} edges but {len(W)} weights")
    if len(E) and (E.min() < 0 or E.max() >= len(U)):
        raise ConfigError("edge endpoints out of range")
    if np.any(W < 0) or not np.all(np.isfinite(W)):
        raise ConfigError("edge weights must be finite and >= 0")
    return U, E, W


def energy(labels, unaries, edges, weights, w: float) -> float:
    """Energy of eq. 2.3 with the Potts pairwise term of eq. 2.4.

    Parameters
    ----------
    labels : ndarray of int, shape (n,)
    unaries : ndarray, shape (n, L)
    edges : ndarray of int, shape (E, 2)
    weights : ndarray, shape (E,)
        :func:`pairwise_weights`.
    w : float

    Returns
    -------
    float
        ``sum_i U[i, c_i] + w * sum_e weights[e] * [c_a != c_b]``.
    """
    U, E, W = _check_problem(unaries, edges, weights)
    c = np.asarray(labels, dtype=np.int64).ravel()
    if len(c) != len(U):
        raise ConfigError(f"{len(c)} labels for {len(U)} segments")
    data = U[np.arange(len(U)), c].sum()
    smooth = W[c[E[:, 0]] != c[E[:, 1]]].sum() if len(E) else 0.0
    return float(data + w * smooth)


def _to_int_costs(U, W, w, E):
    """Scale float costs to integers for gco; returns (U_int, W_int, scale)."""
    n = len(U)
    Ushift = U - U.min(axis=1, keepdims=True)  # a per-node constant changes no minimiser
    pw = w * W
    node_pw = np.bincount(E[:, 0], weights=pw, minlength=n) + np.bincount(E[:, 1], weights=pw, minlength=n) \
        if len(E) else np.zeros(n)
    big = max(float(Ushift.max(initial=0.0)), float(node_pw.max(initial=0.0)), 1e-12)
    scale = _INT_COST_MAX / big
    Ui = np.rint(Ushift * scale).astype(np.int32)
    Wi = np.rint(pw * scale).astype(np.int32)
    return Ui, Wi, scale


def alpha_expansion(unaries, edges, weights, w: float, init_labels=None, n_iter: int = -1) -> np.ndarray:
    """Minimise eq. 2.3 by alpha-expansion (gco-wrapper ``cut_general_graph``).

    Parameters
    ----------
    unaries : ndarray, shape (n, L)
    edges : ndarray of int, shape (E, 2)
    weights : ndarray, shape (E,)
    w : float
        CRF weight (>= 0).
    init_labels : ndarray of int, shape (n,), optional
        Starting labelling; default the argmin of the unaries (as the thesis:
        "we initialize the graph using the unary potentials").
    n_iter : int
        Expansion cycles; -1 until convergence.

    Returns
    -------
    ndarray of int64, shape (n,)
        A labelling whose float energy is never above that of the initial
        labelling (if integer rounding ever made gco's answer worse in float
        energy, the initial labelling is returned).

    Notes
    -----
    gco works on int32 energy terms. The float costs are scaled by one
    common factor ``s`` and rounded: each unary row is first shifted so its
    minimum is 0 (a per-node constant changes no minimiser), then ``s`` is
    chosen so that the largest shifted unary, and the largest sum of
    pairwise costs at one node (which bounds a t-link capacity of an
    expansion move), both map to at most 2**20. Rounding errors are thus at
    most 2**-21 of the largest term, and no int32 sum alpha-expansion forms
    on a graph of up to 1000 neighbours per node can overflow. Edge weights
    go in as ``rint(s * w * B / (1 + D))`` with a 0/1 Potts label cost, and
    gco's own float rescaling is disabled (``down_weight_factor=1``: its
    default divides integer costs and truncates them to 0 or 1).
    """

    U, E, W = _check_problem(unaries, edges, weights)
    if not (np.isfinite(w) and w >= 0):
        raise ConfigError(f"w must be finite and >= 0, got {w!r}")
    n, L = U.shape
    init = np.argmin(U, axis=1) if init_labels is None else np.asarray(init_labels, dtype=np.int64).ravel()
    if len(init) != n or (n and (init.min() < 0 or init.max() >= L)):
        raise ConfigError("init_labels must hold one label in 0..L-1 per segment")
    if n == 0 or len(E) == 0 or w == 0 or L == 1:
        return np.argmin(U, axis=1).astype(np.int64) if n else np.zeros(0, np.int64)
    # gco wants i < j in every edge and no self-loops
    Es = np.sort(E, axis=1)
    keep = Es[:, 0] != Es[:, 1]
    Es, Wk = Es[keep], W[keep]
    Ui, Wi, _ = _to_int_costs(U, Wk, w, Es)
    potts = (1 - np.eye(L)).astype(np.int32)
    out = gco.cut_general_graph(np.ascontiguousarray(Es, dtype=np.int32), np.ascontiguousarray(Wi),
                                np.ascontiguousarray(Ui), potts, n_iter=int(n_iter), algorithm="expansion",
                                init_labels=init.astype(np.int32), down_weight_factor=1)
    out = np.asarray(out, dtype=np.int64)
    if energy(out, U, E, W, w) > energy(init, U, E, W, w):
        return init.copy()
    return out


def crf_labels(unaries, graph, w: float, *, weights=None, alpha: float = 1.0, beta: float = 0.05,
               gamma: float = 0.125, n_iter: int = -1) -> np.ndarray:
    """Segment labels minimising the CRF energy of eq. 2.3 on a region graph.

    Parameters
    ----------
    unaries : ndarray, shape (n_segments, n_labels)
        ``-log P`` (:meth:`shmp.classify.SuperpixelClassifier.unaries`).
    graph : RegionGraph
        The superpixels' adjacency graph (``edges`` and what
        :func:`pairwise_weights` needs unless ``weights`` is given).
    w : float
        Weight of the pairwise term (>= 0).
    weights : ndarray, shape (E,), optional
        Precomputed :func:`pairwise_weights`.
    alpha, beta, gamma : float
        Eq. 2.1 weights for ``||s_i - s_j||``.
    n_iter : int
        Expansion cycles (-1: until convergence).

    Returns
    -------
    ndarray of int64, shape (n_segments,)

    References
    ----------
    .. [1] Thesis section 2.5: "We initialize the graph using the unary
       potentials and solve for the optimal labeling c* using the
       alpha-expansion graph-cut algorithm".
    .. [2] Y. Boykov, O. Veksler, R. Zabih. "Fast approximate energy
       minimization via graph cuts." TPAMI 2001.
    """
    (edges,) = _graph_arrays(graph, "edges")
    if weights is None:
        weights = pairwise_weights(graph, alpha, beta, gamma)
    return alpha_expansion(unaries, edges, weights, w, n_iter=n_iter)


def icm_labels(unaries, edges, weights, w: float, init_labels=None, max_iter: int = 100) -> np.ndarray:
    """Iterated conditional modes: a plain-numpy local minimiser of eq. 2.3.

    Visits the segments in order and moves each to its best label given its
    neighbours, until no label changes. The energy never increases. A
    reference for tests, not a substitute for :func:`alpha_expansion`.
    """
    U, E, W = _check_problem(unaries, edges, weights)
    n, L = U.shape
    c = np.argmin(U, axis=1) if init_labels is None else np.asarray(init_labels, dtype=np.int64).copy()
    nbrs = [[] for _ in range(n)]
    for (a, b), wt in zip(E.tolist(), W.tolist()):
        if a != b:
            nbrs[a].append((b, wt))
            nbrs[b].append((a, wt))
    for _ in range(max_iter):
        changed = False
        for i in range(n):
            cost = U[i].copy()
            for j, wt in nbrs[i]:
                cost += w * wt
                cost[c[j]] -= w * wt
            best = int(np.argmin(cost))
            if cost[best] < cost[c[i]] - 1e-12:
                c[i] = best
                changed = True
        if not changed:
            break
    return c


def _all_energies(unaries, edges, weights, w):
    """Every labelling of a tiny graph and its energy (eq. 2.3): ``(labellings, energies)``."""
    U, E, W = _check_problem(unaries, edges, weights)
    n, L = U.shape
    if L**n > 200_000:
        raise ConfigError(f"{L}**{n} labellings is too many to enumerate")
    allc = np.array(list(itertools.product(range(L), repeat=n)), dtype=np.int64).reshape(-1, n)
    data = U[np.arange(n)[None, :], allc].sum(axis=1)
    smooth = ((allc[:, E[:, 0]] != allc[:, E[:, 1]]) * W[None, :]).sum(axis=1) if len(E) else 0.0
    return allc, data + w * smooth


def brute_force_labels(unaries, edges, weights, w: float) -> np.ndarray:
    """The exact minimiser of eq. 2.3 by enumerating all L**n labellings.

    Only for tiny graphs (``L**n <= 2e5``); ties go to the first labelling in
    lexicographic order.
    """
    allc, e = _all_energies(unaries, edges, weights, w)
    return allc[int(np.argmin(e))]


def crf_marginals(unaries, edges, weights, w: float, n_iter: int = 20, damping: float = 0.5,
                  init=None) -> np.ndarray:
    """Per-segment label marginals of the CRF of eq. 2.3, by mean-field inference.

    The CRF's Gibbs distribution is ``p(c) ~ exp(-E(c))`` with
    ``E(c) = sum_i U[i, c_i] + w sum_(i,j) W_ij [c_i != c_j]`` (eq. 2.3 with
    the pairwise term of eq. 2.4). Alpha-expansion finds its minimiser (the
    labels); this approximates its marginals ``Q_i(l) ~ p(c_i = l)`` with the
    fully factorised (mean-field) distribution, whose fixed point is

    ``Q_i(l) ~ exp(-U[i, l] + w sum_j W_ij Q_j(l))``

    (the Potts term ``[c_i != c_j] = 1 - [c_i = c_j]``, constants dropped).
    Starting from ``init`` (default ``softmax(-U)``, the SVM's
    probabilities), every segment is updated at once and the update is damped
    (``Q <- damping Q + (1 - damping) Q_new``) so it cannot oscillate.

    These are the probability maps of "All + CRF": a segment whose neighbours
    (across long shared boundaries of similar appearance and geometry) agree
    with its own best label grows more confident, one that disagrees with
    them less; with ``w = 0`` they equal the SVM's probabilities.

    Parameters
    ----------
    unaries : ndarray, shape (n, L)
        ``-log P`` (:func:`shmp.classify.unaries_from_proba`).
    edges : ndarray of int, shape (E, 2)
    weights : ndarray, shape (E,)
        :func:`pairwise_weights`.
    w : float
        The CRF weight (``>= 0``).
    n_iter : int, default 20
    damping : float in [0, 1), default 0.5
    init : ndarray, shape (n, L), optional
        Starting marginals (rows summing to one).

    Returns
    -------
    ndarray of float64, shape (n, L)
        Rows sum to one.

    References
    ----------
    .. [1] Thesis, section 2.5, eqs. 2.3 and 2.4.
    .. [2] D. Koller, N. Friedman. *Probabilistic Graphical Models*, MIT Press
       2009, section 11.5 (mean-field approximation).
    """
    U, E, W = _check_problem(unaries, edges, weights)
    if not (np.isfinite(w) and w >= 0):
        raise ConfigError(f"w must be a finite number >= 0, got {w!r}")
    if not (0 <= damping < 1):
        raise ConfigError(f"damping must lie in [0, 1), got {damping!r}")
    if not isinstance(n_iter, (int, np.integer)) or n_iter < 0:
        raise ConfigError(f"n_iter must be a non-negative integer, got {n_iter!r}")

    n, L = U.shape
    Q = softmax(-U, axis=1) if init is None else np.asarray(init, dtype=np.float64)
    if Q.shape != (n, L):
        raise ConfigError(f"init must have shape {(n, L)}, got {Q.shape}")
    if w == 0 or len(E) == 0:
        return Q

    A = coo_matrix((np.concatenate([W, W]) * float(w), (np.concatenate([E[:, 0], E[:, 1]]),
                                                        np.concatenate([E[:, 1], E[:, 0]]))), shape=(n, n)).tocsr()
    for _ in range(int(n_iter)):
        Q = damping * Q + (1.0 - damping) * softmax(-U + A @ Q, axis=1)
    return Q


def brute_force_marginals(unaries, edges, weights, w: float) -> np.ndarray:
    """The exact marginals of ``p(c) ~ exp(-E(c))`` (eq. 2.3) by enumeration.

    Only for tiny graphs (``L**n <= 2e5``); the reference of
    :func:`crf_marginals` in the tests.
    """
    allc, e = _all_energies(unaries, edges, weights, w)
    n, L = np.shape(unaries)
    p = np.exp(-(e - e.min()))
    p /= p.sum()
    out = np.zeros((n, L))
    for i in range(n):
        np.add.at(out[i], allc[:, i], p)
    return out
