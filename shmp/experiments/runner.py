"""The thesis's experiments: splits x models -> metrics, tables and plots.

For every split of every setting of an :class:`~shmp.experiments.config.ExperimentConfig`
the runner plans the split (:func:`~shmp.experiments.plan.plan_split`: the
training and test frames, and which dictionaries code which test frames),
learns the HMP dictionaries on training tools only and extracts every
frame's superpixels and pooled features once (:class:`~shmp.experiments.bank.FeatureBank`,
cached on disk), fits one SVM per feature set, and scores the test tools
with :class:`~shmp.evaluation.Evaluation`. Models that differ only by the
CRF share one SVM. A model of a frame method, the SRF (``"method": "srf"``,
thesis section 3.4) or the CNN (``"method": "cnn"``, section 3.5), trains a
frame detector (:class:`~shmp.srf.SRFDetector`, :class:`~shmp.cnn.CNNDetector`:
:func:`train_detector`) on the same training frames (it reads the frames, not
the HMP cache; the CNN also renders synthetic frames of the split's training
tools, never of a test tool) and its predictions of the same test frames are
scored by the same :class:`~shmp.evaluation.Evaluation`, so its rows sit
beside S-HMP's in every table.
:func:`~shmp.experiments.report.write_report` then writes ``metrics.json``,
``results.csv`` and ``report.md``.

The size of every stage is the experiment's preset
(:data:`~shmp.experiments.config.SIZE_PRESETS`).
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np
from sklearn.exceptions import ConvergenceWarning

from shmp.cnn import CNNDetector, CNNMaterialDetector
from shmp.cnn.file import fit_or_reuse, training_params
from shmp.core.errors import ConfigError, FrameError
from shmp.core.labels import AFFORDANCES
from shmp.core.options import memory_bytes
from shmp.evaluation import Evaluation
from shmp.experiments.bank import FeatureBank, readable_frames
from shmp.experiments.cache import ArrayStore, config_key, default_cache_dir, frame_key
from shmp.experiments.config import (
    FRAME_METHODS,
    ExperimentConfig,
    ModelSpec,
    SizePreset,
    get_size_preset,
    load_config,
)
from shmp.experiments.plan import CLUTTER, plan_split
from shmp.experiments.report import write_report
from shmp.experiments.tables import fold_std
from shmp.experiments.thesis import REFERENCES
from shmp.io import UMDDataset
from shmp.io.splits import load_split
from shmp.model import SHMP
from shmp.model.frame_features import check_roi
from shmp.srf import SRFDetector
from shmp.synthetic import tool_names as synthetic_tool_names
from shmp.synthetic.catalog import object_names

__all__ = ["run_experiment", "run_split", "train_detector", "train_model"]

#: liblinear stops at :class:`~shmp.classify.SuperpixelClassifier`'s
#: ``max_iter`` and says so; an experiment fits one SVM (and its calibration
#: and CRF folds) per feature set and split, so the warning would repeat for
#: each of them and drown the progress lines.
_LIBLINEAR_WARNING = "Liblinear failed to converge"


def _fit_features(model, features, encoder):
    """``model.fit_features`` without liblinear's convergence warnings."""

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_LIBLINEAR_WARNING, category=ConvergenceWarning)
        return model.fit_features(features, encoder=encoder)


def _fit_and_score(cfg: ExperimentConfig, base_params, ftrain, ftest, test_records, seed, encoders, n_jobs=1):
    """One SVM per distinct feature set; scores with and without the CRF as the specs ask."""

    specs_shmp = [m for m in cfg.models if m.method == "shmp"]
    evals = {m.name: Evaluation(cfg.protocol, no_affordance=cfg.no_affordance) for m in specs_shmp}
    examples = {}
    by_features: dict[str, list[ModelSpec]] = {}
    for m in specs_shmp:
        by_features.setdefault(json.dumps(m.features), []).append(m)
    rec_by_stem = {r.stem: r for r in test_records}
    for specs in by_features.values():
        feats = specs[0].features
        use_crf = any(s.crf for s in specs)
        models = {}
        for ek, enc in encoders.items():
            tr = ftrain[ek].frames()  # read one frame at a time as the SVM is trained
            if not tr:
                continue
            model = SHMP(**{**base_params, "features": feats, "crf": use_crf, "random_state": seed,
                            "progress": False, "n_jobs": n_jobs})
            models[ek] = _fit_features(model, tr, enc)
        for ek, fdict in ftest.items():
            model = models.get(ek)
            if model is None:
                continue
            for stem, (ff, ranks) in fdict.items():
                # "All" scores the SVM's labels and probabilities, "All + CRF" what the CRF
                # produces: its labels and (crf_proba) its marginals
                out = {False: model.predict_features(ff, use_crf=False)}
                if use_crf:
                    out[True] = model.predict_features(ff)
                seg = ff.segments
                rec = rec_by_stem[stem]
                for s in specs:
                    P, c = out[bool(s.crf)]
                    lab = c[seg].astype(np.uint8)
                    evals[s.name].add(lab, P[seg].astype(np.float32), ff.labels, ranks, tool=rec.tool,
                                      category=rec.category)
                    if len(examples.setdefault(s.name, [])) < cfg.overlays and _shows_new_category(examples[s.name], rec):
                        examples[s.name].append((rec, lab))
    return evals, examples


def _shows_new_category(examples, rec) -> bool:
    return all(r.category != rec.category for r, _ in examples)


def _synthetic_tools(split: str, train, test, root=None) -> list[str]:
    """The tools the CNN's generator may render for ``split``: its training side, never a test tool.

    A named split's training tools (:func:`shmp.io.splits.load_split`, with
    the dataset's own split files first), or for ``clutter`` (every tool)
    the tools of the training frames; in the generator's catalogue, less
    any tool of the test side.
    """
    head, _, base = str(split).strip().partition(":")
    name = base if head == CLUTTER else str(split).strip()  # "fold:3" is a split name of its own
    tools = load_split(name, root).train if name else train.tools
    held = set(test.tools) - set(train.tools)  # split "all": both sides hold every tool
    return [t for t in synthetic_tool_names() if t in set(tools) and t not in held]


def _synthetic_objects(split: str, test, root=None) -> list[str]:
    """The non-tool objects the extended stream may render for ``split``: every one of the generator's
    catalogue but those on its test side (an object fold's held-out objects)."""
    held = set(test.tools)
    return [o for o in object_names() if o not in held]


def _extended(ds) -> bool:
    """Whether ``ds`` is extended synthetic data (``shmp generate --extended``: non-tool objects)."""
    opts = (getattr(ds, "manifest", None) or {}).get("data_options") or {}
    return bool(opts.get("objects"))


def train_detector(spec: ModelSpec, train, preset, seed: int = 0, n_jobs: int = 1, manifest: dict | None = None,
                   frame_weight=None, synthetic_tools=None, synthetic_objects=None, extended: bool = False,
                   folder=None, progress: bool = False):
    """A fitted frame detector of ``spec`` (method ``srf`` or ``cnn``) on the frames of ``train``.

    Parameters
    ----------
    spec : ModelSpec
        Its ``method`` picks :class:`~shmp.srf.SRFDetector` (``"srf"``) or
        :class:`~shmp.cnn.CNNDetector` (``"cnn"``), its ``features`` the
        kinds of section 3.3 it reads.
    train : UMDDataset or sequence of Frame
        Labelled training frames (those the S-HMP models of the split learn from).
    preset : str or SizePreset
        The detector's size (:meth:`~shmp.experiments.config.SizePreset.srf_params`,
        :meth:`~shmp.experiments.config.SizePreset.cnn_params`).
    seed : int
        ``random_state``: the same frames and seed give the same trees (or,
        on the CPU, the same weights).
    n_jobs : int
        Threads growing the trees (SRF).
    manifest : dict, optional
        Recorded in the model's data manifest.
    frame_weight : array-like, optional
        SRF only: per-frame weights (:meth:`shmp.srf.SRFDetector.fit`: more
        patches drawn from heavier frames).
    synthetic_tools : sequence of str, optional
        CNN only: the tools the generator renders during training; pass the
        split's training side (None: the tools of ``train``), so that no
        test tool is ever seen.
    synthetic_objects : sequence of str, optional
        CNNs with ``extended``: the non-tool objects the generator may render
        (None: all); pass those off the split's test side.
    extended : bool
        CNNs: render the extended synthetic data of chapter 4 (always for
        ``cnn-material``, :class:`~shmp.cnn.CNNMaterialDetector`; for
        ``cnn`` when the experiment's data is extended, so that the two
        networks of Table 4.1 see the same frames).
    folder : path-like, optional
        CNNs: the network is written under it, named by the split, the
        model's name and a key over its training parameters and the
        training frames' contents (:func:`network_path`); a network already
        there is reused, and a checkpoint left by a stopped run is resumed
        (:func:`shmp.cnn.file.fit_or_reuse`). ``train`` must then be a
        dataset (its records name the frames). None: trained in memory.
    progress : bool
        CNNs: a progress bar with the loss.

    Raises
    ------
    ConfigError
        ``spec`` is not of a frame method (:data:`~shmp.experiments.config.FRAME_METHODS`).
    MissingDependencyError
        A CNN without PyTorch (``pip install 'shmp[cnn]'``).

    References
    ----------
    Thesis section 3.4 (K = 8 trees, D_t = 64, N = 16, |L| = 10); section 3.5, Table 3.1 (the CNN).
    """

    sp = get_size_preset(preset)
    if spec.method == "srf":
        model = SRFDetector(**{**sp.srf_params(), "features": spec.features, "random_state": seed,
                               "n_jobs": int(n_jobs)})
        return model.fit(train, frame_weight=frame_weight, manifest=manifest)
    if spec.method in ("cnn", "cnn-material"):
        if frame_weight is not None:
            raise ConfigError(f"model {spec.name!r}: the CNN takes no frame weights")
        tools = sorted({t for t in getattr(train, "tools", ()) if t in set(synthetic_tool_names())}) \
            if synthetic_tools is None else list(synthetic_tools)
        cls = CNNMaterialDetector if spec.method == "cnn-material" else CNNDetector
        objects = None if synthetic_objects is None else list(synthetic_objects)
        model = cls(**{**sp.cnn_params(), "features": spec.features, "random_state": seed,
                       "synthetic_tools": tools, "extended": bool(extended or spec.method == "cnn-material"),
                       "synthetic_objects": objects, "progress": bool(progress)})
        if folder is None:
            return model.fit(train, manifest=manifest)
        return fit_or_reuse(model, network_path(folder, spec, model, train.records, manifest), train,
                            manifest=manifest)[0]
    raise ConfigError(f"model {spec.name!r}: method {spec.method!r} is not a frame detector; "
                      f"use one of {list(FRAME_METHODS)}")




def network_path(folder, spec: ModelSpec, model, records, manifest: dict | None = None) -> Path:
    """Where an experiment keeps the network of ``spec`` trained on ``records``: ``<folder>/<split>-<name>-<key>.npz``.

    The key is a SHA-1 (:func:`~shmp.experiments.cache.config_key`, the shmp
    version included) over the model's training parameters
    (:func:`shmp.cnn.file.training_params`), ``manifest`` and the contents
    of the training frames (:func:`~shmp.experiments.cache.frame_key`): a
    network is reused only by a run that would train the same one.
    """
    manifest = dict(manifest or {})
    key = config_key(training_params(model), manifest, [frame_key(r) for r in records])[:16]
    stem = "-".join(_slug(str(x)) for x in (manifest.get("split", "split"), spec.name))
    return Path(folder) / f"{stem}-{key}.npz"


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "._" else "_" for c in text).strip("_") or "model"


def _detector_info(spec: ModelSpec, model, n_train: int, seconds: float) -> tuple[dict, str]:
    """A detector's per-model info for ``metrics.json`` and its progress line."""
    info = {"method": spec.method, "n_train": n_train, "fit_seconds": round(seconds, 2), "predict_seconds": 0.0}
    if spec.method == "srf":
        info["n_patches"] = model.n_patches_
        what = f"{model.n_patches_} patches"
    else:
        info["n_steps"] = int(model.n_steps_done_)
        info["synthetic_tools"] = list(model.synthetic_tools)
        info["final_loss"] = float(model.loss_curve_[-1]) if len(model.loss_curve_) else None
        what = f"{model.n_steps_done_} steps, synthetic frames of {len(model.synthetic_tools)} tools"
        trained = getattr(model, "data_manifest_", {}).get("train_seconds")
        # the network file of an earlier run (train_detector's folder): read, not trained (far less than its time)
        if trained is not None and seconds < 0.5 * trained:
            info.update(fit_seconds=float(trained), reused=True)
            return info, (f"  {spec.method.upper()} {spec.name!r}: {n_train} training frames, {what}, {trained:.0f} s "
                          f"(trained by an earlier run, reused)")
    return info, f"  {spec.method.upper()} {spec.name!r}: {n_train} training frames, {what}, {seconds:.0f} s"


def _fit_and_score_detectors(cfg: ExperimentConfig, ds: UMDDataset, plan, preset: SizePreset, bank: FeatureBank,
                             seed: int):
    """The frame detectors of ``cfg`` (SRF and CNN models) on one split: trained on its training frames,
    scored on its test frames.

    The frames are those of the S-HMP models (``plan``), less the frames the
    bank found bad; a test frame that cannot be read is recorded as bad and
    left out. A CNN renders synthetic frames of the split's training tools
    only (:func:`_synthetic_tools`). Scores go to the same :class:`Evaluation`
    as S-HMP's, fed with each detector's ``predict_frame``.
    Returns ``(evals, examples, infos)``, the last ``{name: per-model info}``.
    """
    specs = [m for m in cfg.models if m.method in FRAME_METHODS]
    evals = {m.name: Evaluation(cfg.protocol, no_affordance=cfg.no_affordance) for m in specs}
    examples: dict = {}
    infos: dict = {}
    if not specs:
        return evals, examples, infos
    train = readable_frames(plan.train, bank.bad)
    tools = _synthetic_tools(plan.split, plan.train, plan.test, ds.root)
    objects = _synthetic_objects(plan.split, plan.test, ds.root)
    models = {}
    for m in specs:
        t0 = time.perf_counter()
        models[m.name] = train_detector(m, train, preset, seed, n_jobs=bank.n_jobs, synthetic_tools=tools,
                                        synthetic_objects=objects, extended=_extended(ds),
                                        manifest={"split": plan.split, "preset": preset.name},
                                        folder=bank.store.root / "cnn", progress=bank.progress)
        infos[m.name], line = _detector_info(m, models[m.name], len(train), time.perf_counter() - t0)
        if bank.progress:
            print(line, flush=True)
    n_test = 0
    for rec in plan.test.records:
        if rec.stem in bank.bad:
            continue
        try:
            frame = ds.load_labelled(rec)
        except FrameError as e:
            bank.bad[rec.stem] = str(e)
            continue
        n_test += 1
        for m in specs:
            t0 = time.perf_counter()
            pred = models[m.name].predict_frame(frame)
            infos[m.name]["predict_seconds"] += time.perf_counter() - t0
            evals[m.name].add(pred.labels, pred.proba, frame.labels, frame.ranks, tool=rec.tool,
                              category=rec.category)
            if len(examples.setdefault(m.name, [])) < cfg.overlays and _shows_new_category(examples[m.name], rec):
                examples[m.name].append((rec, pred.labels))
    for m in specs:
        infos[m.name]["n_test"] = n_test
        infos[m.name]["predict_seconds"] = round(infos[m.name]["predict_seconds"], 2)
    return evals, examples, infos


def run_split(ds: UMDDataset, split: str, cfg: ExperimentConfig, preset: SizePreset, bank: FeatureBank,
              seed: int = 0, dictionaries: str = "per-split"):
    """Train on the training tools of ``split`` and score its test tools.

    Returns
    -------
    evals : dict
        ``{model name: Evaluation}``.
    examples : dict
        ``{model name: [(record, predicted labels), ...]}`` for the overlays.
    info : dict
        The split's name and frame and tool counts (of the S-HMP models);
        ``models`` holds, per SRF or CNN model, its own counts and times.
    """
    plan = plan_split(ds, split, preset, dictionaries, seed)
    # One encoder codes every raw kind, whatever the models use: its dictionaries
    # and features are then shared (cached) by every experiment on the same
    # training tools, and each model selects its columns.
    kinds = cfg.coded_kinds()
    encoders, ftrain, ftest = {}, {}, {}
    has_shmp = any(m.method == "shmp" for m in cfg.models)
    for d in plan.dictionaries if has_shmp else ():
        # two groups: the SVM that scores the test tools of group A learns from
        # *every* training frame coded by group B's dictionaries (one feature
        # space per SVM, and the whole training side, as with per-split
        # dictionaries); group B's dictionaries never saw a tool of A.
        enc, key = bank.encoder(d.train, kinds, seed, label=d.label)
        encoders[key] = enc
        # lazily: the cache's entries are read a frame at a time, for training and for scoring
        ftrain[key] = bank.features(plan.train.records, enc, key, desc=f"{split} train features", lazy=True)
        ftest[key] = bank.features(d.scored, enc, key, desc=f"{split} test features", lazy=True)
    evals, examples = _fit_and_score(cfg, bank.base_params, ftrain, ftest, plan.test.records, seed, encoders,
                                     n_jobs=bank.n_jobs)
    det_evals, det_examples, det_infos = _fit_and_score_detectors(cfg, ds, plan, preset, bank, seed)
    evals = {m.name: {**evals, **det_evals}[m.name] for m in cfg.models}  # the config's order
    examples.update(det_examples)
    info = {"split": split, "n_train": len({stem for v in ftrain.values() for stem in v}),
            "n_train_per_svm": [len(v) for v in ftrain.values()],
            "n_test": sum(len(v) for v in ftest.values()), "train_tools": len(plan.train.tools),
            "test_tools": len(plan.test.tools)}
    info["models"] = det_infos
    return evals, examples, info


def run_experiment(config, data, out, preset: str = "demo", n_jobs: int = 2, seed: int = 0, cache_dir=None,
                   progress: bool = True, memory=None, roi=None) -> dict:
    """Run an experiment and write its report.

    Parameters
    ----------
    config : ExperimentConfig or str
        A config or its name/path (see :func:`~shmp.experiments.config.load_config`).
    data : path-like
        Dataset root in the UMD layout.
    out : path-like
        Output folder: ``metrics.json``, ``results.csv``, ``report.md``, PNGs.
    preset : {"tiny", "demo", "thesis"}
        The experiment's preset: the size of every stage (:data:`SIZE_PRESETS`).
    n_jobs : int
        Worker processes for feature extraction.
    seed : int
    cache_dir : path-like, optional
        Feature cache (default :func:`~shmp.experiments.cache.default_cache_dir`).
    memory : int, str or None
        Every S-HMP model's training budget (:class:`~shmp.model.SHMP`'s
        ``memory``, e.g. ``"4GB"``); the frames' features are read from the
        cache one frame at a time whatever it is. None: no bound.
    roi : None or "support-plane"
        Every S-HMP model's region of interest (:class:`~shmp.model.SHMP`'s
        ``roi``): the frames are coded, trained on and labelled there only,
        the rest is background (``make ... ROI=support-plane``).

    Returns
    -------
    dict
        The content of ``metrics.json``.
    """

    cfg = config if isinstance(config, ExperimentConfig) else load_config(config)
    sp = get_size_preset(preset)
    ds = UMDDataset(data)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = ArrayStore(cache_dir or default_cache_dir())
    params = sp.model_params()
    if memory is not None:
        params["memory"] = memory_bytes(memory)  # a bad size fails before any work
    if roi is not None:
        params["roi"] = check_roi(roi)
    bank = FeatureBank(ds, params, store, n_jobs=n_jobs, progress=progress)
    t0 = time.perf_counter()
    results: dict = {}
    examples: dict = {}
    for setting, splits in cfg.settings.items():
        for split in splits:
            if progress:
                print(f"[{cfg.name}] {setting}: {split}", flush=True)
            evals, ex, info = run_split(ds, split, cfg, sp, bank, seed, cfg.dictionaries_for(setting))
            own = info.pop("models", {})
            for name, ev in evals.items():
                results.setdefault(setting, {}).setdefault(name, []).append(({**info, **own.get(name, {})}, ev))
            for name, e in ex.items():
                examples.setdefault((setting, name), []).extend(e)
    metrics = _summarise(cfg, results, ds, sp.name, seed, time.perf_counter() - t0, bank.bad)
    write_report(cfg, metrics, examples, ds, out)
    return metrics


def _summarise(cfg, results, ds, preset, seed, seconds, bad) -> dict:
    out = {"experiment": cfg.name, "description": cfg.description, "data": str(ds.given_root),
           "manifest": ds.manifest, "preset": preset, "seed": seed, "protocol": cfg.protocol,
           "dictionaries": cfg.dictionaries, "reference": cfg.reference,
           "thesis": REFERENCES.get(cfg.reference) if cfg.reference else None, "seconds": round(seconds, 1),
           "bad_frames": [{"frame": k, "reason": v} for k, v in sorted(bad.items())], "settings": {}}
    specs = {m.name: m for m in cfg.models}
    for setting, models in results.items():
        s = out["settings"][setting] = {}
        for name, runs in models.items():
            accs = [ev.summary()["class_accuracy"] for _, ev in runs]
            pooled = Evaluation(cfg.protocol, no_affordance=cfg.no_affordance)
            for _, ev in runs:
                pooled.merge(ev)
            per_aff = {a: [ev.per_affordance()[a]["accuracy"] for _, ev in runs] for a in AFFORDANCES}
            s[name] = {
                "method": specs[name].method,
                "kinds": list(specs[name].kinds()),
                "class_accuracy_mean": float(np.nanmean(accs)),
                "class_accuracy_std": fold_std(accs),  # ddof=1, as MATLAB's std
                "per_split": [{**info, **ev.to_dict()} for info, ev in runs],
                "pooled": pooled.to_dict(),
                "affordance_accuracy_mean": {a: _nanmean_or_none(v) for a, v in per_aff.items()},
            }
    return out


def _nanmean_or_none(v):
    v = np.asarray([np.nan if x is None else x for x in v], float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else None


def train_model(ds: UMDDataset, split: str, spec: ModelSpec, preset: str, bank: FeatureBank, seed: int = 0,
                kinds=None):
    """A fitted model of ``spec`` for the training side of ``split``.

    S-HMP: a :class:`~shmp.model.SHMP` from the bank's cache; ``kinds``
    (default: the spec's) are the kinds the encoder codes; pass
    ``CHAPTER2_KINDS`` to reuse the dictionaries and features cached by
    the experiments. SRF or CNN (``spec.method`` in ``"srf"``, ``"cnn"``):
    a frame detector (:func:`train_detector`) on the same frames; the CNN
    renders synthetic frames of the split's training tools only.
    """

    sp = get_size_preset(preset)
    train, _ = ds.split(split)
    train = train.subsample(per_tool=sp.train_per_tool)
    if spec.method in FRAME_METHODS:
        _, test = ds.split(split)
        cnn = spec.method in ("cnn", "cnn-material")
        tools = _synthetic_tools(split, train, test, ds.root) if cnn else None
        objects = _synthetic_objects(split, test, ds.root) if cnn else None
        train = readable_frames(train, bank.bad)
        return train_detector(spec, train, sp, seed, n_jobs=bank.n_jobs, synthetic_tools=tools,
                              synthetic_objects=objects, extended=_extended(ds),
                              manifest={"split": split, "preset": sp.name, "manifest": ds.manifest})
    kinds = list(spec.kinds() if kinds is None else kinds)
    enc, key = bank.encoder(train, kinds, seed, label=f"for {split}")
    feats = bank.features(train.records, enc, key, desc=f"{split} train features", lazy=True)
    model = SHMP(**{**bank.base_params, "features": spec.features, "crf": spec.crf, "random_state": seed,
                    "progress": False})
    model.data_manifest_ = {"dataset": ds.given_root.name, "split": split, "tools": sorted(train.tools),
                            "n_frames": len(feats), "manifest": ds.manifest, "preset": sp.name}
    return _fit_features(model, feats.frames(), enc)
