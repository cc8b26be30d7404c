"""The report of an experiment: ``metrics.json``, ``results.csv``, ``report.md`` and its figures.

:func:`write_report` writes what :func:`~shmp.experiments.runner.run_experiment`
found: Table 2.2 (average class accuracy, mean ± std over splits) when the
config asks for the ``accuracy`` or ``features`` table, Table 3.3 (F^w, R^w,
tau per affordance) for ``metrics``, Table 3.5 (mean F^w per feature set)
for ``ablation``, and for every setting a confusion matrix and example
overlays of its last model. When the config names the thesis table it
reproduces (``reference``), the thesis's values are printed beside ours
(:mod:`shmp.experiments.thesis`): its S-HMP column, its SRF column when
the experiment has SRF models (``"method": "srf"``) and its CNN column when
it has CNN models (``"method": "cnn"``), which the ablation table lists
apart from the S-HMP models, one method at a time.

The figures come from :mod:`shmp.experiments.plots` and the tables from
:mod:`shmp.experiments.tables`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shmp.core.labels import AFFORDANCES
from shmp.experiments.plots import (
    plot_affordance_accuracy,
    plot_confusion,
    plot_feature_accuracy,
    plot_metric_bars,
    plot_overlay,
    save_figure,
)
from shmp.experiments.tables import (
    ablation_table,
    accuracy_table,
    fold_std,
    markdown_table,
    metrics_table,
    write_csv,
    write_markdown,
)
from shmp.experiments.thesis import (
    METHOD_COLUMNS,
    TABLE_3_5_KINDS,
    ablation_reference,
    accuracy_reference,
    metrics_reference,
)
from shmp.io.umd import atomic_write_bytes

__all__ = ["json_default", "write_report"]


def write_report(cfg, metrics: dict, examples: dict, ds, out: Path) -> None:
    """Write ``metrics.json``, ``results.csv``, ``report.md`` and the PNGs of an experiment.

    Parameters
    ----------
    cfg : ExperimentConfig
    metrics : dict
        What :func:`~shmp.experiments.runner.run_experiment` returns.
    examples : dict
        ``{(setting, model name): [(record, predicted labels), ...]}`` for the
        overlays (at most ``cfg.overlays`` of each are drawn).
    ds : UMDDataset
        The dataset, to read the examples' RGB images and ground truth.
    out : Path
        The output folder (exists).
    """
    atomic_write_bytes(out / "metrics.json", json.dumps(metrics, indent=2, default=json_default).encode())
    write_csv(out / "results.csv", _result_rows(metrics))

    lines = [f"# {cfg.name}", ""]
    if cfg.description:
        lines += [cfg.description, ""]
    man = metrics["manifest"] or {}
    lines += [f"Data: `{metrics['data']}`" + (f" (synthetic, preset {man.get('preset')}, seed {man.get('seed')})"
                                               if man.get("generator") or man.get("preset") else ""),
              (f"Size preset: `{metrics['preset']}`; protocol: `{metrics['protocol']}`; dictionaries: "
              f"`{metrics['dictionaries']}`; wall time {metrics['seconds']:.0f} s."), ""]
    if cfg.reference:
        where = ("the Extended RGB-D Part Affordance dataset (not published)" if cfg.reference == "table41"
                 else "the real UMD data")
        lines += [(f"Rows and columns marked *thesis* quote the thesis ({_THESIS_TABLE[cfg.reference]}) "
                   f"on {where}; ours are on the data above."), ""]
    if "accuracy" in cfg.tables or "features" in cfg.tables:
        lines += _accuracy_section(metrics, out, cfg.reference)
    if "metrics" in cfg.tables:
        lines += _metrics_section(metrics, out, cfg.reference)
    if "ablation" in cfg.tables:
        lines += _ablation_section(metrics, cfg.reference)
    lines += _examples_section(cfg, metrics, examples, ds, out)
    if metrics["bad_frames"]:
        lines += ["## Frames left out", ""] + [f"- `{b['frame']}`: {b['reason']}" for b in metrics["bad_frames"]] + [""]
    write_markdown(out / "report.md", "\n".join(lines))


def _result_rows(metrics: dict) -> list[dict]:
    """One CSV row per setting, model and split: accuracy, F^w, R^w and tau per affordance."""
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
    return rows


_THESIS_TABLE = {"table22": "Table 2.2", "table33": "Table 3.3", "table34": "Table 3.4", "table35": "Table 3.5",
                 "table41": "Table 4.1"}


def _accuracy_section(metrics: dict, out: Path, reference=None) -> list[str]:
    """Table 2.2 and its figures (Fig. 2.3 and 2.4 layouts)."""
    acc = {setting: {name: [ps["mean"]["class_accuracy"] for ps in m["per_split"]] for name, m in models.items()}
           for setting, models in metrics["settings"].items()}
    lines = ["## Average class accuracy (%)", "",
             ("Mean over affordances of per-class pixel accuracy (background excluded), mean ± std over splits "
              "where there are several (sample std, ddof=1, as MATLAB's std; as Table 2.2)."),
             "", accuracy_table(acc, reference=accuracy_reference(reference)), ""]
    fig_acc = {s: {n: float(np.nanmean(v)) for n, v in d.items()} for s, d in acc.items()}
    err = {s: {n: (fold_std(v) or 0.0) for n, v in d.items()} for s, d in acc.items()}  # ddof=1
    save_figure(plot_feature_accuracy(fig_acc, errors=err, title="Average class accuracy"), out / "accuracy.png")
    lines += ["![accuracy](accuracy.png)", ""]
    first = next(iter(metrics["settings"]))
    per_aff = {n: m["affordance_accuracy_mean"] for n, m in metrics["settings"][first].items()}
    save_figure(plot_affordance_accuracy(
        {n: {a: (np.nan if v is None else v) for a, v in d.items()} for n, d in per_aff.items()},
        title=f"Accuracy per affordance ({first})"), out / "affordance_accuracy.png")
    lines += [f"## Accuracy per affordance ({first})", "", "![per affordance](affordance_accuracy.png)", ""]
    hdr = ["Model"] + list(AFFORDANCES)
    tab = [[n] + [("-" if d[a] is None else f"{100 * d[a]:.1f}") for a in AFFORDANCES] for n, d in per_aff.items()]
    return lines + [markdown_table(tab, hdr), ""]


def _metrics_section(metrics: dict, out: Path, reference=None) -> list[str]:
    """Table 3.3 (or 3.4) and its bars, per setting."""
    lines = []
    for setting, models in metrics["settings"].items():
        pooled = {name: m["pooled"] for name, m in models.items()}
        table = dict(pooled)
        for method in _methods(models):
            ref = metrics_reference(reference, METHOD_COLUMNS[method])
            if ref is not None:
                table[f"thesis {_METHOD_NAMES[method]}, {_THESIS_TABLE[reference]}"] = ref
        lines += [f"## F^w, R^w and Kendall tau per affordance ({setting})", "",
                  ("Weighted F-measure (eq. 3.3), rank-weighted F-measure (eq. 3.4) and Kendall tau-b over the "
                   "affordances ranked at each pixel (`shmp.evaluation.metrics.kendall_tau`), pooled over the test frames of "
                   "all splits (as Table 3.3)."), "",
                  metrics_table(table), ""]
        for name, m in pooled.items():
            png = f"metrics_{_slug(setting)}_{_slug(name)}.png"
            save_figure(plot_metric_bars(m, title=f"{name} ({setting})"), out / png)
            lines += [f"![{name} {setting}]({png})", ""]
    return lines


def _ablation_section(metrics: dict, reference=None) -> list[str]:
    """Table 3.5: mean F^w of each model (feature set) and its change over the first, per setting and method."""
    lines = []
    for setting, models in metrics["settings"].items():
        lines += [f"## Feature ablation: mean F^w ({setting})", "",
                  ("Mean over affordances of F^w (eq. 3.3), pooled over the test frames of all splits; in brackets "
                   "the change over the first feature set of the same method (as Table 3.5)."), ""]
        for method in _methods(models):
            mine = {name: m for name, m in models.items() if m.get("method", "shmp") == method}
            fw = {name: m["pooled"]["mean"].get("fw") for name, m in mine.items()}
            ref = ablation_reference(reference, METHOD_COLUMNS[method])
            # the thesis's row of each model: its own name, else the row of its feature kinds
            by_kinds = {kinds: row for row, kinds in TABLE_3_5_KINDS.items()}
            ref = {name: ref[name] if name in ref else ref.get(by_kinds.get(tuple(m.get("kinds", ())))) for name, m in
                   mine.items()} if ref else {}
            ref = {k: v for k, v in ref.items() if v is not None}
            if len(_methods(models)) > 1:
                lines += [f"{_METHOD_NAMES[method]}:", ""]
            lines += [ablation_table(fw, ref, reference_label=f"thesis {_METHOD_NAMES[method]}"), ""]
    return lines


#: How the reports name each method.
_METHOD_NAMES = {"shmp": "S-HMP", "srf": "SRF", "cnn": "CNN", "cnn-material": "CNN + material"}


def _methods(models: dict) -> list[str]:
    """The methods of a setting's models, S-HMP first (a model without a ``method``: S-HMP)."""
    found = {m.get("method", "shmp") for m in models.values()}
    return [k for k in _METHOD_NAMES if k in found]


def _examples_section(cfg, metrics: dict, examples: dict, ds, out: Path) -> list[str]:
    """Confusion matrices and example overlays of the last model of each setting."""
    lines = []
    for setting, models in metrics["settings"].items():
        name = list(models)[-1]
        cm = np.asarray(models[name]["pooled"]["confusion"])
        png = f"confusion_{_slug(setting)}.png"
        save_figure(plot_confusion(cm, title=f"{name}, {setting}: confusion (row-normalised)"), out / png)
        lines += [f"## Confusion matrix: {name}, {setting}", "", f"![confusion]({png})", ""]
        ex = examples.get((setting, name), [])[: cfg.overlays]
        if ex:
            lines += [f"## Example predictions: {name}, {setting}", ""]
            for rec, lab in ex:
                frame = ds.load(rec)
                png = f"overlay_{_slug(setting)}_{rec.stem}.png"
                save_figure(plot_overlay(frame.rgb, lab, frame.labels, title=rec.stem), out / png)
                lines += [f"![{rec.stem}]({png})", ""]
    return lines


def _slug(s: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in s.lower()).strip("_")


def json_default(o):
    """``json.dumps`` ``default=`` for numpy values (NaN as null) and paths."""
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)  # json.dumps's protocol for a value it cannot write
