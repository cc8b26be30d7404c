"""The per-test-set accumulator of the thesis's metrics.

:class:`Evaluation` scores each frame under a :class:`~shmp.evaluation.protocol.Protocol`
(F^w, R^w, Kendall tau, the pixel confusion matrix; the measures of
:mod:`shmp.evaluation.metrics`), pools them over a test set and writes the content of
``metrics.json``.
"""

from __future__ import annotations

import math

import numpy as np

from shmp.core.errors import ConfigError
from shmp.core.labels import AFFORDANCES, LABEL_NAMES, N_AFFORDANCES, N_CLASSES
from shmp.evaluation.metrics import (
    TAU_ITEMS,
    class_accuracy_from_confusion,
    confusion_matrix,
    pixel_kendall_tau,
    rank_weighted_fmeasure,
    weighted_fmeasure,
)
from shmp.evaluation.protocol import _check_frame_arrays, _window, get_protocol

__all__ = ["Evaluation"]

_METRICS = ("fw", "rw", "tau", "accuracy")


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return None if not math.isfinite(x) else x
    if isinstance(x, np.integer):
        return int(x)
    return x


def _nanmean(a) -> float:
    a = np.asarray(a, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else float("nan")


class Evaluation:
    """Accumulate the thesis's metrics over the frames of a test set.

    Parameters
    ----------
    protocol : Protocol or {'authors', 'full'}, default 'authors'
        How frames are cropped and resized before scoring.
    beta : float, default 1.0
        ``beta`` of F^w and R^w.
    rw_images : {'all', 'present'}, default 'all'
        Which images enter an affordance's mean R^w: every ranked test image
        (an image where the affordance has no rank-r pixels contributes 0 for
        that rank), or only images whose ground truth contains the
        affordance, as F^w.
    tau_items : {'ranked', 'all'}, default 'ranked'
        Which affordances Kendall tau ranks at a pixel: those the ground
        truth ranks there (a perfect order scores 1; pixels with a single
        ranked affordance are left out), or all seven
        (:func:`shmp.evaluation.metrics.kendall_tau`).
    no_affordance : bool, default False
        Also score the "no affordance" row of Table 4.1 (thesis section
        4.4.2), channel 0 of the probability maps against the pixels whose
        ground truth is label 0 (background and non-tool objects): ``fw``,
        the mean over images of ``weighted_fmeasure(P[..., 0], labels == 0)``;
        ``rw``, the same map scored by eq. 3.4 with those pixels at rank 1
        (the thesis does not say how it ranks "no affordance"; a single
        rank is our reading); ``tau`` is not defined there (no ranks) and
        left out. In :meth:`to_dict` as ``no_affordance``.

    Attributes
    ----------
    confusion_ : ndarray of int64, shape (8, 8)
        Pixel confusion matrix pooled over all frames (rows ground truth).
    n_frames_ : int
        Frames added.

    Notes
    -----
    Per affordance ``k`` (label id ``k``, ``k = 1..7``):

    - ``fw``: mean over images whose ground truth contains ``k`` of
      ``weighted_fmeasure(P[..., k], labels == k)`` (eq. 3.3);
    - ``rw``: mean over images of
      ``rank_weighted_fmeasure(P[..., k], ranks[..., k - 1])`` (eq. 3.4).
      The default ``rw_images='all'`` is our reading of the authors' code:
      Table 3.3 has ``R^w`` far below ``w_1 F^w`` for rare affordances
      (cut: 0.043 against 0.5 x 0.373), which only an average over all test
      images, most of which lack the affordance, explains;
    - ``tau``: Kendall tau-b between ``P[..., 1:]`` and the ranks
      (:func:`shmp.evaluation.metrics.pixel_kendall_tau` with ``tau_items``), averaged
      over the labelled pixels whose ground-truth label is ``k`` and where
      tau is defined (pixels of all images pooled); ``tau_all_pixels``
      pools every such labelled pixel;
    - ``accuracy``: the recall of class ``k`` from the pooled confusion
      matrix (chapter 2); ``class_accuracy`` is their mean over the
      affordances present (background excluded) and
      ``class_accuracy_with_background`` includes class 0.

    The ``mean`` entry averages each metric over the affordances that have
    a value. F^w values that are NaN (no ground truth) are skipped.

    References
    ----------
    .. [1] Thesis, sections 2.7 and 3.6.3 (eq. 3.3, 3.4), Tables 2.2 and 3.3.
    """

    def __init__(self, protocol="authors", beta: float = 1.0, rw_images: str = "all", tau_items: str = "ranked",
                 no_affordance: bool = False):
        self.protocol = get_protocol(protocol)
        beta = float(beta)
        if not (math.isfinite(beta) and beta > 0):
            raise ConfigError(f"beta must be a positive number, got {beta!r}")
        if rw_images not in ("all", "present"):
            raise ConfigError(f"rw_images must be 'all' or 'present', got {rw_images!r}")
        if tau_items not in TAU_ITEMS:
            raise ConfigError(f"tau_items must be one of {list(TAU_ITEMS)}, got {tau_items!r}")
        self.beta = beta
        self.rw_images = rw_images
        self.tau_items = tau_items
        self.no_affordance = bool(no_affordance)
        self._none: list[tuple[float, float]] = []
        self.confusion_ = np.zeros((N_CLASSES, N_CLASSES), dtype=np.int64)
        self.n_frames_ = 0
        self._rows: list[dict] = []
        self._tau_sum = np.zeros(N_CLASSES, dtype=np.float64)  # by GT label id
        self._tau_n = np.zeros(N_CLASSES, dtype=np.int64)

    # ---------------------------------------------------------------- adding
    def add(self, pred_labels, prob_maps, gt_labels, gt_ranks=None, tool=None, category=None,
            region=None) -> dict:
        """Score one frame and add it to the totals.

        Parameters
        ----------
        pred_labels : ndarray of int, shape (H, W)
            Predicted label ids (after the CRF, or the arg-max of the SVM).
        prob_maps : ndarray of float, shape (H, W, 8), or None
            Predicted probability per label id; without them only the class
            accuracy is scored.
        gt_labels : ndarray of int, shape (H, W)
            Ground-truth label ids.
        gt_ranks : ndarray of int, shape (H, W, 7), or None
            Ground-truth ranks; without them R^w and tau are not scored.
        tool, category : str, optional
            Recorded with the frame's row (for per-tool breakdowns).
        region : str, optional
            What the detector labelled (``Prediction.region``:
            ``"support-plane"`` or ``"whole-frame"``), recorded with the row.

        Returns
        -------
        dict
            The frame's row: ``fw`` and ``rw`` (7 values each, NaN where not
            scored), its own class ``accuracy``, ``tau`` (mean over its
            labelled pixels), ``shape`` after the protocol, and
            ``background_fp``, the pixels labelled an affordance where the
            ground truth is background (what the background costs, in the
            protocol's window).
        """
        prob_maps, gt_labels, gt_ranks, pred_labels = _check_frame_arrays(prob_maps, gt_labels, gt_ranks,
                                                                          pred_labels)
        w = _window(self.protocol, gt_labels)
        probs = w.probs(prob_maps)
        gt = w.labels(gt_labels)
        ranks = w.labels(gt_ranks)
        pred = w.labels(pred_labels)

        cm = confusion_matrix(pred, gt, N_CLASSES)
        fw = np.full(N_AFFORDANCES, np.nan)
        rw = np.full(N_AFFORDANCES, np.nan)
        tau_frame = float("nan")
        present = np.array([(gt == k).any() for k in range(1, N_CLASSES)])
        if probs is not None:
            for i, k in enumerate(range(1, N_CLASSES)):
                if present[i]:
                    fw[i] = weighted_fmeasure(probs[..., k], gt == k, beta=self.beta)
                if ranks is not None and (present[i] or self.rw_images == "all"):
                    rw[i] = rank_weighted_fmeasure(probs[..., k], ranks[..., i], beta=self.beta)
            if self.no_affordance and (gt == 0).any():
                bg = gt == 0
                self._none.append((weighted_fmeasure(probs[..., 0], bg, beta=self.beta),
                                   rank_weighted_fmeasure(probs[..., 0], bg.astype(np.uint8), beta=self.beta)))
            if ranks is not None:
                taus, mask = pixel_kendall_tau(probs[..., 1:], ranks, items=self.tau_items)
                ok = np.isfinite(taus)
                lab = gt[mask]
                self._tau_sum += np.bincount(lab[ok], weights=taus[ok], minlength=N_CLASSES)
                self._tau_n += np.bincount(lab[ok], minlength=N_CLASSES)
                tau_frame = float(taus[ok].mean()) if ok.any() else float("nan")

        self.confusion_ += cm
        self.n_frames_ += 1
        row = {
            "tool": tool,
            "category": category,
            "shape": tuple(int(s) for s in gt.shape),
            "fw": fw,
            "rw": rw,
            "tau": tau_frame,
            "accuracy": class_accuracy_from_confusion(cm),
            "present": present,
            "background_fp": int(cm[0, 1:].sum()),
            "region": region,
        }
        self._rows.append(row)
        return row

    def add_frame(self, frame, pred_labels, prob_maps=None) -> dict:
        """:meth:`add` for a :class:`shmp.io.Frame` with ground truth."""
        if frame.labels is None:
            where = "" if frame.id is None else f" of {frame.id.tool} (frame {frame.id.frame})"
            raise ConfigError(f"the frame{where} has no ground-truth labels to evaluate against")
        tool = None if frame.id is None else frame.id.tool
        category = None if frame.id is None else frame.id.category
        return self.add(pred_labels, prob_maps, frame.labels, frame.ranks, tool=tool, category=category)

    def merge(self, other: "Evaluation") -> "Evaluation":
        """Add the frames of another evaluation (same protocol and beta) to this one."""
        if not isinstance(other, Evaluation):
            raise ConfigError(f"can only merge an Evaluation, got {type(other).__name__}")
        if (other.protocol != self.protocol or other.beta != self.beta or other.rw_images != self.rw_images
                or other.tau_items != self.tau_items or other.no_affordance != self.no_affordance):
            raise ConfigError("cannot merge evaluations with different protocol, beta, rw_images or tau_items")
        self.confusion_ += other.confusion_
        self.n_frames_ += other.n_frames_
        self._rows.extend(other._rows)
        self._none.extend(other._none)
        self._tau_sum += other._tau_sum
        self._tau_n += other._tau_n
        return self

    # --------------------------------------------------------------- results
    def per_affordance(self) -> dict[str, dict[str, float]]:
        """``{affordance: {'fw', 'rw', 'tau', 'accuracy', 'n_images', 'n_pixels'}}``."""
        fw = np.array([r["fw"] for r in self._rows]).reshape(-1, N_AFFORDANCES)
        rw = np.array([r["rw"] for r in self._rows]).reshape(-1, N_AFFORDANCES)
        support = self.confusion_.sum(axis=1)
        diag = np.diag(self.confusion_)
        out = {}
        for i, name in enumerate(AFFORDANCES):
            k = i + 1
            out[name] = {
                "fw": _nanmean(fw[:, i]),
                "rw": _nanmean(rw[:, i]),
                "tau": float(self._tau_sum[k] / self._tau_n[k]) if self._tau_n[k] else float("nan"),
                "accuracy": float(diag[k] / support[k]) if support[k] else float("nan"),
                "n_images": int(np.isfinite(fw[:, i]).sum()),
                "n_pixels": int(support[k]),
            }
        return out

    def summary(self) -> dict[str, float]:
        """The ``mean`` over affordances of each metric, plus the pooled scores."""
        per = self.per_affordance()
        mean = {m: _nanmean([per[a][m] for a in AFFORDANCES]) for m in _METRICS}
        n_tau = int(self._tau_n.sum())
        mean.update({
            "class_accuracy": class_accuracy_from_confusion(self.confusion_),
            "class_accuracy_with_background": class_accuracy_from_confusion(self.confusion_,
                                                                            include_background=True),
            "tau_all_pixels": float(self._tau_sum.sum() / n_tau) if n_tau else float("nan"),
        })
        return mean

    def rows(self) -> list[dict]:
        """One flat dict per frame (for CSV): tool, category, fw_<aff>, rw_<aff>, tau, accuracy, background_fp
        and, where recorded, region."""
        out = []
        for r in self._rows:
            d = {"tool": r["tool"], "category": r["category"], "height": r["shape"][0], "width": r["shape"][1]}
            for i, name in enumerate(AFFORDANCES):
                d[f"fw_{name}"] = float(r["fw"][i])
            for i, name in enumerate(AFFORDANCES):
                d[f"rw_{name}"] = float(r["rw"][i])
            d["tau"] = r["tau"]
            d["accuracy"] = r["accuracy"]
            d["background_fp"] = r.get("background_fp")
            if r.get("region") is not None:
                d["region"] = r["region"]
            out.append(d)
        return out

    def to_dict(self) -> dict:
        """JSON-ready results (NaN written as ``null``): the content of ``metrics.json``.

        Keys: ``protocol``, ``beta``, ``rw_images``, ``tau_items``, ``n_frames``,
        ``affordances`` (per affordance: ``fw``, ``rw``, ``tau``,
        ``accuracy``, ``n_images``, ``n_pixels``), ``mean`` (same metrics
        averaged over affordances, plus ``class_accuracy``,
        ``class_accuracy_with_background`` and ``tau_all_pixels``),
        ``labels`` (names by id) and ``confusion`` (pooled pixel counts, rows
        ground truth).
        """
        out = {
            "protocol": self.protocol.name,
            "beta": self.beta,
            "rw_images": self.rw_images,
            "tau_items": self.tau_items,
            "n_frames": self.n_frames_,
            "affordances": self.per_affordance(),
            "mean": self.summary(),
            "labels": list(LABEL_NAMES),
            "confusion": self.confusion_.tolist(),
        }
        if self.no_affordance:
            v = np.array(self._none, dtype=float).reshape(-1, 2)
            out["no_affordance"] = {"fw": _nanmean(v[:, 0]), "rw": _nanmean(v[:, 1]), "tau": float("nan"),
                                    "n_images": int(len(v))}
        return _nan_to_none(out)

    def __repr__(self) -> str:
        return (f"Evaluation(protocol={self.protocol.name!r}, beta={self.beta}, "
                f"rw_images={self.rw_images!r}, tau_items={self.tau_items!r}, n_frames={self.n_frames_})")
