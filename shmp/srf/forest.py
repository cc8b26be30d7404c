"""The structured random forest affordance detector (thesis section 3.4).

:class:`SRFDetector` follows scikit-learn: ``__init__`` stores parameters,
``fit(frames)`` samples patches of the labelled frames (bounded memory:
``patches_per_frame``, at most ``max_patches`` in all), computes their
features (:mod:`shmp.srf.features`) and grows the trees
(:func:`shmp.srf.tree.grow_tree`) in threads; ``predict_proba(frame)``
returns HxWx8 float32 probabilities like :meth:`shmp.model.SHMP.predict_proba`
by averaging the leaf patches of every tree over densely overlapping patch
positions (Fig. 3.1 (D)).
"""

from __future__ import annotations

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError, DataError, FrameError
from shmp.core.labels import N_AFFORDANCES, N_CLASSES
from shmp.core.params import check_params, is_int, is_number
from shmp.core.runtime import numba_threads
from shmp.geometry import backproject, clean_depth, surface_normals
from shmp.io.dataset import data_manifest
from shmp.io.frame import Frame
from shmp.model.prediction import Prediction
from shmp.srf import _kernels as _k
from shmp.srf.features import (
    SRF_CHANNELS,
    feature_table,
    frame_cells,
    label_cells,
    resolve_srf_kinds,
)
from shmp.srf.file import read_srf, write_srf
from shmp.srf.tree import grow_tree

__all__ = ["MODES", "SRFDetector"]

#: ``multilabel``: one forest whose label patches hold all eight classes;
#: ``per_affordance``: one forest per affordance on binary patches (the thesis's).
MODES = ("multilabel", "per_affordance")


def _as_sequence(frames):
    if hasattr(frames, "__len__") and hasattr(frames, "__getitem__"):
        return frames
    return list(frames)




class SRFDetector(BaseEstimator):
    """Structured random forest for per-pixel tool-part affordances (thesis section 3.4).

    Parameters
    ----------
    features : str or sequence of str, default "all"
        Kinds of section 3.3 (``"depth"``, ``"normal"``, ``"curvature"``,
        ``"sicv"``; ``"all"`` is the four): the ablations of Table 3.5.
    n_trees : int, default 8
        K, trees per forest (thesis: 8).
    max_depth : int, default 64
        D_t (thesis: 64).
    patch_size : int, default 16
        N, the side of the feature and label patches in pixels (thesis: 16);
        a multiple of ``shrink * grid``.
    shrink : int, default 2
        Pixels per cell side: channels and labels are averaged over cells,
        leaves store patches of ``patch_size / shrink`` cells.
    grid : int, default 4
        Grid cells per patch side of the pairwise-difference features.
    n_labels : int, default 10
        |L|, k-means centres of the structured-label mapping Pi (thesis: 10).
    mode : {"multilabel", "per_affordance"}, default "multilabel"
        One forest on 8-class label patches, or, as the thesis, one forest
        of ``n_trees`` trees per affordance on binary patches (7 times the
        trees; its channel 0 is the probability that no affordance is
        present, ``prod(1 - p_a)``, and the eight maps are normalised).
        On the tiny synthetic data the multi-label forest scored as well on
        F^w at a seventh of the cost (figures in :mod:`shmp.srf`).
    min_samples_leaf : int, default 8
        A split leaves at least this many patches on each side.
    max_features : "sqrt", int or float, default "sqrt"
        Feature dimensions drawn at random for every split: ``sqrt(d)``, a
        number, or a fraction of ``d``.
    patches_per_frame : int, default 256
        Training patches drawn from each frame (times its ``frame_weight``).
    positive_fraction : float, default 0.5
        Share of them centred on an affordance pixel (the rest anywhere).
    max_patches : int, default 60000
        At most this many training patches in all (fewer per frame when
        there are many frames); the feature matrix is ``d * max_patches``
        float32 (about 570 MB at the defaults).
    sample_fraction : float, default 0.7
        Each tree grows on this random share of the patches (drawn without
        replacement), which with the random feature subsets decorrelates the
        trees.
    pi_samples : int, default 256
        Label patches of a node that the k-means of Pi runs on.
    stride : int, default 4
        Pixels between patch positions at inference; a multiple of
        ``shrink`` and at most ``patch_size / 2``.
    n_jobs : int, default 1
        Threads growing trees and numba threads at inference (-1: all).
    progress : bool, default False
        A tqdm bar over the trees.
    random_state : int or None, default 0
        The same frames and seed give the same trees, whatever ``n_jobs``.

    Attributes
    ----------
    kinds_ : tuple of str
    n_channels_ : int
        Feature channels (:data:`shmp.srf.features.SRF_CHANNELS`).
    feature_table_ : ndarray of int32, shape (d, 6)
    trees_ : list of Tree
    tree_channels_ : ndarray of int32, shape (n_all_trees, Ct)
        Output channel of each leaf channel of every tree.
    n_patches_ : int
        Training patches drawn.
    data_manifest_ : dict

    References
    ----------
    Thesis section 3.4 (eq. 3.2, Fig. 3.1) and 3.3 (the features);
    P. Dollar and C. L. Zitnick, "Structured forests for fast edge
    detection", ICCV 2013 (the mapping Pi, the patch features).
    """

    def __init__(self, features="all", n_trees: int = 8, max_depth: int = 64, patch_size: int = 16,
                 shrink: int = 2, grid: int = 4, n_labels: int = 10, mode: str = "multilabel",
                 min_samples_leaf: int = 8, max_features="sqrt", patches_per_frame: int = 256,
                 positive_fraction: float = 0.5, max_patches: int = 60000, sample_fraction: float = 0.7,
                 pi_samples: int = 256, stride: int = 4, n_jobs: int = 1, progress: bool = False,
                 random_state=0):
        self.features = features
        self.n_trees = n_trees
        self.max_depth = max_depth
        self.patch_size = patch_size
        self.shrink = shrink
        self.grid = grid
        self.n_labels = n_labels
        self.mode = mode
        self.min_samples_leaf = min_samples_leaf
        self.max_features = max_features
        self.patches_per_frame = patches_per_frame
        self.positive_fraction = positive_fraction
        self.max_patches = max_patches
        self.sample_fraction = sample_fraction
        self.pi_samples = pi_samples
        self.stride = stride
        self.n_jobs = n_jobs
        self.progress = progress
        self.random_state = random_state

    # SHMP's attributes that ``shmp predict`` reads: an SRF has no CRF
    crf = False
    crf_weight_ = 0.0

    # ---------------------------------------------------------------- params
    def _validate(self):
        """Check the parameters (:class:`ConfigError` naming the bad one); the kinds."""
        kinds = resolve_srf_kinds(self.features)
        ps, s, g = self.patch_size, self.shrink, self.grid
        mf = self.max_features
        checks = [
            ("n_trees", is_int(self.n_trees, 1), "an int >= 1"),
            ("max_depth", is_int(self.max_depth, 0), "an int >= 0"),
            ("shrink", is_int(s, 1), "an int >= 1"),
            ("grid", is_int(g, 1), "an int >= 1"),
            ("patch_size", is_int(ps, 2) and is_int(s, 1) and is_int(g, 1) and ps % (s * g) == 0,
             "an int >= 2, a multiple of shrink * grid"),
            ("n_labels", is_int(self.n_labels, 2), "an int >= 2"),
            ("mode", self.mode in MODES, f"one of {MODES}"),
            ("min_samples_leaf", is_int(self.min_samples_leaf, 1), "an int >= 1"),
            ("max_features", mf == "sqrt" or is_int(mf, 1) or (is_number(mf) and 0 < mf <= 1),
             "'sqrt', an int >= 1 or a fraction in (0, 1]"),
            ("patches_per_frame", is_int(self.patches_per_frame, 1), "an int >= 1"),
            ("positive_fraction", is_number(self.positive_fraction) and 0 <= self.positive_fraction <= 1,
             "a number in [0, 1]"),
            ("max_patches", is_int(self.max_patches, 1), "an int >= 1"),
            ("sample_fraction", is_number(self.sample_fraction) and 0 < self.sample_fraction <= 1,
             "a number in (0, 1]"),
            ("pi_samples", is_int(self.pi_samples, 2), "an int >= 2"),
            ("stride", is_int(self.stride, 1) and is_int(s, 1) and is_int(ps, 2) and self.stride % s == 0
             and self.stride <= ps // 2, "a multiple of shrink, at most patch_size / 2"),
            ("n_jobs", is_int(self.n_jobs) and self.n_jobs != 0, "a non-zero int"),
        ]
        check_params(self, checks)
        return kinds

    def _cells(self) -> int:
        return self.patch_size // self.shrink

    def _n_max_features(self, d: int) -> int:
        mf = self.max_features
        if mf == "sqrt":
            return max(1, round(float(np.sqrt(d))))
        if isinstance(mf, (float, np.floating)) and mf <= 1:
            return max(1, round(float(mf) * d))
        return min(int(mf), d)

    # --------------------------------------------------------------- training
    def _sample_positions(self, lab_cells, shape, count, rng):
        """Top-left cells (padded) of ``count`` training patches of one frame."""
        hc, wc = shape
        r = self._cells() // 2
        centre = lab_cells[1:, r:r + hc, r:r + wc].sum(axis=0) > 0  # an affordance pixel in the centre cell
        pos = np.flatnonzero(centre.ravel())
        count = min(count, hc * wc)
        n_pos = min(len(pos), round(count * float(self.positive_fraction)))
        chosen = rng.choice(pos, n_pos, replace=False) if n_pos else np.empty(0, dtype=np.int64)
        rest = np.setdiff1d(np.arange(hc * wc), chosen, assume_unique=False)
        chosen = np.concatenate([chosen, rng.choice(rest, count - n_pos, replace=False)])
        chosen = np.sort(chosen)
        return (chosen // wc).astype(np.int64), (chosen % wc).astype(np.int64)

    def fit(self, frames, y=None, *, frame_weight=None, manifest: dict | None = None):
        """Sample patches of labelled frames and grow the forest(s).

        Parameters
        ----------
        frames : sequence of Frame
            E.g. the training side of :meth:`shmp.io.UMDDataset.split` or a
            :class:`~shmp.io.MultiDataset`; every frame needs labels.
        y : None
            Ignored (labels come with the frames).
        frame_weight : array-like of float, shape (n_frames,), optional
            Multiplies the number of patches drawn from each frame.
        manifest : dict, optional
            Extra data description stored in the model file.

        Returns
        -------
        self

        Raises
        ------
        ConfigError
            A bad parameter or ``frame_weight``.
        DataError
            No frames, a frame without labels, or no affordance pixel in any frame.
        """

        kinds = self._validate()
        frames = _as_sequence(frames)
        nf = len(frames)
        if nf == 0:
            raise DataError(None, "no training frames")
        if frame_weight is None:
            fw = np.ones(nf)
        else:
            fw = np.asarray(frame_weight, dtype=np.float64).ravel()
            if fw.shape != (nf,) or not np.all(np.isfinite(fw)) or np.any(fw < 0):
                raise ConfigError(f"frame_weight must be {nf} finite numbers >= 0, got shape {fw.shape}")
        rng = check_random_state(self.random_state)
        seed = int(rng.randint(2**31 - 1))
        gen = np.random.default_rng(seed)
        n = self._cells()
        ch = sum(SRF_CHANNELS[k] for k in kinds)
        ftab = feature_table(ch, n, self.grid)
        d = len(ftab)
        per = np.maximum(1, np.round(self.patches_per_frame * fw / max(fw.mean(), 1e-12))).astype(np.int64)
        per = np.where(fw > 0, per, 0)
        if per.sum() > self.max_patches:
            per = np.floor(per * (self.max_patches / per.sum())).astype(np.int64)
        cap = int(per.sum())
        XT = np.empty((d, cap), dtype=np.float32)
        Y = np.empty((cap, N_CLASSES, n, n), dtype=np.uint8)
        col, labelled = 0, 0
        for i in range(nf):
            frame = frames[i]
            if not isinstance(frame, Frame):
                raise DataError(None, f"training item {i} is a {type(frame).__name__}, not a shmp.io.Frame")
            if frame.labels is None:
                raise DataError(None, f"frame {frame.name} has no ground-truth labels")
            labelled += int(np.count_nonzero(frame.labels))
            if per[i] == 0:
                continue
            pooled, grid, shape = frame_cells(frame, kinds, self.patch_size, self.shrink, self.grid)
            lab = label_cells(frame.labels, self.shrink, n)
            ys, xs = self._sample_positions(lab, shape, int(per[i]), gen)
            m = len(ys)
            _k.patch_features_nb(pooled, grid, ftab, ys, xs, XT, col)
            for a in range(m):
                Y[col + a] = lab[:, ys[a]:ys[a] + n, xs[a]:xs[a] + n]
            col += m
        if labelled == 0:
            raise DataError(None, f"every pixel of the {nf} training frame(s) is background: no affordance to learn")
        XT, Y = np.ascontiguousarray(XT[:, :col]), Y[:col]
        self.kinds_ = kinds
        self.n_channels_ = ch
        self.feature_table_ = ftab
        self.n_patches_ = int(col)
        self.trees_, self.tree_channels_ = self._grow(XT, Y, gen)
        base = data_manifest(frames)
        base.update(manifest or {})
        self.data_manifest_ = base
        return self

    def _targets(self):
        """Per forest: the label channels its patches hold (and Pi clusters)."""
        if self.mode == "multilabel":
            return [np.arange(N_CLASSES)]
        return [np.array([a]) for a in range(1, N_AFFORDANCES + 1)]

    def _grow(self, XT, Y, gen):
        n = self._cells()
        q = max(1, n // 2)  # Pi compares label patches on a coarse q x q grid
        nrows = XT.shape[1]
        take = max(1, round(float(self.sample_fraction) * nrows))
        jobs, channels = [], []
        for target in self._targets():
            Yt = np.ascontiguousarray(Y[:, target])
            pi_ch = target[target > 0] if len(target) > 1 else target  # multilabel: the 7 affordances
            Zt = _coarse(Y[:, pi_ch], q)
            for _ in range(int(self.n_trees)):
                tseed = int(gen.integers(2**63 - 1))
                rows = np.sort(gen.choice(nrows, take, replace=False))
                jobs.append((Yt, Zt, rows, tseed))
                channels.append(target)
        mf = self._n_max_features(XT.shape[0])

        def one(Yt, Zt, rows, tseed):
            return grow_tree(XT, Yt, Zt, rows, np.random.default_rng(tseed), max_depth=int(self.max_depth),
                             min_samples_leaf=int(self.min_samples_leaf), max_features=mf,
                             n_labels=int(self.n_labels), pi_samples=int(self.pi_samples),
                             cell_pixels=int(self.shrink) ** 2)

        n_jobs = None if self.n_jobs == 1 else int(self.n_jobs)
        bar = tqdm(total=len(jobs), desc="grow SRF trees", unit="tree", disable=not self.progress)
        trees = []
        for t in Parallel(n_jobs=n_jobs, prefer="threads", return_as="generator")(delayed(one)(*j) for j in jobs):
            trees.append(t)
            bar.update(1)
        bar.close()
        return trees, np.ascontiguousarray(channels, dtype=np.int32)

    # -------------------------------------------------------------- inference
    def _flat(self):
        """The trees as the flat arrays of :mod:`shmp.srf._kernels` (cached)."""
        cache = getattr(self, "_flat_cache", None)
        if cache is not None and cache[0] is self.trees_:
            return cache[1]
        feats, thrs, childs, leaves, roots = [], [], [], [], []
        n0 = l0 = 0
        for t in self.trees_:
            roots.append(n0)
            feats.append(t.feature)
            thrs.append(t.threshold)
            childs.append(np.where(t.feature >= 0, t.child + n0, t.child + l0).astype(np.int32))
            leaves.append(t.leaves)
            n0 += t.n_nodes
            l0 += len(t.leaves)
        leaves = np.ascontiguousarray(np.concatenate(leaves), np.float32)
        active = np.ascontiguousarray((leaves != 0).any(axis=(2, 3)), dtype=np.uint8)
        flat = (np.concatenate(feats).astype(np.int32), np.concatenate(thrs).astype(np.float32),
                np.concatenate(childs).astype(np.int32), leaves, np.asarray(roots, dtype=np.int32), active)
        self._flat_cache = (self.trees_, flat)
        return flat

    def _check_frame(self, frame):
        check_is_fitted(self, "trees_")
        if not isinstance(frame, Frame):
            raise FrameError(None, f"SRFDetector needs a shmp.io.Frame, got {type(frame).__name__}")
        h, w = frame.shape
        if h < 1 or w < 1:
            raise FrameError(frame.name, f"empty frame ({w}x{h})")

    def _proba_from_cells(self, pooled, grid, shape, out_shape):
        n = self._cells()
        hc, wc = shape
        sc = self.stride // self.shrink
        ys = np.arange(0, hc, sc, dtype=np.int64)
        xs = np.arange(0, wc, sc, dtype=np.int64)
        feature, threshold, child, leaves, roots, active = self._flat()
        multi = self.mode == "multilabel"
        with numba_threads(None if self.n_jobs == -1 else int(self.n_jobs)):
            acc = _k.predict_dense_nb(pooled, grid, self.feature_table_, feature, threshold, child, roots, leaves,
                                      self.tree_channels_, ys, xs, N_CLASSES, int(min(8, len(ys))), active,
                                      0 if multi else -1)
        r = n // 2
        cov_y = np.zeros(pooled.shape[1])
        cov_x = np.zeros(pooled.shape[2])
        for i in ys:
            cov_y[i:i + n] += 1
        for j in xs:
            cov_x[j:j + n] += 1
        cov = np.outer(cov_y[r:r + hc], cov_x[r:r + wc]) * int(self.n_trees)
        mean = acc[:, r:r + hc, r:r + wc] / cov[None]
        P = mean.copy()
        if multi:  # a leaf's classes sum to 1 in every cell: background is the rest
            P[0] = np.clip(1.0 - mean[1:].sum(axis=0), 0.0, 1.0)
        else:
            P[0] = np.prod(1.0 - np.clip(mean[1:], 0.0, 1.0), axis=0)
        P = np.clip(P, 0.0, None).transpose(1, 2, 0)
        s = int(self.shrink)
        P = np.repeat(np.repeat(P, s, axis=0), s, axis=1)[:out_shape[0], :out_shape[1]]
        tot = P.sum(axis=2, keepdims=True)
        P = np.where(tot > 0, P / np.where(tot > 0, tot, 1.0), np.float32(1.0 / N_CLASSES))
        return np.ascontiguousarray(P, dtype=np.float32)

    def predict_proba(self, frame: Frame, *, points=None, normals=None) -> np.ndarray:
        """Probability maps, float32 HxWx8 summing to 1 (channel 0 background, 1..7 the affordances).

        Every ``stride`` pixels, the patch centred there goes down every tree;
        each pixel's probabilities are the mean of the leaf patches of all
        trees and positions covering it (section 3.4, Fig. 3.1 (D)).
        ``points`` / ``normals`` are passed to
        :func:`shmp.geometry.raw_feature_maps` (precomputed geometry).

        Raises
        ------
        FrameError
            ``frame`` is not a :class:`~shmp.io.Frame`.
        sklearn.exceptions.NotFittedError
            Before :meth:`fit`.
        """
        self._check_frame(frame)
        pooled, grid, shape = frame_cells(frame, self.kinds_, self.patch_size, self.shrink, self.grid,
                                          points=points, normals=normals)
        return self._proba_from_cells(pooled, grid, shape, frame.shape)

    def predict(self, frame: Frame) -> np.ndarray:
        """Pixel labels (uint8 HxW, 0..7): the most probable class of :meth:`predict_proba`."""
        return np.argmax(self.predict_proba(frame), axis=2).astype(np.uint8)

    def predict_frame(self, frame: Frame):
        """Labels, probabilities and 3D points of one frame, as :meth:`shmp.model.SHMP.predict_frame`.

        The :class:`~shmp.model.Prediction` has one "segment" (the SRF has
        no superpixels): ``segments`` all 0, ``segment_labels`` and
        ``segment_proba`` the frame's majority label and mean probabilities.
        """

        self._check_frame(frame)
        filled, _ = clean_depth(frame.depth)
        points = backproject(filled, frame.intrinsics)
        normals = surface_normals(points)
        P = self.predict_proba(frame, points=points, normals=normals)
        labels = np.argmax(P, axis=2).astype(np.uint8)
        seg_p = P.reshape(-1, N_CLASSES).mean(axis=0, dtype=np.float64)[None]
        seg_l = np.array([int(np.bincount(labels.ravel(), minlength=N_CLASSES).argmax())], dtype=np.int64)
        return Prediction(labels, P, np.zeros(frame.shape, dtype=np.int32), seg_l, seg_p,
                          np.asarray(points, dtype=np.float32), np.asarray(normals, dtype=np.float32))

    def predict_parts(self, frame: Frame, min_pixels: int = 20, prediction=None):
        """Parts a robot can act on (:meth:`Prediction.parts <shmp.model.Prediction.parts>`)."""
        pred = self.predict_frame(frame) if prediction is None else prediction
        return pred.parts(frame.intrinsics, min_pixels)

    # ------------------------------------------------------------ model files
    def save(self, path) -> str:
        """Write the fitted forest to a no-pickle model file; its SHA-256 content hash (:mod:`shmp.srf.file`)."""

        check_is_fitted(self, "trees_")
        return write_srf(self, path)

    @classmethod
    def load(cls, path) -> SRFDetector:
        """Read a model file written by :meth:`save` (verified, no pickle; :class:`ModelFileError` otherwise)."""

        return read_srf(cls, path)


def _coarse(Y, q: int) -> np.ndarray:
    """Label patches (m, C, n, n) uint8 -> (m, C * q * q) float32 cell means on a q x q grid."""
    m, c, n, _ = Y.shape
    b = n // q
    Z = Y.reshape(m, c, q, b, q, b).mean(axis=(3, 5), dtype=np.float32)
    return np.ascontiguousarray(Z.reshape(m, -1))
