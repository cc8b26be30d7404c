"""Per-frame time of the whole S-HMP inference at 640x480, stage by stage.

Goal: 1 s per frame on 2 cores. Trains a small model on synthetic 640x480
frames (``shmp.synthetic.sample_frame``), then times on held-out frames:
geometry (clean depth, 3D points, normals, Lab), RGB-D SLIC + region graph,
raw feature maps, HMP encoding + pooling, SVM, CRF. Peers measured in the
same run: scikit-image's ``slic`` (colour only) for the superpixel stage and
the pure-numpy ICM of :mod:`shmp.crf` for the CRF stage.

    python bench/bench_inference.py [--preset demo,thesis] [--frames N] [--train N]
        [--learn [--learn-frames N] [--learn-kinds K,...]]

The ROI rows (``SHMP(roi="support-plane")``, ``shmp predict --roi
support-plane``) time :func:`shmp.geometry.support_plane_roi` (wall and CPU
time) and the coding of the superpixels it keeps (only the layer positions
whose codes reach them, :func:`shmp.hmp.coding.needed_positions`), and report the tool's pixels in the region, those
in the coded superpixels, and the superpixels coded. ``--learn`` also times
dictionary learning at the preset's own sizes (every layer's ``n_samples``)
on ``--learn-frames`` synthetic frames: the preset as it is (classic
K-SVD) against, for ``thesis``, the same architecture with mini-batch K-SVD
in layers 1 and 2 (``minibatch_thesis()`` of ``bench/bench_accuracy.py``,
not the preset: it costs class accuracy there), and the held-out error
of each layer's dictionaries (Batch-OMP at the layer's sparsity on inputs
sampled from other frames).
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


def _best(f, repeat=1):
    ts = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
    return min(ts), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="demo,thesis",
                    help="comma-separated presets of tiny, demo, thesis, each timed in turn (default demo,thesis)")
    ap.add_argument("--frames", type=int, default=3, help="test frames timed (0 with --learn: learning only)")
    ap.add_argument("--train", type=int, default=4, help="training frames")
    ap.add_argument("--patches", type=int, default=3000, help="dictionary training samples per layer and kind")
    ap.add_argument("--learn", action="store_true",
                    help="also time dictionary learning at the preset's sizes, mini-batch vs classic K-SVD")
    ap.add_argument("--learn-frames", type=int, default=16, help="frames for --learn")
    ap.add_argument("--learn-kinds", default="depth", help="comma-separated kinds for --learn")
    args = ap.parse_args(argv)
    presets = [p for p in args.preset.split(",") if p]
    bad = [p for p in presets if p not in ("tiny", "demo", "thesis")]
    if bad or not presets:
        ap.error(f"--preset: choose from tiny, demo, thesis (got {args.preset!r})")
    for preset in presets:
        if len(presets) > 1:
            print(f"\n### preset {preset}\n", flush=True)
        _run(argparse.Namespace(**{**vars(args), "preset": preset}))


def _run(args):
    """The bench of one preset (``args.preset``)."""
    if args.learn:
        _learn(args)
        if args.frames == 0:  # --learn --frames 0: dictionary learning only
            return

    from skimage.segmentation import slic as sk_slic
    from sklearn.exceptions import ConvergenceWarning

    from shmp.classify import unaries_from_proba
    from shmp.core.features import resolve_features
    from shmp.crf import alpha_expansion, icm_labels, pairwise_weights
    from shmp.geometry import (
        backproject,
        clean_depth,
        raw_feature_maps,
        rgb_to_lab,
        surface_normals,
    )
    from shmp.hmp import HMPEncoder, get_architecture
    from shmp.model import SHMP
    from shmp.superpixels import region_adjacency, rgbd_slic
    from shmp.synthetic import sample_frame

    tools = ["mug_03", "knife_02", "spoon_03", "hammer_02", "turner_01", "scoop_02", "shovel_01", "bowl_01"]
    size = (640, 480)
    train = [sample_frame(tools[i % len(tools)], seed=0, size=size, view=i) for i in range(args.train)]
    test = [sample_frame(tools[i % len(tools)], seed=1, size=size, view=50 + i) for i in range(args.frames)]
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # few training frames: liblinear may stop before it converges
        warnings.simplefilter("ignore", ConvergenceWarning)
        # Dictionaries learned briefly (few samples, 2 K-SVD iterations) with the preset's
        # architecture: inference cost depends on the architecture only, and the bench
        # stays within about two minutes.
        cfg = get_architecture(args.preset)
        fast = {f"layer{i}": dataclasses.replace(getattr(cfg, f"layer{i}"),
                                                 n_samples=min(getattr(cfg, f"layer{i}").n_samples, args.patches),
                                                 n_iter=2)
                for i in (1, 2, 3) if getattr(cfg, f"layer{i}", None) is not None}
        cfg = dataclasses.replace(cfg, crops_per_frame=1, **fast)
        model = SHMP(hmp_preset=args.preset, crf_weight=0.1, progress=False, random_state=0)
        kinds = resolve_features(model.features)
        maps = []
        for f in train:
            p = backproject(clean_depth(f.depth)[0], f.intrinsics)
            maps.append(raw_feature_maps(f, kinds, points=p, normals=surface_normals(p)))
        enc = HMPEncoder(kinds=kinds, config=cfg, random_state=0).fit(maps)
        model.fit_features(model.extract_all(train, encoder=enc), encoder=enc)
    t_train = time.perf_counter() - t0
    enc, clf = model.encoder_, model.classifier_

    rows = {k: [] for k in ("geometry", "RGB-D SLIC + graph", "raw feature maps", "HMP encode + pool",
                            "SVM", "CRF (alpha-expansion)", "total (predict_frame)",
                            "ROI: support plane", "ROI: support plane (CPU s)", "ROI: HMP encode + pool",
                            "ROI: total (predict_frame)",
                            "peer: skimage slic (RGB)", "peer: ICM (numpy)")}
    from shmp.geometry import segments_in_roi, support_plane_roi

    roi_model = copy.copy(model).set_params(roi="support-plane")  # the same fitted model, coding the ROI only
    roi_stats = []
    for f in test:
        model.predict_frame(f)  # warm (numba compiled, caches)
        def geometry():
            p = backproject(clean_depth(f.depth)[0], f.intrinsics)
            return p, surface_normals(p), rgb_to_lab(f.rgb)

        def superpixels():
            s = rgbd_slic(f.rgb, pts, nrm, n_segments=300, intrinsics=f.intrinsics, lab=lab)
            s = np.ascontiguousarray(s, dtype=np.int32)
            return s, region_adjacency(s, pts, lab, nrm)

        tg, (pts, nrm, lab) = _best(geometry)
        rows["geometry"].append(tg)
        ts, (seg, graph) = _best(superpixels)
        rows["RGB-D SLIC + graph"].append(ts)
        tm, maps = _best(lambda: raw_feature_maps(f, model.kinds_, points=pts, normals=nrm))
        rows["raw feature maps"].append(tm)
        th, X = _best(lambda: np.asarray(enc.encode(maps, seg), np.float32))
        rows["HMP encode + pool"].append(th)
        tv, P = _best(lambda: clf.predict_proba(X[:, model.columns_]), repeat=3)
        rows["SVM"].append(tv)
        U = unaries_from_proba(P)
        W = pairwise_weights(graph)
        tc, _ = _best(lambda: alpha_expansion(U, graph.edges, W, model.crf_weight_), repeat=3)
        rows["CRF (alpha-expansion)"].append(tc)
        tt, full_pred = _best(lambda: model.predict_frame(f))
        rows["total (predict_frame)"].append(tt)
        c0 = time.process_time()
        tr, roi = _best(lambda: support_plane_roi(pts, f.rgb))
        rows["ROI: support plane"].append(tr)
        rows["ROI: support plane (CPU s)"].append(time.process_time() - c0)
        keep = segments_in_roi(seg, roi)
        te, _ = _best(lambda: enc.encode(maps, seg, keep=keep))
        rows["ROI: HMP encode + pool"].append(te)
        tq, roi_pred = _best(lambda: roi_model.predict_frame(f))
        rows["ROI: total (predict_frame)"].append(tq)
        tool = f.labels > 0 if f.labels is not None else np.zeros(seg.shape, bool)
        roi_stats.append((keep.mean(), keep[seg][tool].mean() if tool.any() else np.nan,
                          float((roi_pred.labels == full_pred.labels).mean()),
                          roi[tool].mean() if tool.any() else np.nan))
        tk, _ = _best(lambda: sk_slic(f.rgb, n_segments=300, compactness=10, start_label=0))
        rows["peer: skimage slic (RGB)"].append(tk)
        ti, _ = _best(lambda: icm_labels(U, graph.edges, W, model.crf_weight_))
        rows["peer: ICM (numpy)"].append(ti)

    total = np.median(rows["total (predict_frame)"])
    print(f"S-HMP inference, 640x480, preset {args.preset!r}, {X.shape[1]} features, "
          f"{len(np.unique(seg))} superpixels; {os.cpu_count()} logical cores; "
          f"training on {args.train} frames took {t_train:.1f} s (dictionaries learned briefly)\n")
    print("| stage | median s/frame | share of total | ratio to peer |")
    print("| --- | ---: | ---: | ---: |")
    peer = {"RGB-D SLIC + graph": "peer: skimage slic (RGB)", "CRF (alpha-expansion)": "peer: ICM (numpy)"}
    for k, v in rows.items():
        m = float(np.median(v))
        ratio = ""
        if k in peer:
            ratio = f"{m / float(np.median(rows[peer[k]])):.2f}x"
        share = "" if k.startswith("peer") else f"{100 * m / total:.0f} %"
        print(f"| {k} | {m:.3f} | {share} | {ratio} |")
    a, c, agree, px = np.nanmean(np.asarray(roi_stats, float), axis=0)
    roi_total = float(np.median(rows["ROI: total (predict_frame)"]))
    print(f"\ngoal: 1 s/frame on 2 cores -> whole frame {'met' if total <= 1.0 else 'NOT met'} ({total:.2f} s/frame); "
          f"with the ROI (shmp predict --roi support-plane) {'met' if roi_total <= 1.0 else 'NOT met'} "
          f"({roi_total:.2f} s/frame)")
    print(f"ROI (roi='support-plane'): {100 * a:.0f} % of the superpixels coded, holding {100 * c:.1f} % of the "
          f"tool's pixels ({100 * px:.1f} % in the region itself); labels equal to the whole frame's on "
          f"{100 * agree:.1f} % of the pixels; {roi_total:.2f} s/frame ({total / roi_total:.1f}x)")


def _learn(args):
    """``--learn``: dictionary learning at the preset's sizes, as configured and with classic K-SVD."""
    from shmp.geometry import (
        backproject,
        clean_depth,
        raw_feature_maps,
        surface_normals,
    )
    from shmp.hmp import HMPEncoder, get_architecture
    from shmp.hmp.coding import make_coders
    from shmp.hmp.learning import layer_samples, offer_frame
    from shmp.sparse import Reservoir, batch_omp_compact, residual_sq_norms
    from shmp.synthetic import sample_frame

    kinds = tuple(args.learn_kinds.split(","))
    tools = ["mug_03", "knife_02", "spoon_03", "hammer_02", "turner_01", "scoop_02", "shovel_01", "bowl_01"]

    def maps(seed, n, view0):
        out = []
        for i in range(n):
            f = sample_frame(tools[i % len(tools)], seed=seed, size=(640, 480), view=view0 + i)
            p = backproject(clean_depth(f.depth)[0], f.intrinsics)
            out.append(raw_feature_maps(f, kinds, points=p, normals=surface_normals(p)))
        return out

    train, held = maps(0, args.learn_frames, 0), maps(1, max(2, args.learn_frames // 4), 100)
    from bench_accuracy import minibatch_thesis  # bench/, the script's folder, is on sys.path

    cfg = get_architecture(args.preset)
    minibatch = minibatch_thesis() if args.preset == "thesis" else cfg
    print(f"dictionary learning, preset {args.preset!r} at its own sizes, kinds {kinds}, "
          f"{args.learn_frames} frames of 640x480; held-out error on inputs sampled from {len(held)} other frames\n")
    print("| K-SVD | fit s | " + " | ".join(f"layer {i + 1} held-out error" for i in range(cfg.n_layers)) + " |")
    print("|---|---:|" + "---:|" * cfg.n_layers)
    HMPEncoder(kinds=kinds, config=get_architecture("tiny"), random_state=0).fit(train[:1])  # compile
    for name, c in (("the preset (classic K-SVD)", cfg), ("mini-batch K-SVD, layers 1-2", minibatch)):
        t = time.perf_counter()
        enc = HMPEncoder(kinds=kinds, config=c, random_state=0).fit(train)
        dt = time.perf_counter() - t
        coders = make_coders(enc.dictionaries_, c)
        errs = []
        for li, L in enumerate(c.layers()):
            res = {k: Reservoir(10_000, 7 + j) for j, k in enumerate(kinds)}
            rng = np.random.RandomState(7)
            for m in held:
                offer_frame({k: m[k] for k in kinds}, li, c, coders, res, rng,
                            lambda fn, ks: [fn(k, None) for k in ks])
            e = []
            for k, X in layer_samples(res, li).items():
                D = enc.dictionaries_[(k, li + 1)]
                idx, coef = batch_omp_compact(X, D, L.n_nonzero_coefs)
                e.append(np.sqrt(residual_sq_norms(X, D, idx, coef).sum() / np.sum(X.astype(np.float64) ** 2)))
            errs.append(float(np.mean(e)))
        print(f"| {name} | {dt:.1f} | " + " | ".join(f"{e:.4f}" for e in errs) + " |", flush=True)
    print()


if __name__ == "__main__":
    main()
