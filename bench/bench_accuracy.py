"""Accuracy of the thesis architecture under each of its speed-ups.

The speed-ups must not cost accuracy. On synthetic 640x480 frames
(``shmp.synthetic.sample_frame``; trained on tools of the training side
of ``category_split``, scored on tools of its test side, all 17 categories
dealt round robin), one run scores:

1. the ``thesis`` architecture as shipped (classic K-SVD), coding the
   whole frame: the reference;
2. the same fitted model coding only the region of interest
   (``roi="support-plane"``, set on a copy at inference);
3. the same architecture with mini-batch K-SVD dictionaries in layers 1 and
   2 (:func:`minibatch_thesis`: the speed-up of dictionary learning the
   preset does not take, for what it costs; same frames, maps and seed),
   whole frame.

Each row gives the average class accuracy over the 8 classes (the per-class
pixel recall of the pooled confusion matrix, background included) and over
the 7 affordances (:func:`shmp.evaluation.metrics.class_accuracy_from_confusion`, the
thesis's "average affordance accuracy"), the mean weighted F-measure F^w of
the seven affordance probability maps (eq. 3.3, :class:`shmp.evaluation.Evaluation`)
on the whole frame (protocol ``full``, as ``make real``) and under the
authors' protocol (cropped to the labels' box at half size, as Table 3.3),
the fraction of pixels labelled as row 1 labels them, and the median
seconds per test frame (what ``predict_frame`` runs: ``extract`` then
``predict_features``; on this machine's load). Rows 1b and 3b score the
SVM of rows 1 and 3 alone (no CRF) on the same features, to tell the
dictionaries' effect from that of the CRF weight each model chose.
Two more sections compare whole frame and ROI on the same model:

4. the 47 real frames of ``shmp/resources/real_sample`` labelled by the shipped
   S-HMP model (``shmp/resources/models/shmp.npz``, demo architecture); that model
   saw these frames in training, so the figures compare ROI with whole
   frame only;
5. the synthetic clutter scenes ``scene_01`` .. ``scene_03`` (several views
   each) labelled by the model of row 1.

The ROI rows also give the share of the tool pixels inside the region
(:func:`shmp.geometry.support_plane_roi`) and inside the superpixels coded,
and the share of the pixels of the coded superpixels labelled as the whole
frame labels them (their SVM outputs are the same; only the CRF, whose
neighbours outside the region became background, can change them).

    python bench/bench_accuracy.py [--train N] [--test N] [--seed S]
        [--l1-samples N] [--l2-samples N] [--l3-samples N] [--full-sizes]
        [--clutter-views N] [--jobs N]
        [--no-minibatch] [--no-roi] [--no-real] [--no-clutter]

By default the dictionaries learn from fewer inputs than the thesis
architecture's (1M / 50,000 / 20,000 for layers 1 / 2 / 3; see the printed
header) so the run fits in about 15 minutes on 2 cores; the architecture
(atoms, sparsity, patches, pooling, paths) is the thesis's, and both K-SVD
variants stay what they are at those sizes (mini-batch batches shrink in
proportion, :func:`shmp.hmp.learning.batch_size`). ``--full-sizes`` learns
at the architecture's own sizes.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import time
import warnings

import numpy as np

os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".cache", "numba"))

_T0 = time.perf_counter()


def minibatch_thesis():
    """The thesis architecture with mini-batch K-SVD in layers 1 and 2.

    Layer 1 makes one pass over its 1M patches in 40 batches of 25,000,
    layer 2 six passes over its 50,000 inputs in batches of 25,000
    (``LayerConfig.subsample``): faster dictionaries at a lower held-out
    reconstruction error, but a lower class accuracy here, so not the
    ``thesis`` architecture; ``HMPEncoder(config=minibatch_thesis())``.
    """
    from shmp.hmp import get_architecture

    thesis = get_architecture("thesis")
    return dataclasses.replace(
        thesis,
        layer1=dataclasses.replace(thesis.layer1, n_iter=40, subsample=25_000),
        layer2=dataclasses.replace(thesis.layer2, n_iter=12, subsample=25_000),
    )


def _log(msg):
    print(f"[{time.perf_counter() - _T0:6.0f} s] {msg}", flush=True)


def _frames(side, n, seed, view0):
    """``n`` synthetic 640x480 frames of the tools of one split side, categories round robin."""
    from shmp.io.frame import category_of
    from shmp.io.splits import load_split
    from shmp.synthetic import sample_frame

    split = load_split("category_split")
    tools = getattr(split, side)
    cats = sorted({category_of(t) for t in tools})
    by_cat = {c: [t for t in tools if category_of(t) == c] for c in cats}
    out = []
    for i in range(n):
        c = cats[i % len(cats)]
        ts = by_cat[c]
        out.append(sample_frame(ts[(i // len(cats)) % len(ts)], seed=seed, size=(640, 480), view=view0 + i))
    return out, min(n, len(cats))


class _Scores:
    """Class accuracy, F^w, agreement with a reference labelling and timings of one row."""

    def __init__(self):
        from shmp.evaluation import Evaluation

        self.ev = Evaluation("full")
        self.ev_authors = Evaluation("authors")
        self.agree = []
        self.times = []
        self.roi = []  # (tool pixels in the region, in the coded superpixels, superpixels coded)

    def add(self, frame, labels, proba, seconds, reference=None):
        self.ev.add_frame(frame, labels, proba)
        self.ev_authors.add_frame(frame, labels, proba)
        self.times.append(seconds)
        if reference is not None:
            self.agree.append(float((labels == reference).mean()))

    def add_roi(self, frame, ff, labels, reference):
        """The region's share of the tool pixels, the coded superpixels' share, and agreement inside them."""
        from shmp.geometry import support_plane_roi
        from shmp.model.frame_features import frame_geometry

        roi = support_plane_roi(frame_geometry(frame)[0], frame.rgb)  # the region the model coded
        coded = np.asarray(ff.active, bool)[ff.segments]
        tool = frame.labels > 0
        if tool.any():
            same = (labels == reference)[coded].mean() if coded.any() else np.nan
            self.roi.append((roi[tool].mean(), coded[tool].mean(), same, coded.mean()))

    def row(self, name):
        from shmp.evaluation.metrics import class_accuracy_from_confusion

        s = self.ev.summary()
        cm = self.ev.confusion_
        agree = f"{100 * np.mean(self.agree):.1f} %" if self.agree else "(reference)"
        roi = ""
        if self.roi:
            r, k, same, a = np.nanmean(np.asarray(self.roi, float), axis=0)
            roi = f"{100 * r:.1f} % / {100 * k:.1f} % / {100 * same:.1f} % ({100 * a:.0f} % coded)"
        return (f"| {name} | {class_accuracy_from_confusion(cm, include_background=True):.3f} | "
                f"{s['class_accuracy']:.3f} | {s['fw']:.3f} | {self.ev_authors.summary()['fw']:.3f} | {agree} | "
                f"{np.median(self.times):.2f} | {roi} |")


_HEAD = ("| model | class acc. (8 classes) | class acc. (7 affordances) | mean F^w (full) | mean F^w (authors) | "
         "labels as reference | median s/frame | ROI: tool pixels in region / in coded superpixels / "
         "labels as reference in coded superpixels |\n"
         "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")


def _predict_rows(frames, models, desc):
    """Score every ``(name, model, svm_name)`` on ``frames``; the first model's labels are the reference.

    Each frame is labelled as :meth:`SHMP.predict_frame` does (``extract``
    then ``predict_features``, timed together); where ``svm_name`` is not
    None the SVM's own labels and probabilities (no CRF) of the same
    features are scored too, under that name.
    """
    scores = {n: _Scores() for name, _, svm in models for n in (name, svm) if n is not None}
    every = max(1, len(frames) // 8)
    for i, f in enumerate(frames):
        ref = None
        for name, m, svm in models:
            t = time.perf_counter()
            ff = m.extract(f)
            t_ext = time.perf_counter() - t
            P, c = m.predict_features(ff)
            dt = time.perf_counter() - t
            seg = ff.segments
            labels = c[seg].astype(np.uint8)
            scores[name].add(f, labels, P[seg].astype(np.float32), dt, reference=ref)
            if m.roi is not None and ref is not None:
                scores[name].add_roi(f, ff, labels, ref)
            if ref is None:
                ref = labels
            if svm is not None:
                t = time.perf_counter()
                P, c = m.predict_features(ff, use_crf=False)
                scores[svm].add(f, c[seg].astype(np.uint8), P[seg].astype(np.float32),
                                t_ext + time.perf_counter() - t, reference=ref)
        if (i + 1) % every == 0 or i + 1 == len(frames):
            _log(f"{desc}: {i + 1}/{len(frames)} frames scored")
    return scores


def _fit_encoder(maps, kinds, cfg, seed):
    from shmp.hmp import HMPEncoder

    t = time.perf_counter()
    enc = HMPEncoder(kinds=kinds, config=cfg, random_state=seed).fit(maps)
    return enc, time.perf_counter() - t


def _fit_model(frames, enc, args):
    """An SHMP (thesis, All + CRF) whose SVM and CRF weight are trained on ``frames`` with encoder ``enc``."""
    from sklearn.exceptions import ConvergenceWarning

    from shmp.model import SHMP

    model = SHMP(hmp_preset="thesis", features="all", n_jobs=args.jobs, progress=False, random_state=args.seed)
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # few frames: liblinear may stop early
        feats = model.extract_all(frames, encoder=enc)
        t_ext = time.perf_counter() - t
        model.fit_features(feats, encoder=enc)
    return model, t_ext, time.perf_counter() - t - t_ext


def _synthetic(args):
    from shmp.core.features import resolve_features
    from shmp.geometry import raw_feature_maps
    from shmp.hmp import get_architecture
    from shmp.model import SHMP
    from shmp.model.frame_features import frame_geometry

    train, n_cat = _frames("train", args.train, args.seed, 0)
    test, n_cat_test = _frames("test", args.test, args.seed + 1, 100)
    _log(f"{len(train)} training frames ({n_cat} categories), {len(test)} test frames ({n_cat_test}) rendered")
    thesis = get_architecture("thesis")
    sizes = {1: args.l1_samples, 2: args.l2_samples, 3: args.l3_samples}
    cfg = dataclasses.replace(thesis, **{
        f"layer{i}": dataclasses.replace(getattr(thesis, f"layer{i}"),
                                         n_samples=min(getattr(thesis, f"layer{i}").n_samples, sizes[i]))
        for i in (1, 2, 3) if not args.full_sizes})
    mb = minibatch_thesis()
    minibatch = dataclasses.replace(mb, **{f"layer{i}": dataclasses.replace(
        getattr(mb, f"layer{i}"), n_samples=getattr(cfg, f"layer{i}").n_samples) for i in (1, 2, 3)})
    full = "the thesis architecture's own sizes" if args.full_sizes else "REDUCED from the thesis's 1,000,000 / 50,000 / 20,000"
    print(f"\nSynthetic 640x480 frames, category_split: {len(train)} training frames (training tools, "
          f"{n_cat} categories, seed {args.seed}), {len(test)} test frames (test tools, {n_cat_test} categories, "
          f"seed {args.seed + 1}); All + CRF, thesis architecture; dictionary inputs per layer "
          f"{cfg.layer1.n_samples:,} / {cfg.layer2.n_samples:,} / {cfg.layer3.n_samples:,} ({full}); "
          f"{os.cpu_count()} logical cores, load average "
          f"{os.getloadavg()[0]:.1f} at the start\n", flush=True)

    probe = SHMP(hmp_preset="thesis", features="all", random_state=args.seed)
    kinds = resolve_features(probe.features)
    enc_seed, _ = probe._seeds()  # the seed SHMP.fit gives its encoder
    maps = []
    for f in train:
        points, normals, _ = frame_geometry(f)
        maps.append(raw_feature_maps(f, kinds, points=points, normals=normals))
    _log("raw feature maps of the training frames computed")

    enc, t_cl = _fit_encoder(maps, kinds, cfg, enc_seed)
    _log(f"dictionaries, classic K-SVD (as shipped): {t_cl:.0f} s")
    model, t_ext, t_svm = _fit_model(train, enc, args)
    _log(f"model 1: features of the training frames {t_ext:.0f} s, SVM + CRF weight {t_svm:.0f} s "
         f"(w = {model.crf_weight_:.3g})")
    notes = [f"dictionary learning: classic {t_cl:.0f} s"]
    rows = [("1. thesis, classic K-SVD, whole frame", model, "1b. the same, SVM only (no CRF)")]
    if args.roi:
        rows.append(("2. same model, ROI (support-plane)", copy.copy(model).set_params(roi="support-plane"), None))
    if args.minibatch:
        enc_m, t_mb = _fit_encoder(maps, kinds, minibatch, enc_seed)
        _log(f"dictionaries, mini-batch K-SVD: {t_mb:.0f} s")
        notes[0] += f", mini-batch {t_mb:.0f} s"
        model_m, t_ext_m, t_svm_m = _fit_model(train, enc_m, args)
        _log(f"model 3: features {t_ext_m:.0f} s, SVM + CRF weight {t_svm_m:.0f} s (w = {model_m.crf_weight_:.3g})")
        rows.append(("3. thesis, mini-batch K-SVD, whole frame", model_m, "3b. the same, SVM only (no CRF)"))
        notes.append(f"CRF weight: {model.crf_weight_:.3g} (classic), {model_m.crf_weight_:.3g} (mini-batch)")
    del maps
    scores = _predict_rows(test, rows, "synthetic test")
    print("\n" + _HEAD)
    for name, sc in scores.items():
        print(sc.row(name))
    print("\n" + "; ".join(notes) + "\n", flush=True)
    return model


def _real(args):
    from shmp.experiments.real import REAL_SAMPLE
    from shmp.io import UMDDataset
    from shmp.model import load_estimator
    from shmp.resources import SHMP_MODEL

    model = load_estimator(str(SHMP_MODEL))
    ds = UMDDataset(REAL_SAMPLE, frames="labelled")
    with warnings.catch_warnings():  # 120x120 crops without intrinsics.json: Primesense f, centred
        warnings.simplefilter("ignore", UserWarning)
        frames = [ds.load(r) for r in ds.records]
    _log(f"{len(frames)} real frames read; default model ({model.hmp_preset!r} architecture) loaded")
    rows = [("default model, whole frame", model, None),
            ("default model, ROI (support-plane)", copy.copy(model).set_params(roi="support-plane"), None)]
    scores = _predict_rows(frames, rows, "real")
    print(f"\nReal frames of shmp/resources/real_sample ({len(frames)}, crops around the tool; f = 570.3 px, principal "
          "point at the centre), shipped default model. "
          "That model was trained on these frames: the figures compare ROI with whole frame only, they do not "
          "measure accuracy on unseen data.\n")
    print(_HEAD)
    for name, sc in scores.items():
        print(sc.row(name))
    print(flush=True)


def _clutter(args, model):
    from shmp.synthetic import sample_frame

    frames = [sample_frame(f"scene_{s:02d}", seed=args.seed + 2, size=(640, 480), view=v)
              for s in (1, 2, 3) for v in range(args.clutter_views)]
    rows = [("thesis (row 1), whole frame", model, None),
            ("thesis (row 1), ROI (support-plane)", copy.copy(model).set_params(roi="support-plane"), None)]
    scores = _predict_rows(frames, rows, "clutter")
    print(f"\nClutter scenes scene_01 .. scene_03, {args.clutter_views} views each (640x480, seed "
          f"{args.seed + 2}), model of row 1 (several tools per frame, seen and unseen ones):\n")
    print(_HEAD)
    for name, sc in scores.items():
        print(sc.row(name))
    print(flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=int, default=24, help="synthetic training frames")
    ap.add_argument("--test", type=int, default=17, help="synthetic test frames")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--l1-samples", type=int, default=300_000, help="layer-1 dictionary inputs (per kind)")
    ap.add_argument("--l2-samples", type=int, default=25_000, help="layer-2 dictionary inputs (per kind)")
    ap.add_argument("--l3-samples", type=int, default=10_000, help="layer-3 dictionary inputs (per kind)")
    ap.add_argument("--full-sizes", action="store_true", help="the thesis architecture's own dictionary inputs")
    ap.add_argument("--clutter-views", type=int, default=2, help="views per clutter scene")
    ap.add_argument("--jobs", type=int, default=1, help="processes for feature extraction")
    for name, what in (("minibatch", "row 3 (mini-batch K-SVD)"), ("roi", "row 2 (ROI)"),
                       ("real", "the real frames"), ("clutter", "the clutter scenes")):
        ap.add_argument(f"--no-{name}", dest=name, action="store_false", help=f"skip {what}")
    args = ap.parse_args(argv)
    model = None
    if args.train > 0 and args.test > 0:
        model = _synthetic(args)
    if args.real:
        _real(args)
    if args.clutter and model is not None:
        _clutter(args, model)
    _log(f"done ({time.process_time():.0f} s of CPU time, load average {os.getloadavg()[0]:.1f} at the end)")


if __name__ == "__main__":
    main()
