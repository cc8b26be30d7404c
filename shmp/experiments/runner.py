"""The thesis's experiments: splits x models -> metrics, tables and plots.

An experiment is a small JSON config (``experiments/<name>.json``)::

    {"name": "table22",
     "settings": {"known": ["fold:1", ..., "fold:10"], "novel": ["novel_split"]},
     "models": [{"name": "Appearance", "features": "appearance", "crf": false},
                {"name": "All + CRF", "features": "all", "crf": true}],
     "tables": ["accuracy"]}

For every split of every setting the runner learns HMP dictionaries on the
training tools only (or, with ``"dictionaries": "two-groups"``, the thesis's
two dictionary groups: a test tool is scored by an SVM trained on every
training frame coded by the dictionaries of the group the test tool is not
in), extracts superpixels and pooled features of every frame once
(cached on disk, see :mod:`shmp.experiments.cache`), fits one SVM per feature
set, and scores the test tools with :class:`~shmp.experiments.protocol.Evaluation`.
Models that differ only by the CRF share one SVM.

Work is spread over frames with joblib; ``joblib.parallel_config(backend="dask")``
hands it to a Dask cluster unchanged, since every task is a pure function of
(dataset root, record, configuration).
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from shmp.data.dataset import UMDDataset
from shmp.data.io import atomic_write_bytes
from shmp.data.labels import AFFORDANCES
from shmp.errors import ConfigError, DataError, FrameError
from shmp.experiments.cache import ArrayStore, config_key, default_cache_dir, frame_key
from shmp.experiments.protocol import Evaluation

__all__ = ["ModelSpec", "ExperimentConfig", "SizePreset", "SIZE_PRESETS", "FeatureBank", "run_experiment",
           "load_config"]


@dataclass(frozen=True)
class ModelSpec:
    """One column of a results table: a feature set, with or without the CRF."""

    name: str
    features: object = "all"
    crf: bool = False


@dataclass(frozen=True)
class SizePreset:
    """How big each stage runs (``PRESET=`` of the Make targets).

    Attributes
    ----------
    hmp_preset : str
        :class:`~shmp.hmp.HMPEncoder` preset (``tiny``, ``demo``, ``thesis``).
    n_segments : int
        Superpixels per frame (the thesis: about 300).
    train_per_tool, test_per_tool : int or None
        At most this many frames per tool on each side (evenly spread).
    dict_frames : int
        Frames sampled for dictionary learning.
    """

    name: str
    hmp_preset: str
    n_segments: int
    train_per_tool: int | None
    test_per_tool: int | None
    dict_frames: int


SIZE_PRESETS = {
    "tiny": SizePreset("tiny", "tiny", 60, None, None, 40),
    "demo": SizePreset("demo", "demo", 300, None, None, 60),
    "umd": SizePreset("umd", "thesis", 300, None, None, 400),
}


@dataclass(frozen=True)
class ExperimentConfig:
    name: str
    settings: dict
    models: tuple
    description: str = ""
    tables: tuple = ("accuracy",)
    protocol: str = "authors"
    dictionaries: object = "per-split"  # or {setting: mode}
    overlays: int = 4

    def __post_init__(self):
        if not self.settings:
            raise ConfigError(f"experiment {self.name!r} has no settings")
        if not self.models:
            raise ConfigError(f"experiment {self.name!r} has no models")
        modes = self.dictionaries.values() if isinstance(self.dictionaries, dict) else [self.dictionaries]
        if any(m not in ("per-split", "two-groups") for m in modes):
            raise ConfigError(f"dictionaries must be 'per-split' or 'two-groups' (or a dict of them per setting), "
                              f"got {self.dictionaries!r}")

    def dictionaries_for(self, setting: str) -> str:
        """How the dictionaries of ``setting`` are learned."""
        if isinstance(self.dictionaries, dict):
            return self.dictionaries.get(setting, "per-split")
        return self.dictionaries
        bad = [t for t in self.tables if t not in ("accuracy", "metrics", "features")]
        if bad:
            raise ConfigError(f"unknown table kind(s) {bad}")

    @classmethod
    def from_dict(cls, d: dict) -> "ExperimentConfig":
        try:
            models = tuple(ModelSpec(m["name"], m.get("features", "all"), bool(m.get("crf", False)))
                           for m in d["models"])
            return cls(name=d["name"], settings={k: list(v) for k, v in d["settings"].items()}, models=models,
                       description=d.get("description", ""), tables=tuple(d.get("tables", ("accuracy",))),
                       protocol=d.get("protocol", "authors"), dictionaries=d.get("dictionaries", "per-split"),
                       overlays=int(d.get("overlays", 4)))
        except (KeyError, TypeError) as e:
            raise ConfigError(f"experiment config is missing or mistypes {e}") from None


def load_config(path_or_name) -> ExperimentConfig:
    """An experiment config from a JSON path or a name in ``experiments/``."""
    p = Path(path_or_name)
    if not p.suffix:
        cands = [Path.cwd() / "experiments" / f"{path_or_name}.json",
                 Path(__file__).resolve().parents[2] / "experiments" / f"{path_or_name}.json"]
        p = next((c for c in cands if c.is_file()), cands[-1])
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise DataError(p, "experiment config not found") from None
    except ValueError as e:
        raise DataError(p, f"not valid JSON: {e}") from None
    return ExperimentConfig.from_dict(d)


# --------------------------------------------------------------------------- features with a cache
def _task_extract(base_params, enc_state, root, records, n_threads):
    """Extract FrameFeatures for some records (a joblib/Dask task; pure)."""
    from shmp.hmp import HMPEncoder
    from shmp.model import SHMP

    if n_threads:
        try:
            import numba

            numba.set_num_threads(n_threads)
        except Exception:  # noqa: BLE001 - threading layer may refuse; correctness is unaffected
            pass
    ds = UMDDataset(root, frames="all")
    model = SHMP(**base_params)
    enc = HMPEncoder.from_state(*enc_state)
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for rec in records:
            try:
                frame = ds.load_labelled(rec)
                ff = model._extract(frame, enc)[0]
                ff.group = rec.tool
                ff.name = rec.stem
                arrays = ff.to_arrays()
                if frame.ranks is not None:
                    arrays["ranks"] = frame.ranks
                out.append((rec, arrays, None))
            except FrameError as e:
                out.append((rec, None, str(e)))
    return out


class FeatureBank:
    """Per-frame features of one encoder, computed once and kept on disk.

    Parameters
    ----------
    dataset : UMDDataset
    base_params : dict
        :class:`~shmp.model.SHMP` parameters for segmentation and coding.
    store : ArrayStore
    n_jobs : int
    progress : bool
    """

    def __init__(self, dataset: UMDDataset, base_params: dict, store: ArrayStore, n_jobs: int = 1,
                 progress: bool = True):
        self.dataset = dataset
        self.base_params = dict(base_params)
        self.store = store
        self.n_jobs = n_jobs
        self.progress = progress
        self.bad: dict[str, str] = {}

    # encoders --------------------------------------------------------------
    def encoder(self, train: UMDDataset, kinds, seed: int, label: str = ""):
        """HMP dictionaries learned from ``train`` only (cached)."""
        from shmp.hmp import HMPEncoder
        from shmp.model import SHMP

        keys = sorted(frame_key(r) for r in train.records)
        key = config_key("encoder", keys, list(kinds), self.base_params.get("hmp_preset"),
                         self.base_params.get("dict_frames"), seed)
        hit = self.store.load("encoders", key)
        if hit is not None:
            return HMPEncoder.from_state(*hit), key
        model = SHMP(**{**self.base_params, "features": list(kinds), "random_state": seed,
                        "progress": self.progress})
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.fit_encoder(_good_frames(train, self.bad))
        arrays, meta = model.encoder_.get_state()
        self.store.save("encoders", key, arrays, meta)
        if self.progress:
            print(f"  dictionaries {label}: learned from {len(train)} frames in {time.perf_counter() - t0:.0f} s")
        return model.encoder_, key

    # features --------------------------------------------------------------
    def features(self, records, encoder, enc_key: str, desc: str = "features"):
        """``{stem: (FrameFeatures, ranks)}`` for the records (bad frames left out)."""
        from shmp.model import FrameFeatures

        seg_cfg = {k: self.base_params.get(k) for k in ("n_segments", "slic_alpha", "slic_beta", "slic_gamma")}
        keys = {r.stem: config_key("features", frame_key(r), enc_key, seg_cfg) for r in records}
        todo = [r for r in records if not self.store.has("features", keys[r.stem]) and r.stem not in self.bad]
        if todo:
            enc_state = encoder.get_state()
            params = {**self.base_params, "progress": False, "n_jobs": 1}
            n_jobs = max(1, min(int(self.n_jobs), len(todo)))
            # small tasks: each result is cached as soon as it returns (an
            # interrupted run loses little) and a worker never holds many frames
            size = max(1, min(4, -(-len(todo) // (4 * n_jobs))))
            chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
            bar = tqdm(total=len(todo), desc=desc, unit="frame", disable=not self.progress)
            if n_jobs == 1:
                results = (_task_extract(params, enc_state, self.dataset.given_root, [r], 0) for r in todo)
            else:
                from joblib import Parallel, delayed

                results = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                    delayed(_task_extract)(params, enc_state, self.dataset.given_root, c, 1) for c in chunks)
            for batch in results:
                for rec, arrays, err in batch:
                    if err is not None:
                        self.bad[rec.stem] = err
                    else:
                        self.store.save("features", keys[rec.stem], arrays, {"frame": rec.stem})
                    bar.update(1)
            bar.close()
        out = {}
        for r in records:
            if r.stem in self.bad:
                continue
            hit = self.store.load("features", keys[r.stem])
            if hit is None:
                self.bad[r.stem] = "features could not be computed"
                continue
            arrays, _ = hit
            ranks = arrays.pop("ranks", None)
            out[r.stem] = (FrameFeatures.from_arrays(arrays, group=r.tool, name=r.stem), ranks)
        return out


def _good_frames(ds: UMDDataset, bad: dict):
    """A lazy sequence over the readable frames of ``ds`` (bad ones recorded)."""
    good = []
    for r in ds.records:
        if r.stem in bad:
            continue
        try:
            ds.load(r)
            good.append(r)
        except FrameError as e:
            bad[r.stem] = str(e)
    return ds._derive(good)


# --------------------------------------------------------------------------- one split
def _groups_of_tools(tools, seed: int):
    """The thesis's two dictionary groups: tools of each category dealt alternately."""
    from shmp.data.io import category_of

    rng = np.random.default_rng(seed)
    by_cat: dict[str, list[str]] = {}
    for t in sorted(tools):
        by_cat.setdefault(category_of(t), []).append(t)
    a, b = set(), set()
    for cat in sorted(by_cat):
        ts = list(by_cat[cat])
        rng.shuffle(ts)
        for i, t in enumerate(ts):
            (a if i % 2 == 0 else b).add(t)
    return a, b


def _two_group_plan(tools, test_records, seed: int):
    """``[(dictionary tools, test records scored with them), ...]`` of the two-groups mode.

    Each test record goes with the dictionaries learned on the group of
    tools (:func:`_groups_of_tools`) that does not hold its tool; a group
    with no test record to score is left out.
    """
    ga, gb = _groups_of_tools(tools, seed)
    plan = []
    for mine, other in ((ga, gb), (gb, ga)):
        scored = [r for r in test_records if r.tool in mine]
        if scored:
            plan.append((sorted(other), scored))
    return plan


def _fit_and_score(cfg: ExperimentConfig, base_params, ftrain, ftest, test_records, seed, encoders, n_jobs=1):
    """One SVM per distinct feature set; scores with and without the CRF as the specs ask."""
    from shmp.model import SHMP

    evals = {m.name: Evaluation(cfg.protocol) for m in cfg.models}
    examples = {}
    by_features: dict[str, list[ModelSpec]] = {}
    for m in cfg.models:
        by_features.setdefault(json.dumps(m.features), []).append(m)
    rec_by_stem = {r.stem: r for r in test_records}
    for fkey, specs in by_features.items():
        feats = specs[0].features
        use_crf = any(s.crf for s in specs)
        models = {}
        for ek, enc in encoders.items():
            tr = [ff for stem, (ff, _) in ftrain[ek].items()]
            if not tr:
                continue
            model = SHMP(**{**base_params, "features": feats, "crf": use_crf, "random_state": seed,
                            "progress": False, "n_jobs": n_jobs})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                models[ek] = model.fit_features(tr, encoder=enc)
        for ek, fdict in ftest.items():
            model = models.get(ek)
            if model is None:
                continue
            for stem, (ff, ranks) in fdict.items():
                P, c_crf = model.predict_features(ff)
                c_svm = np.argmax(P, axis=1)
                seg = ff.segments
                proba = P[seg].astype(np.float32)
                rec = rec_by_stem[stem]
                for s in specs:
                    lab = (c_crf if s.crf else c_svm)[seg].astype(np.uint8)
                    evals[s.name].add(lab, proba, ff.labels, ranks, tool=rec.tool, category=rec.category)
                    if len(examples.setdefault(s.name, [])) < cfg.overlays and _shows_new_category(examples[s.name], rec):
                        examples[s.name].append((rec, lab))
    return evals, examples


def _shows_new_category(examples, rec) -> bool:
    return all(r.category != rec.category for r, _ in examples)


def run_split(ds: UMDDataset, split: str, cfg: ExperimentConfig, preset: SizePreset, bank: FeatureBank,
              seed: int = 0, dictionaries: str = "per-split"):
    """Train on the training tools of ``split`` and score its test tools."""
    from shmp.geometry import RAW_FEATURE_KINDS
    from shmp.model import resolve_features

    train, test = ds.split(split)
    train = train.subsample(per_tool=preset.train_per_tool)
    test = test.subsample(per_tool=preset.test_per_tool)
    if len(train) == 0 or len(test) == 0:
        raise DataError(ds.given_root, f"split {split}: {len(train)} training and {len(test)} test frames "
                                       "with labels; both sides need frames")
    # One encoder codes every raw kind, whatever the models use: its dictionaries
    # and features are then shared (cached) by every experiment on the same
    # training tools, and each model selects its columns.
    kinds = list(RAW_FEATURE_KINDS)
    for m in cfg.models:
        resolve_features(m.features)  # fail early on an unknown kind
    encoders, ftrain, ftest = {}, {}, {}
    if dictionaries == "per-split":
        enc, key = bank.encoder(train, kinds, seed, label=f"for {split}")
        encoders[key] = enc
        ftrain[key] = bank.features(train.records, enc, key, desc=f"{split} train features")
        ftest[key] = bank.features(test.records, enc, key, desc=f"{split} test features")
    else:
        # Thesis section 2.7.1: two dictionary groups; a test tool is scored
        # with the dictionaries of the group it is not in. The SVM that scores
        # the test tools of group A learns from *every* training frame coded
        # by group B's dictionaries (one feature space per SVM, and the whole
        # training side, as with per-split dictionaries); group B's
        # dictionaries never saw a tool of A.
        for dict_tools, scored in _two_group_plan(ds.tools, test.records, seed):
            enc, key = bank.encoder(ds.select(dict_tools), kinds, seed, label="group")
            encoders[key] = enc
            ftrain[key] = bank.features(train.records, enc, key, desc=f"{split} train features")
            ftest[key] = bank.features(scored, enc, key, desc=f"{split} test features")
    evals, examples = _fit_and_score(cfg, bank.base_params, ftrain, ftest, test.records, seed, encoders,
                                     n_jobs=bank.n_jobs)
    info = {"split": split, "n_train": len({stem for v in ftrain.values() for stem in v}),
            "n_train_per_svm": [len(v) for v in ftrain.values()],
            "n_test": sum(len(v) for v in ftest.values()), "train_tools": len(train.tools),
            "test_tools": len(test.tools)}
    return evals, examples, info


# --------------------------------------------------------------------------- whole experiment
def run_experiment(config, data, out, preset: str = "demo", n_jobs: int = 2, seed: int = 0, cache_dir=None,
                   progress: bool = True) -> dict:
    """Run an experiment and write its report.

    Parameters
    ----------
    config : ExperimentConfig or str
        A config or its name/path (see :func:`load_config`).
    data : path-like
        Dataset root in the UMD layout.
    out : path-like
        Output folder: ``metrics.json``, ``results.csv``, ``report.md``, PNGs.
    preset : {"tiny", "demo", "umd"}
        Size of every stage (:data:`SIZE_PRESETS`).
    n_jobs : int
        Worker processes for feature extraction.
    seed : int
    cache_dir : path-like, optional
        Feature cache (default :func:`~shmp.experiments.cache.default_cache_dir`).

    Returns
    -------
    dict
        The content of ``metrics.json``.
    """
    cfg = config if isinstance(config, ExperimentConfig) else load_config(config)
    if preset not in SIZE_PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; use one of {sorted(SIZE_PRESETS)}")
    sp = SIZE_PRESETS[preset]
    ds = UMDDataset(data)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = ArrayStore(cache_dir or default_cache_dir())
    base_params = {"hmp_preset": sp.hmp_preset, "n_segments": sp.n_segments, "dict_frames": sp.dict_frames,
                   "n_jobs": 1}
    bank = FeatureBank(ds, base_params, store, n_jobs=n_jobs, progress=progress)
    t0 = time.perf_counter()
    results: dict = {}
    examples: dict = {}
    for setting, splits in cfg.settings.items():
        for split in splits:
            if progress:
                print(f"[{cfg.name}] {setting}: {split}", flush=True)
            evals, ex, info = run_split(ds, split, cfg, sp, bank, seed, cfg.dictionaries_for(setting))
            for name, ev in evals.items():
                results.setdefault(setting, {}).setdefault(name, []).append((info, ev))
            for name, e in ex.items():
                examples.setdefault((setting, name), []).extend(e)
    metrics = _summarise(cfg, results, ds, preset, seed, time.perf_counter() - t0, bank.bad)
    _write_outputs(cfg, metrics, results, examples, ds, out)
    return metrics


def _summarise(cfg, results, ds, preset, seed, seconds, bad) -> dict:
    out = {"experiment": cfg.name, "description": cfg.description, "data": str(ds.given_root),
           "manifest": ds.manifest, "preset": preset, "seed": seed, "protocol": cfg.protocol,
           "dictionaries": cfg.dictionaries, "seconds": round(seconds, 1),
           "bad_frames": [{"frame": k, "reason": v} for k, v in sorted(bad.items())], "settings": {}}
    for setting, models in results.items():
        s = out["settings"][setting] = {}
        for name, runs in models.items():
            accs = [ev.summary()["class_accuracy"] for _, ev in runs]
            pooled = Evaluation(cfg.protocol)
            for _, ev in runs:
                pooled.merge(ev)
            per_aff = {a: [ev.per_affordance()[a]["accuracy"] for _, ev in runs] for a in AFFORDANCES}
            s[name] = {
                "class_accuracy_mean": float(np.nanmean(accs)),
                "class_accuracy_std": float(np.nanstd(accs)) if len(accs) > 1 else None,
                "per_split": [{**info, **ev.to_dict()} for info, ev in runs],
                "pooled": pooled.to_dict(),
                "affordance_accuracy_mean": {a: _nanmean(v) for a, v in per_aff.items()},
            }
    return out


def _nanmean(v):
    v = np.asarray([np.nan if x is None else x for x in v], float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else None


def _write_outputs(cfg, metrics, results, examples, ds, out: Path) -> None:
    from shmp.experiments import report

    atomic_write_bytes(out / "metrics.json", json.dumps(metrics, indent=2, default=_json_default).encode())
    rows = []
    for setting, models in metrics["settings"].items():
        for name, m in models.items():
            for ps in m["per_split"]:
                row = {"setting": setting, "model": name, "split": ps["split"], "n_test": ps["n_test"],
                       "class_accuracy": ps["mean"]["class_accuracy"]}
                for a in AFFORDANCES:
                    aff = ps["affordances"][a]
                    row[f"acc_{a}"] = aff["accuracy"]
                    row[f"fw_{a}"] = aff["fw"]
                    row[f"rw_{a}"] = aff["rw"]
                    row[f"tau_{a}"] = aff["tau"]
                rows.append(row)
    report.write_csv(out / "results.csv", rows)

    lines = [f"# {cfg.name}", ""]
    if cfg.description:
        lines += [cfg.description, ""]
    man = metrics["manifest"] or {}
    lines += [f"Data: `{metrics['data']}`" + (f" (synthetic, preset {man.get('preset')}, seed {man.get('seed')})"
                                               if man.get("generator") or man.get("preset") else ""),
              f"Size preset: `{metrics['preset']}`; protocol: `{metrics['protocol']}`; dictionaries: "
              f"`{metrics['dictionaries']}`; wall time {metrics['seconds']:.0f} s.", ""]
    acc = {setting: {name: [ps["mean"]["class_accuracy"] for ps in m["per_split"]] for name, m in models.items()}
           for setting, models in metrics["settings"].items()}
    if "accuracy" in cfg.tables or "features" in cfg.tables:
        lines += ["## Average class accuracy (%)", "",
                  "Mean over affordances of per-class pixel accuracy (background excluded), "
                  "mean ± std over splits where there are several (as Table 2.2).", "",
                  report.accuracy_table(acc), ""]
        fig_acc = {s: {n: float(np.nanmean(v)) for n, v in d.items()} for s, d in acc.items()}
        err = {s: {n: (float(np.nanstd(v)) if len(v) > 1 else 0.0) for n, v in d.items()} for s, d in acc.items()}
        report.save_figure(report.plot_feature_accuracy(fig_acc, errors=err, title="Average class accuracy"),
                           out / "accuracy.png")
        lines += ["![accuracy](accuracy.png)", ""]
        first = next(iter(metrics["settings"]))
        per_aff = {n: m["affordance_accuracy_mean"] for n, m in metrics["settings"][first].items()}
        report.save_figure(report.plot_affordance_accuracy(
            {n: {a: (np.nan if v is None else v) for a, v in d.items()} for n, d in per_aff.items()},
            title=f"Accuracy per affordance ({first})"), out / "affordance_accuracy.png")
        lines += [f"## Accuracy per affordance ({first})", "", "![per affordance](affordance_accuracy.png)", ""]
        hdr = ["Model"] + list(AFFORDANCES)
        tab = [[n] + [("-" if d[a] is None else f"{100 * d[a]:.1f}") for a in AFFORDANCES] for n, d in per_aff.items()]
        lines += [report.markdown_table(tab, hdr), ""]
    if "metrics" in cfg.tables:
        for setting, models in metrics["settings"].items():
            pooled = {name: m["pooled"] for name, m in models.items()}
            lines += [f"## F^w, R^w and Kendall tau per affordance ({setting})", "",
                      "Weighted F-measure (eq. 3.3), rank-weighted F-measure (eq. 3.4) and Kendall tau-b, "
                      "pooled over the test frames of all splits (as Table 3.3).", "",
                      report.metrics_table(pooled), ""]
            for name, m in pooled.items():
                png = f"metrics_{_slug(setting)}_{_slug(name)}.png"
                report.save_figure(report.plot_metric_bars(m, title=f"{name} ({setting})"), out / png)
                lines += [f"![{name} {setting}]({png})", ""]
    # confusion matrices and example overlays of the last model of each setting
    for setting, models in metrics["settings"].items():
        name = list(models)[-1]
        cm = np.asarray(models[name]["pooled"]["confusion"])
        png = f"confusion_{_slug(setting)}.png"
        report.save_figure(report.plot_confusion(cm, title=f"{name}, {setting}: confusion (row-normalised)"), out / png)
        lines += [f"## Confusion matrix: {name}, {setting}", "", f"![confusion]({png})", ""]
        ex = examples.get((setting, name), [])[: cfg.overlays]
        if ex:
            lines += [f"## Example predictions: {name}, {setting}", ""]
            for rec, lab in ex:
                frame = ds.load(rec)
                png = f"overlay_{_slug(setting)}_{rec.stem}.png"
                report.save_figure(report.plot_overlay(frame.rgb, lab, frame.labels, title=rec.stem), out / png)
                lines += [f"![{rec.stem}]({png})", ""]
    if metrics["bad_frames"]:
        lines += ["## Frames left out", ""] + [f"- `{b['frame']}`: {b['reason']}" for b in metrics["bad_frames"]] + [""]
    report.write_markdown(out / "report.md", "\n".join(lines))


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in s.lower()).strip("_")


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def train_model(ds: UMDDataset, split: str, spec: ModelSpec, preset: str, bank: FeatureBank, seed: int = 0,
                kinds=None):
    """A fitted :class:`~shmp.model.SHMP` for the training side of ``split``, from the bank's cache.

    ``kinds`` (default: the spec's) are the kinds the encoder codes; pass
    ``RAW_FEATURE_KINDS`` to reuse the dictionaries and features cached by
    the experiments.
    """
    from shmp.model import SHMP, resolve_features

    sp = SIZE_PRESETS[preset]
    train, _ = ds.split(split)
    train = train.subsample(per_tool=sp.train_per_tool)
    kinds = list(resolve_features(spec.features) if kinds is None else kinds)
    enc, key = bank.encoder(train, kinds, seed, label=f"for {split}")
    feats = bank.features(train.records, enc, key, desc=f"{split} train features")
    model = SHMP(**{**bank.base_params, "features": spec.features, "crf": spec.crf, "random_state": seed,
                    "progress": False})
    model.data_manifest_ = {"dataset": ds.given_root.name, "split": split, "tools": sorted(train.tools),
                            "n_frames": len(feats), "manifest": ds.manifest, "preset": preset}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit_features([ff for ff, _ in feats.values()], encoder=enc)
    return model
