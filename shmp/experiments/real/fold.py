"""One fold of the real-data benchmark: its training frames, its models, and the scores of its held-out frames.

For a training set (a mode) and a group of held-out tools, :func:`make_fold`
picks the frames the models train on, :func:`run_shmp_fold` trains (or
reuses) the S-HMP SVM and scores the held-out real frames with "All" and
"All + CRF", and :func:`run_srf_fold` does the same with the SRF.
:class:`ModeScores` gathers the scores of every fold of one mode.
"""

from __future__ import annotations

import copy
import dataclasses
import time

import numpy as np

from shmp.core.labels import N_CLASSES
from shmp.evaluation import Evaluation, bootstrap_intervals
from shmp.experiments.config import ModelSpec
from shmp.experiments.real.data import FrameList, RealData
from shmp.experiments.real.settings import NESTED_MODES, RECAL_MODES, SRF_NAME, RealSettings
from shmp.experiments.runner import train_detector
from shmp.model import SHMP

__all__ = ["Fold", "ModeScores", "Reliability", "SRFTimes", "align_moments", "make_fold", "run_shmp_fold",
           "run_srf_fold", "srf_spec"]

#: Edges of the confidence bins of the reliability diagram.
RELIABILITY_BINS = np.linspace(0, 1, 11)


class Reliability:
    """Pixel NLL of the ground-truth label and reliability-diagram sums over frames.

    Parameters
    ----------
    bins : sequence of float
        Edges of the confidence bins.
    """

    def __init__(self, bins):
        self.bins = np.asarray(bins)
        nb = len(self.bins) - 1
        self.nll, self.pixels = 0.0, 0
        self.count, self.correct, self.conf = np.zeros(nb), np.zeros(nb), np.zeros(nb)

    def add(self, proba_seg, segments, gt):
        """Add a frame's per-superpixel probabilities (``proba_seg[segments]`` gives its pixels)."""
        self.add_pixels(proba_seg[segments], gt)

    def add_pixels(self, proba, gt):
        """Add a frame's HxWx8 probability maps (pixels, as the SRF gives them)."""
        p = np.asarray(proba).reshape(-1, N_CLASSES)
        g = np.asarray(gt).ravel().astype(np.int64)
        self.nll += float(-np.log(np.maximum(p[np.arange(len(g)), g], 1e-6)).sum())
        self.pixels += len(g)
        conf = p.max(axis=1)
        idx = np.clip(np.digitize(conf, self.bins) - 1, 0, len(self.bins) - 2)
        nb = len(self.bins) - 1
        self.count += np.bincount(idx, minlength=nb)
        self.correct += np.bincount(idx, weights=p.argmax(axis=1) == g, minlength=nb)
        self.conf += np.bincount(idx, weights=conf, minlength=nb)

    def to_dict(self) -> dict:
        """NLL per pixel, and per bin its edges, pixel count, accuracy and mean confidence."""
        n = np.maximum(self.count, 1)
        return {"nll_per_pixel": self.nll / max(self.pixels, 1), "bins": self.bins.tolist(),
                "count": self.count.tolist(), "accuracy": (self.correct / n).tolist(),
                "confidence": (self.conf / n).tolist()}


class ModeScores:
    """The scores of one training set's models over all folds: whole frames, the authors' protocol, calibration.

    Parameters
    ----------
    names : sequence of str
        The scored models.
    """

    def __init__(self, names):
        self.full = {n: Evaluation("full") for n in names}
        # the authors' protocol too: Table 3.3's figures were scored that way (cropped to the labels' box)
        self.authors = {n: Evaluation("authors") for n in names}
        # the one-hot maps of the labels, as AffordanceNet, AffContext and AffNet-DR are scored
        self.one_hot = {n: (Evaluation("full"), Evaluation("authors")) for n in names}
        self.calib = {n: Reliability(RELIABILITY_BINS) for n in names}

    def add(self, name, labels, proba, gt, ranks, record, region=None):
        """Score one frame's prediction of model ``name`` under both protocols, its probability maps and the
        one-hot maps of its labels (not its calibration); ``region``: what the model labelled
        (``Prediction.region``), kept with the frame's rows."""
        for ev in (self.full[name], self.authors[name]):
            ev.add(labels, proba, gt, ranks, tool=record.tool, category=record.category, region=region)
        hot = np.eye(N_CLASSES, dtype=np.float32)[np.asarray(labels, dtype=np.intp)]
        for ev in self.one_hot[name]:
            ev.add(labels, hot, gt, ranks, tool=record.tool, category=record.category, region=region)

    def to_dict(self, name, srf_fit: float) -> dict:
        """Model ``name``'s entry of ``metrics.json``: its scores, calibration and per-frame rows.

        ``srf_fit`` (seconds) is the SRF's training time over the folds, given as its ``fit_seconds``.
        """
        d = self.full[name].to_dict()
        d["calibration"] = self.calib[name].to_dict()
        d["authors_protocol"] = self.authors[name].to_dict()
        # how far each affordance's figure would move on another draw of tools (one frame per tool)
        d["bootstrap"] = bootstrap_intervals(self.full[name].rows(), seed=0)
        d["authors_protocol"]["bootstrap"] = bootstrap_intervals(self.authors[name].rows(), seed=0)
        full, authors = (ev.to_dict() for ev in self.one_hot[name])
        d["one_hot"] = {"mean": full["mean"], "affordances": full["affordances"],
                        "authors_protocol": {"mean": authors["mean"], "affordances": authors["affordances"]}}
        # each scored frame's own figures (NaN where its ground truth lacks the affordance): the mean of
        # an affordance rests on the few frames that have it
        d["frames"] = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()}
                       for row in self.full[name].rows()]
        if name == SRF_NAME:
            d["fit_seconds"] = round(srf_fit, 1)
        return d


@dataclasses.dataclass
class SRFTimes:
    """The SRF's training and prediction seconds, and the frames and pixels it predicted, over the run."""

    fit: float = 0.0
    predict: float = 0.0
    frames: int = 0
    pixels: int = 0


@dataclasses.dataclass
class Fold:
    """The frames of one fold of one training set.

    Attributes
    ----------
    index : int
        The fold's number (from 0).
    syn_tr, real_tr : list of (UMDDataset, record)
        The synthetic and real frames (copies included) the models train on.
    calib_tr : list of (UMDDataset, record)
        The real frames that refit the model's temperature (:data:`RECAL_MODES`; else empty).
    real_weight : float
        The weight of a real training frame (a synthetic one weighs 1).
    weights : numpy.ndarray
        The weights of ``syn_tr + real_tr``.
    scored : list
        The records of the held-out real frames.
    part_ranges : PartRanges or None
        The part sizes of the fold's synthetic frames in a nested mode
        (:data:`NESTED_MODES`; None: the catalogue's).
    """

    index: int
    syn_tr: list
    real_tr: list
    calib_tr: list
    real_weight: float
    weights: np.ndarray
    scored: list
    part_ranges: object = None


def make_fold(s: RealSettings, data: RealData, mode: str, index: int, held) -> Fold:
    """The training, recalibration and scored frames of fold ``index`` (holding out the tools ``held``)."""

    held = set(held)
    # the training frames of this fold, as (dataset, record) pairs: the same for both methods
    syn_tr = [(data.syn, r) for r in data.syn_rec if r.tool not in held] if mode != "real" else []
    real_tr = ([(data.rl, r) for r in data.real_rec if r.tool not in held]
               + [(data.aug, r) for r in data.aug_rec if r.tool not in held]) if mode != "synthetic" else []
    calib_tr = []
    if mode == "both-recal":  # the model of "both", its temperature refitted on the real frames it trained on
        calib_tr = list(real_tr)
    elif mode in RECAL_MODES:  # the synthetic model; the real training frames only refit its temperature
        calib_tr, real_tr = real_tr, []
    if s.real_weight == "balanced":
        rw = len(syn_tr) / len(real_tr) if real_tr and syn_tr else 1.0
    else:
        rw = float(s.real_weight)
    weights = np.asarray([1.0] * len(syn_tr) + [rw] * len(real_tr))
    scored = [r for r in data.real_rec if r.tool in held]
    return Fold(index, syn_tr, real_tr, calib_tr, rw, weights, scored)


def align_moments(source, target):
    """A map of ``target`` frames' features onto the first two moments of ``source``'s, per dimension.

    Parameters
    ----------
    source, target : sequence of FrameFeatures
        E.g. the synthetic and the real training frames of a fold.

    Returns
    -------
    callable
        ``f(ff) -> FrameFeatures`` with ``X`` replaced by
        ``(X - mean_t) / std_t * std_s + mean_s`` (float32), the moments over
        all superpixel rows of each set; dimensions constant in ``target``
        are only shifted.

    Notes
    -----
    The first-order form of feature-distribution alignment for domain
    adaptation (per-feature standardisation per domain, as in AdaBN; CORAL
    aligns the full covariance). The SVM standardises its input
    afterwards, so only the relative placement of the two domains changes.
    """

    def moments(frames):
        n = sum(len(f.X) for f in frames)
        s = sum(f.X.sum(axis=0, dtype=np.float64) for f in frames)
        mean = s / max(n, 1)
        var = sum(((f.X - mean) ** 2).sum(axis=0) for f in frames) / max(n, 1)
        return mean, np.sqrt(var)

    ms, ss = moments(source)
    mt, st = moments(target)
    gain = np.where(st > 1e-12, ss / np.where(st > 1e-12, st, 1.0), 1.0)
    shift = ms - mt * gain

    def apply(ff):
        return dataclasses.replace(ff, X=(ff.X * gain + shift).astype(np.float32))

    return apply


def _train_shmp(s: RealSettings, data: RealData, mode: str, fold: Fold, synthetic_models: dict):
    """The fold's S-HMP (one SVM: "All" is its calibrated output, "All + CRF" the CRF on top of it).

    Returns the model, the feature alignment of the real frames (or ``None``) and notes for the progress
    line. The synthetic-only model of a fold is trained once and kept in ``synthetic_models`` for the
    ``synthetic`` and ``recal`` modes; a ``recal`` mode refits the temperature of a copy. A nested mode
    (:data:`NESTED_MODES`) trains its own model on the fold's own synthetic data and refits its temperature
    for F^w on the fold's real training frames.
    """

    n_syn = len(fold.syn_tr)
    train = data.frame_features(fold.syn_tr + fold.real_tr)
    align = None
    if s.align_domains and fold.syn_tr and fold.real_tr:
        align = align_moments(train[:n_syn], train[n_syn:])
        train = train[:n_syn] + [align(f) for f in train[n_syn:]]
    shared = mode == "synthetic" or (mode in RECAL_MODES and mode != "both-recal")
    model = synthetic_models.get(fold.index) if shared and align is None else None
    if model is None:
        model = SHMP(**{**s.params, "features": "all", "crf": True, "random_state": s.seed,
                        "n_jobs": s.n_jobs, "progress": False})
        domain = [0] * n_syn + [1] * len(fold.real_tr) if s.adapt_domains and fold.syn_tr and fold.real_tr else None
        model.fit_features(train, encoder=data.encoder, frame_weight=fold.weights, frame_domain=domain)
        if shared:
            synthetic_models[fold.index] = model
    notes = []
    if fold.calib_tr:
        criterion = "fw" if mode in NESTED_MODES else RECAL_MODES[mode]
        model = copy.deepcopy(model).recalibrate(data.frame_features(fold.calib_tr), criterion=criterion)
        notes.append(f"temperature {model.recalibration_['temperature_before']:.3g} -> "
                     f"{model.classifier_.temperature_:.3g} on {len(fold.calib_tr)} real frames")
    return model, align, notes


def run_shmp_fold(s: RealSettings, data: RealData, mode: str, fold: Fold, scores: ModeScores,
                  synthetic_models: dict, examples: dict | None) -> list[str]:
    """Train the fold's S-HMP and score its held-out real frames with "All" and "All + CRF".

    ``examples`` (the last mode's only, else ``None``) receives each scored frame's All + CRF labels.
    Returns notes for the progress line.
    """

    model, align, notes = _train_shmp(s, data, mode, fold, synthetic_models)
    for r in fold.scored:
        ff, ranks = data.real_features[r.stem]
        if align is not None:
            ff = align(ff)
        seg = ff.segments
        P_crf, c_crf = model.predict_features(ff)
        for n, (P, c) in zip(s.names, (model.predict_features(ff, use_crf=False), (P_crf, c_crf))):
            scores.add(n, c[seg].astype(np.uint8), P[seg].astype(np.float32), ff.labels, ranks, r)
            scores.calib[n].add(P, seg, ff.labels)
        if examples is not None:
            examples[r.stem] = (r, c_crf[seg].astype(np.uint8))
    notes.append(f"CRF weight {model.crf_weight_:g}")
    return notes


def srf_spec() -> ModelSpec:
    """The SRF of the benchmark: the features of section 3.3 (depth, normals, curvatures, SI+CV), as Table 3.3's."""

    return ModelSpec(SRF_NAME, "chapter3", False, "srf")


def run_srf_fold(s: RealSettings, data: RealData, fold: Fold, scores: ModeScores, times: SRFTimes,
                 examples: dict | None) -> tuple[float, str]:
    """Train the fold's SRF on the fold's frames and weights and score its held-out real frames.

    ``times`` gathers the prediction time, frames and pixels; ``examples`` (or ``None``) receives each
    scored frame's labels. Returns the training seconds and a note for the progress line.
    """

    ts = time.perf_counter()
    srf = train_detector(srf_spec(), FrameList(fold.syn_tr + fold.real_tr), s.size, s.seed, n_jobs=s.n_jobs,
                    frame_weight=fold.weights)
    fit_seconds = time.perf_counter() - ts
    for r in fold.scored:
        frame = data.rl.load_labelled(r)
        ts = time.perf_counter()
        pred = srf.predict_frame(frame)
        times.predict += time.perf_counter() - ts
        times.frames += 1
        times.pixels += frame.labels.size
        scores.add(SRF_NAME, pred.labels, pred.proba, frame.labels, frame.ranks, r)
        scores.calib[SRF_NAME].add_pixels(pred.proba, frame.labels)
        if examples is not None:
            examples[r.stem] = (r, pred.labels)
    return fit_seconds, f"SRF {srf.n_patches_} patches"
