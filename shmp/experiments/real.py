"""``make real``: how well shmp labels real RGB-D frames of tools it never saw.

The real-data benchmark. The UMD dataset itself cannot be shipped, so shmp
carries real labelled frames of it (``shmp/resources/real_sample``: one frame of
each of the 47 training tools of ``category_split``, native-resolution crops
around the tool). Each real frame is scored by models that never saw its
tool, in any dataset:

1. the HMP dictionaries are learned on the synthetic dataset only, so they
   never see a real frame;
2. the real tools are dealt into ``folds`` groups (sorted names, round
   robin); for each group, models are trained without the group's tools —
   neither their real frames nor the synthetic frames of the same tool name
   — and score the group's real frames;
3. four training sets are compared: ``synthetic`` only, ``real`` only (the
   other groups' real frames), ``both`` (synthetic + real in one SVM) and
   ``recal`` (the synthetic SVM, its softmax temperature refitted on the
   other groups' real frames: :meth:`shmp.model.SHMP.recalibrate`); each
   trains "All"
   and "All + CRF" (the thesis's best models, sections 2.7 and 3.6) and,
   with ``--method srf`` or ``both``, the structured random forest of
   section 3.4 ("SRF", :class:`shmp.srf.SRFDetector`, the features of
   section 3.3) on the same frames with the same weights.

Scores are those of chapter 3 on whole frames (``protocol="full"``): F^w,
R^w, Kendall tau and class accuracy per affordance, beside the thesis's
S-HMP and SRF figures of Table 3.3 (trained on about 8,000 real frames); the
SRF is scored by the same :class:`~shmp.evaluation.Evaluation` as S-HMP. The report
also gives the held-out negative log-likelihood of the probability maps and
their reliability diagram (are they as confident as they are right?), and a
picture of real predictions.

Run ``python -m shmp.experiments.real --help`` for the options.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from shmp.core.errors import FrameError, ShmpError
from shmp.core.features import CHAPTER2_KINDS
from shmp.core.labels import AFFORDANCES, N_CLASSES
from shmp.evaluation import Evaluation
from shmp.experiments import thesis as _thesis
from shmp.experiments.__main__ import synthetic_root
from shmp.experiments.bank import FeatureBank
from shmp.experiments.cache import ArrayStore, default_cache_dir, file_digest
from shmp.experiments.config import SIZE_PRESETS, ModelSpec, get_size_preset
from shmp.experiments.plots import new_figure, plot_confusion, save_figure
from shmp.experiments.report import json_default
from shmp.experiments.runner import train_srf
from shmp.experiments.tables import markdown_table, write_markdown
from shmp.io import UMDDataset
from shmp.io.augment import Augmentation, augment_frame
from shmp.io.frame import FrameId
from shmp.io.umd import atomic_write_bytes, write_frame
from shmp.model import SHMP
from shmp.outputs import overlay_labels
from shmp.resources import REAL_SAMPLE

__all__ = ["METHODS", "MODES", "RECAL_MODES", "align_moments", "REAL_SAMPLE", "THESIS_SRF_TABLE_33", "THESIS_TABLE_33", "main", "run_real", "tool_folds"]

#: S-HMP's F^w, R^w and tau per affordance, Table 3.3 of the thesis.
THESIS_TABLE_33 = {
    "grasp": (0.367, 0.149, 0.711), "cut": (0.373, 0.043, 0.831), "scoop": (0.415, 0.046, 0.627),
    "contain": (0.810, 0.168, 0.814), "pound": (0.643, 0.035, 0.787), "support": (0.524, 0.030, 0.717),
    "wrap-grasp": (0.767, 0.102, 0.867), "mean": (0.557, 0.082, 0.751),
}

#: The SRF's F^w, R^w and tau per affordance, Table 3.3 of the thesis (keys as :data:`THESIS_TABLE_33`).
THESIS_SRF_TABLE_33 = {("mean" if a == "Mean" else a): v for a, v in _thesis.TABLE_3_3[_thesis.SRF_COLUMN].items()}

#: The real frames shipped with shmp.

MODES = ("synthetic", "real", "both", "recal-nll", "recal")  # the last one is pictured
#: The modes that train the synthetic SVM and refit its temperature on the real training frames, by criterion.
RECAL_MODES = {"recal": "fw", "recal-nll": "nll"}
#: Turntable views per synthetic tool of the data ``make real`` generates, per size preset (the others: the
#: preset's own). Nine views instead of the demo data's three raised real F^w (measured in the README).
DEFAULT_VIEWS = {"demo": 9}
#: Which methods are scored: S-HMP ("All", "All + CRF"), the SRF, or both.
METHODS = ("shmp", "srf", "both")
#: The name of the SRF's rows.
SRF_NAME = "SRF"


def tool_folds(tools, n_folds: int) -> list[list[str]]:
    """Deal the sorted tool names into ``n_folds`` groups, round robin.

    ``n_folds`` equal to the number of tools is leave-one-tool-out.
    """
    tools = sorted(set(tools))
    n = max(1, min(int(n_folds), len(tools)))
    return [tools[i::n] for i in range(n)]


class _Reliability:
    """Pixel NLL of the ground-truth label and reliability-diagram sums over frames."""

    def __init__(self, bins):
        self.bins = np.asarray(bins)
        nb = len(self.bins) - 1
        self.nll, self.pixels = 0.0, 0
        self.count, self.correct, self.conf = np.zeros(nb), np.zeros(nb), np.zeros(nb)

    def add(self, proba_seg, segments, gt):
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
        n = np.maximum(self.count, 1)
        return {"nll_per_pixel": self.nll / max(self.pixels, 1), "bins": self.bins.tolist(),
                "count": self.count.tolist(), "accuracy": (self.correct / n).tolist(),
                "confidence": (self.conf / n).tolist()}


def augmented_dataset(real, n_copies: int, seed: int, folder):
    """``n_copies`` augmented copies of every real frame, written once in the UMD layout.

    Copies (:func:`shmp.io.augment.augment_frame`) keep their source's tool
    name, so a held-out tool's copies are held out with it; frame numbers
    ``1_000_000 * k + frame`` keep the stems apart. The folder is reused
    when its ``manifest.json`` says it holds the same copies.

    Returns
    -------
    UMDDataset
    """

    folder = Path(folder)
    src = UMDDataset(real, frames="labelled")
    want = {"source": str(Path(real).resolve()), "copies": int(n_copies), "seed": int(seed),
            "augmentation": Augmentation().to_dict(),
            "frames": sorted(file_digest(p) for r in src.records for p in (r.paths.get("rgb"), r.paths.get("depth"))
                             if p is not None)}
    man = folder / "manifest.json"
    if not (man.is_file() and json.loads(man.read_text()).get("augmented") == want):
        for rec in src.records:
            frame = src.load_labelled(rec)
            for k, dup in enumerate(augment_frame(frame, n_copies, seed=[int(seed), rec.frame])):
                dup.id = FrameId(rec.tool, 1_000_000 * (k + 1) + rec.frame)
                write_frame(dup, folder / "tools" / rec.tool)
        atomic_write_bytes(man, json.dumps({"augmented": want}).encode())
    return UMDDataset(folder, frames="all")


class _Frames:
    """The labelled frames of ``(dataset, record)`` pairs, read one at a time (what the SRF trains on)."""

    def __init__(self, pairs):
        self.pairs = list(pairs)
        self.records = [r for _, r in self.pairs]

    def __len__(self):
        return len(self.pairs)

    def __getitem__(self, i):
        ds, rec = self.pairs[i]
        return ds.load_labelled(rec)


def run_real(synthetic, real=REAL_SAMPLE, out="experiments/runs/real", *, preset: str = "demo", folds: int = 6,
             modes=MODES, real_weight="balanced", augment: int = 0, n_jobs: int = 2, seed: int = 0,
             cache_dir=None, progress: bool = True, model_params: dict | None = None, method: str = "shmp",
             align_domains: bool = False, adapt_domains: bool = False) -> dict:
    """Score every real frame with models that never saw its tool; write the report.

    Parameters
    ----------
    synthetic : path
        Synthetic dataset root (UMD layout; its tools carry the real names).
    real : path
        Real labelled frames in the UMD layout (default: the shipped ones).
    out : path
        Output folder: ``metrics.json``, ``report.md``, figures.
    preset : {"tiny", "demo", "thesis"}
        Size of every stage (:data:`shmp.experiments.config.SIZE_PRESETS`).
    folds : int
        Groups of real tools (``>= 2``); the number of real tools gives
        leave-one-tool-out.
    modes : sequence of {"synthetic", "real", "both", "recal", "recal-nll"}
        Training sets to compare. ``recal`` trains the ``synthetic`` SVM
        (the same one, when both are run) and refits its temperature on the
        fold's real training frames (copies included) for the highest F^w
        of their maps (:meth:`~shmp.model.SHMP.recalibrate`); ``recal-nll``
        for their lowest negative log-likelihood; the scored frames never
        take part.
    real_weight : float or "balanced"
        In ``both``, the weight of a real frame's superpixels relative to a
        synthetic frame's; ``"balanced"`` (default, fixed before any real
        frame was scored) gives the real frames of a fold, copies included,
        the same total weight as its synthetic frames.
    augment : int
        Augmented copies of each real training frame (in ``real`` and
        ``both``; see :func:`augmented_dataset`). Copies are never scored.
    n_jobs, seed, cache_dir, progress
        As :func:`shmp.experiments.runner.run_experiment`.
    model_params : dict, optional
        Extra :class:`~shmp.model.SHMP` parameters (for ablations, e.g.
        ``{"segment_reference": None}``).
    method : {"shmp", "srf", "both"}
        S-HMP ("All" and "All + CRF", the default), the structured random
        forest ("SRF": :class:`~shmp.srf.SRFDetector` with the features of
        section 3.3 and the preset's
        :meth:`~shmp.experiments.config.SizePreset.srf_params`), or both,
        trained on the same frames with the same weights in every fold. The
        SRF reads the frames, not the HMP features: ``srf`` alone learns no
        dictionaries.
    align_domains : bool
        In ``both``, map the real frames' features onto the synthetic
        frames' statistics before training and scoring (per dimension:
        ``(x - mean_real) / std_real * std_synthetic + mean_synthetic``,
        the moments taken over the superpixels of the fold's *training*
        frames only; :func:`align_moments`).
    adapt_domains : bool
        In ``both``, train the SVM with weights shared by the synthetic and
        real frames plus a deviation that only the real frames train
        (feature augmentation, :mod:`shmp.classify.domains`); the real frames
        are then labelled by the shared weights plus the deviation.

    Returns
    -------
    dict
        ``{mode: {model: Evaluation.to_dict() + calibration}}`` as written
        to ``metrics.json`` (the SRF's entries also hold ``fit_seconds`` and
        ``predict_seconds_per_frame``).

    References
    ----------
    Thesis section 3.6.4, Table 3.3 (the reference values); section 3.4 (the SRF).
    """

    t0 = time.perf_counter()
    bad_modes = [m for m in modes if m not in MODES]
    if bad_modes:
        raise ShmpError(f"unknown mode(s) {bad_modes}; choose from {MODES}")
    if int(folds) < 2:
        raise ShmpError(f"--folds must be at least 2, got {folds}")
    if method not in METHODS:
        raise ShmpError(f"unknown method {method!r}; choose from {METHODS}")
    use_shmp, use_srf = method in ("shmp", "both"), method in ("srf", "both")
    size = get_size_preset(preset)
    params = {**size.model_params(), **(model_params or {})}
    store = ArrayStore(cache_dir or default_cache_dir())
    syn = UMDDataset(synthetic, frames="labelled")
    rl = UMDDataset(real, frames="labelled")
    aug = None
    if augment:
        aug = augmented_dataset(real, int(augment), seed, store.root / "augmented" / f"{Path(real).name}-{augment}")
    syn_feats, real_feats, aug_feats, encoder = {}, {}, {}, None
    if use_shmp:
        syn_bank = FeatureBank(syn, params, store, n_jobs=n_jobs, progress=progress)
        real_bank = FeatureBank(rl, params, store, n_jobs=n_jobs, progress=progress)
        kinds = list(CHAPTER2_KINDS)
        encoder, enc_key = syn_bank.encoder(syn, kinds, seed, label="synthetic (all tools)")
        syn_feats = syn_bank.features(syn.records, encoder, enc_key, desc="synthetic features")
        real_feats = real_bank.features(rl.records, encoder, enc_key, desc="real features")
        if aug is not None:
            aug_feats = FeatureBank(aug, params, store, n_jobs=n_jobs, progress=progress).features(
                aug.records, encoder, enc_key, desc="augmented real features")
        # both methods train on and score the frames S-HMP could code
        syn_rec = [r for r in syn.records if r.stem in syn_feats]
        real_rec = [r for r in rl.records if r.stem in real_feats]
        aug_rec = [r for r in aug.records if r.stem in aug_feats] if aug is not None else []
    else:
        syn_rec, real_rec = _readable(syn), _readable(rl)
        aug_rec = _readable(aug) if aug is not None else []
    groups = tool_folds([r.tool for r in real_rec], folds)

    bins = np.linspace(0, 1, 11)
    results, examples = {}, {}
    names = (("All", "All + CRF") if use_shmp else ()) + ((SRF_NAME,) if use_srf else ())
    srf_times = {"fit": 0.0, "predict": 0.0, "frames": 0, "pixels": 0}
    synthetic_models = {}  # fold -> the synthetic-only S-HMP, shared by "synthetic" and "recal"
    for mode in modes:
        evs = {n: Evaluation("full") for n in names}
        # the authors' protocol too: Table 3.3's figures were scored that way (cropped to the labels' box)
        evs_authors = {n: Evaluation("authors") for n in names}
        calib = {n: _Reliability(bins) for n in names}
        srf_fit = 0.0
        for k, held in enumerate(groups):
            held = set(held)
            # the training frames of this fold, as (dataset, record) pairs: the same for both methods
            syn_tr = [(syn, r) for r in syn_rec if r.tool not in held] if mode != "real" else []
            real_tr = ([(rl, r) for r in real_rec if r.tool not in held]
                       + [(aug, r) for r in aug_rec if r.tool not in held]) if mode != "synthetic" else []
            calib_tr = []
            if mode in RECAL_MODES:  # the synthetic SVM; the real training frames only refit its temperature
                calib_tr, real_tr = real_tr, []
            rw = (len(syn_tr) / len(real_tr) if real_tr and syn_tr else 1.0) if real_weight == "balanced" \
                else float(real_weight)
            weights = np.asarray([1.0] * len(syn_tr) + [rw] * len(real_tr))
            scored = [r for r in real_rec if r.tool in held]
            note = []
            if use_shmp:
                feats = {id(syn): syn_feats, id(rl): real_feats, id(aug): aug_feats}
                train = [feats[id(d)][r.stem][0] for d, r in syn_tr + real_tr]
                align = None
                if align_domains and syn_tr and real_tr:
                    align = align_moments(train[:len(syn_tr)], train[len(syn_tr):])
                    train = train[:len(syn_tr)] + [align(f) for f in train[len(syn_tr):]]
                # one SVM per fold: "All" is its calibrated output, "All + CRF" the CRF on top of it
                shared = mode == "synthetic" or mode in RECAL_MODES
                model = synthetic_models.get(k) if shared and align is None else None
                if model is None:
                    model = SHMP(**{**params, "features": "all", "crf": True, "random_state": seed,
                                    "n_jobs": n_jobs, "progress": False})
                    domain = [0] * len(syn_tr) + [1] * len(real_tr) if adapt_domains and syn_tr and real_tr else None
                    model.fit_features(train, encoder=encoder, frame_weight=weights, frame_domain=domain)
                    if shared:
                        synthetic_models[k] = model
                if calib_tr:
                    model = copy.deepcopy(model).recalibrate([feats[id(d)][r.stem][0] for d, r in calib_tr],
                                                             criterion=RECAL_MODES[mode])
                    note.append(f"temperature {model.recalibration_['temperature_before']:.3g} -> "
                                f"{model.classifier_.temperature_:.3g} on {len(calib_tr)} real frames")
                for r in scored:
                    ff, ranks = real_feats[r.stem]
                    if align is not None:
                        ff = align(ff)
                    seg = ff.segments
                    P_crf, c_crf = model.predict_features(ff)
                    for n, (P, c) in zip(names, (model.predict_features(ff, use_crf=False), (P_crf, c_crf))):
                        for ev in (evs[n], evs_authors[n]):
                            ev.add(c[seg].astype(np.uint8), P[seg].astype(np.float32), ff.labels, ranks, tool=r.tool,
                                   category=r.category)
                        calib[n].add(P, seg, ff.labels)
                    if mode == modes[-1]:
                        examples[r.stem] = (r, c_crf[seg].astype(np.uint8))
                note.append(f"CRF weight {model.crf_weight_:g}")
            if use_srf:
                ts = time.perf_counter()
                srf = train_srf(_srf_spec(), _Frames(syn_tr + real_tr), size, seed, n_jobs=n_jobs,
                                frame_weight=weights)
                srf_fit += time.perf_counter() - ts
                for r in scored:
                    frame = rl.load_labelled(r)
                    ts = time.perf_counter()
                    pred = srf.predict_frame(frame)
                    srf_times["predict"] += time.perf_counter() - ts
                    srf_times["frames"] += 1
                    srf_times["pixels"] += frame.labels.size
                    for ev in (evs[SRF_NAME], evs_authors[SRF_NAME]):
                        ev.add(pred.labels, pred.proba, frame.labels, frame.ranks, tool=r.tool, category=r.category)
                    calib[SRF_NAME].add_pixels(pred.proba, frame.labels)
                    if mode == modes[-1] and not use_shmp:
                        examples[r.stem] = (r, pred.labels)
                note.append(f"SRF {srf.n_patches_} patches")
            if progress:
                print(f"  {mode:9s} fold {k + 1}/{len(groups)}: trained on {len(syn_tr)} synthetic + {len(real_tr)} "
                      f"real frames (weight {rw:.3g}), {', '.join(note)} ({time.perf_counter() - t0:.0f} s)",
                      flush=True)
        srf_times["fit"] += srf_fit
        results[mode] = {}
        for n in names:
            d = evs[n].to_dict()
            d["calibration"] = calib[n].to_dict()
            d["authors_protocol"] = evs_authors[n].to_dict()
            # each scored frame's own figures (NaN where its ground truth lacks the affordance): the mean of
            # an affordance rests on the few frames that have it
            d["frames"] = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in row.items()}
                           for row in evs[n].rows()]
            if n == SRF_NAME:
                d["fit_seconds"] = round(srf_fit, 1)
            results[mode][n] = d
            s = d["mean"]
            print(f"{mode:9s} {n:9s} F^w {s['fw']:.3f}  R^w {s['rw']:.3f}  tau {s['tau']:.3f}  "
                  f"acc {100 * s['class_accuracy']:.1f} %  NLL {d['calibration']['nll_per_pixel']:.3f}  "
                  f"(authors' protocol F^w {d['authors_protocol']['mean']['fw']:.3f})", flush=True)
    meta = {"synthetic": str(synthetic), "real": str(real), "preset": preset, "folds": [sorted(g) for g in groups],
            "n_real_frames": len(real_rec), "n_synthetic_frames": len(syn_rec), "real_weight": real_weight,
            "augment": int(augment), "method": method, "align_domains": bool(align_domains),
            "adapt_domains": bool(adapt_domains),
            "model_params": {k: v for k, v in params.items() if k not in ("progress",)},
            "seconds": round(time.perf_counter() - t0, 1)}
    if use_srf:
        n = max(srf_times["frames"], 1)
        meta["srf"] = {"params": {**size.srf_params(), "features": _srf_spec().features},
                       "fit_seconds": round(srf_times["fit"], 1),
                       "predict_seconds_per_frame": round(srf_times["predict"] / n, 3),
                       "mean_pixels_per_frame": round(srf_times["pixels"] / n)}
    _write_report(Path(out), results, meta, examples, rl)
    if progress:
        print("\n" + _affordance_text(results))
    return results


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


def _srf_spec():
    """The SRF of the benchmark: the features of section 3.3 (depth, normals, curvatures, SI+CV), as Table 3.3's."""

    return ModelSpec(SRF_NAME, "chapter3", False, "srf")


def _readable(ds) -> list:
    """The records of ``ds`` whose frames can be read with their labels (the others left out, said once)."""
    good, bad = [], []
    for r in ds.records:
        try:
            ds.load_labelled(r)
            good.append(r)
        except FrameError as e:
            bad.append(str(e))
    if bad:
        print(f"  {len(bad)} frame(s) of {ds.given_root} left out, e.g. {bad[0]}", file=sys.stderr)
    return good


def _affordance_text(results: dict) -> str:
    """F^w / R^w per affordance of every training set and model, with the thesis's Table 3.3 rows."""

    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            pa = d["affordances"]
            rows.append([mode, name] + [_fw_rw(pa.get(a, {})) for a in AFFORDANCES] + [_fw_rw(d["mean"])])
    for name, t in (("S-HMP", THESIS_TABLE_33), ("SRF", THESIS_SRF_TABLE_33)):
        if any(name == n or (name == "S-HMP" and n != SRF_NAME) for m in results.values() for n in m):
            rows.append(["thesis", name] + [f"{t[a][0]:.3f} / {t[a][1]:.3f}" for a in AFFORDANCES]
                        + [f"{t['mean'][0]:.3f} / {t['mean'][1]:.3f}"])
    return ("F^w / R^w per affordance (thesis: Table 3.3)\n"
            + markdown_table(rows, ["training", "model", *AFFORDANCES, "mean"], align=["l", "l"] + ["r"] * 8))


def _fw_rw(d: dict) -> str:
    if not d or d.get("fw") is None:
        return "-"
    return f"{d['fw']:.3f} / {'-' if d.get('rw') is None else format(d['rw'], '.3f')}"


def _write_report(out: Path, results: dict, meta: dict, examples: dict, real_ds) -> None:
    out.mkdir(parents=True, exist_ok=True)
    payload = {"meta": meta, "results": results, "thesis_table_3_3": THESIS_TABLE_33,
               "thesis_table_3_3_srf": THESIS_SRF_TABLE_33}
    has_srf = any(SRF_NAME in m for m in results.values())
    has_shmp = any(n != SRF_NAME for m in results.values() for n in m)
    thesis_rows = ([("S-HMP", THESIS_TABLE_33)] if has_shmp else []) + ([("SRF", THESIS_SRF_TABLE_33)] if has_srf else [])
    atomic_write_bytes(out / "metrics.json", json.dumps(payload, indent=1, default=json_default).encode())
    lines = ["# Real frames of unseen tools", "",
             (f"{meta['n_real_frames']} real frames (`{meta['real']}`), each scored by models that never saw its "
             f"tool ({len(meta['folds'])} groups of tools)"
             + ("; dictionaries learned on the synthetic data only" if has_shmp else "")
             + f" (`{meta['synthetic']}`, {meta['n_synthetic_frames']} frames, preset `{meta['preset']}`). "
             f"Whole frames (`full` protocol). {meta['seconds']:.0f} s."), ""]
    if has_srf:
        t = meta["srf"]
        lines += [(f"SRF (thesis section 3.4; {t['params']['n_trees']} trees, depth <= {t['params']['max_depth']}, "
                   f"features of section 3.3): {t['fit_seconds']:.0f} s training in all, "
                   f"{t['predict_seconds_per_frame']:.2f} s per scored frame (mean "
                   f"{t['mean_pixels_per_frame']} pixels), scored by the same evaluation as S-HMP."), ""]
    lines += ["## Mean over the seven affordances", ""]
    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            s = d["mean"]
            au = d.get("authors_protocol", {}).get("mean", {})
            rows.append([mode, name, f"{s['fw']:.3f}", f"{s['rw']:.3f}", f"{s['tau']:.3f}",
                         f"{100 * s['class_accuracy']:.1f}", f"{d['calibration']['nll_per_pixel']:.3f}",
                         "" if au.get("fw") is None else f"{au['fw']:.3f}"])
    for name, tab in thesis_rows:
        t = tab["mean"]
        rows.append(["thesis (8,000 real frames)", name, "", f"{t[1]:.3f}", f"{t[2]:.3f}", "", "", f"{t[0]:.3f}"])
    lines += [markdown_table(rows, ["training", "model", "F^w", "R^w", "tau", "accuracy %", "NLL / pixel",
                                    "F^w, authors' protocol"]), "",
              ("The last column scores the same maps as the authors' evaluation code does (cropped to the box of "
               "the labelled pixels, half size; `shmp.evaluation.AUTHORS`), the protocol of the thesis's Table 3.3; "
               "the other columns score whole frames."), ""]
    lines += ["## Per affordance (F^w / R^w / accuracy %; thesis F^w / R^w)", ""]
    hdr = ["training", "model"] + list(AFFORDANCES)
    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            pa = d["affordances"]
            rows.append([mode, name] + [_cell(pa.get(a, {})) for a in AFFORDANCES])
    for name, tab in thesis_rows:
        rows.append(["thesis", name] + [f"{tab[a][0]:.3f} / {tab[a][1]:.3f}" for a in AFFORDANCES])
    lines += [markdown_table(rows, hdr), ""]

    fig = new_figure((5.2, 4.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfectly calibrated")
    for mode, models in results.items():
        for name, d in models.items():
            c = d["calibration"]
            cnt = np.asarray(c["count"])
            ok = cnt > 0
            ax.plot(np.asarray(c["confidence"])[ok], np.asarray(c["accuracy"])[ok], marker="o", ms=3,
                    label=f"{mode}, {name}")
    ax.set_xlabel("confidence (max probability)")
    ax.set_ylabel("pixel accuracy")
    ax.set_title("Reliability of the probability maps")
    ax.legend(fontsize=7)
    save_figure(fig, out / "reliability.png")
    lines += ["![reliability](reliability.png)", ""]
    # where the pixels of each affordance go: the last training set's best S-HMP model (or the SRF)
    last = results[list(results)[-1]]
    best = "All + CRF" if "All + CRF" in last else next(iter(last))
    if last[best].get("confusion") is not None:
        plot_confusion(np.asarray(last[best]["confusion"]), out / "confusion.png",
                       title=f"Real frames, {list(results)[-1]}, {best}: ground truth (rows) -> prediction")
        lines += [f"Pixel confusion, {list(results)[-1]} training, {best} (rows: ground truth, normalised):", "",
                  "![confusion](confusion.png)", ""]
    if examples:
        # one frame of each category first, then the others
        by_cat = {}
        for stem in sorted(examples):
            by_cat.setdefault(examples[stem][0].category, []).append(stem)
        stems = [v[0] for v in by_cat.values()] + [x for v in by_cat.values() for x in v[1:]]
        stems = stems[:16]
        cols = 4
        rows_n = (len(stems) + cols - 1) // cols
        fig = new_figure((3.4 * cols, 1.8 * rows_n))
        for i, stem in enumerate(stems):
            rec, lab = examples[stem]
            frame = real_ds.load_labelled(rec)
            pair = np.concatenate([overlay_labels(frame.rgb, lab, legend=False),
                                   overlay_labels(frame.rgb, frame.labels, legend=False)], axis=1)
            ax = fig.add_subplot(rows_n, cols, i + 1)
            ax.imshow(pair)
            ax.set_title(stem, fontsize=7)
            ax.axis("off")
        save_figure(fig, out / "predictions.png", dpi=110)
        shown = "All + CRF" if has_shmp else SRF_NAME
        lines += [f"Real frames of unseen tools, {shown} (last training set): prediction | ground truth", "",
                  "![predictions](predictions.png)", ""]
    write_markdown(out / "report.md", "\n".join(lines))


def _cell(d: dict) -> str:
    if not d or d.get("fw") is None:
        return "-"
    acc = d.get("accuracy")
    return f"{d['fw']:.3f} / {d['rw']:.3f} / {'-' if acc is None else f'{100 * acc:.0f}'}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m shmp.experiments.real", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=None, help="synthetic dataset root (default: the preset's, generated if absent)")
    p.add_argument("--views", type=int, default=None, metavar="N",
                   help="without --data: turntable views per synthetic tool (default: 9 at the demo preset, the "
                        "preset's own otherwise); the data is generated once in data_synth/<preset>-v<N>")
    p.add_argument("--real", default=str(REAL_SAMPLE), help="real labelled frames (default: the shipped 47)")
    p.add_argument("--preset", default="demo", choices=tuple(SIZE_PRESETS))
    p.add_argument("--folds", type=int, default=6, help="groups of real tools (the number of tools: leave one out)")
    p.add_argument("--modes", default=",".join(MODES),
                   help="training sets: synthetic, real, both, recal and recal-nll (the synthetic SVM, its temperature "
                        "refitted on the real training frames for the highest F^w or the lowest NLL)")
    p.add_argument("--real-weight", default="balanced",
                   help="weight of a real frame in 'both': a number, or balanced (real and synthetic frames weigh "
                        "the same in total; default)")
    p.add_argument("--augment", type=int, default=4, metavar="N",
                   help="augmented copies of each real training frame (default 4, as the shipped default model)")
    p.add_argument("--method", default="shmp", choices=METHODS,
                   help="shmp: S-HMP's All and All + CRF (default); srf: the structured random forest of section 3.4 "
                        "(features of section 3.3); both: all three, on the same frames")
    p.add_argument("--align-domains", action="store_true",
                   help="in 'both', map the real frames' features onto the synthetic frames' moments (per dimension, "
                        "from each fold's training frames)")
    p.add_argument("--adapt-domains", action="store_true",
                   help="in 'both', train weights shared by the synthetic and real frames plus a deviation for the "
                        "real ones (feature augmentation, Daume III 2007); the real frames are labelled by both")
    p.add_argument("--out", default="experiments/runs/real")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", default=None)
    p.add_argument("--param", action="append", default=[], metavar="NAME=JSON",
                   help="extra SHMP parameter for an ablation, e.g. segment_reference=null")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)

    try:
        extra = {}
        for kv in args.param:
            k, _, v = kv.partition("=")
            extra[k.strip()] = json.loads(v)
        rw = args.real_weight if args.real_weight == "balanced" else float(args.real_weight)
        views = args.views if args.views is not None else DEFAULT_VIEWS.get(args.preset)
        data = args.data or synthetic_root(args.preset, views=views)
        run_real(data, args.real, args.out, preset=args.preset, folds=args.folds,
                 modes=tuple(m.strip() for m in args.modes.split(",") if m.strip()), real_weight=rw, augment=args.augment,
                 n_jobs=args.jobs, seed=args.seed, cache_dir=args.cache, progress=not args.no_progress,
                 model_params=extra, method=args.method, align_domains=args.align_domains,
                 adapt_domains=args.adapt_domains)
    except (ShmpError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"\nreport: {Path(args.out) / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
