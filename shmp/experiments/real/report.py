"""The real-data benchmark's report: ``metrics.json``, ``report.md`` with its tables and figures.

:func:`write_report` writes the metrics, the headline (the ``nested``
training set when it ran, the ``optimistic`` one labelled beside it), the
tables of the means and of each affordance beside the thesis's Table 3.3, the reliability diagram,
the pixel confusion of the last training set and a picture of real
predictions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from shmp.core.labels import AFFORDANCES
from shmp.experiments import thesis
from shmp.experiments.plots import new_figure, plot_confusion, save_figure
from shmp.experiments.real.settings import (
    CNN_HEADLINE_MODES,
    CNN_NAME,
    CNN_ROI_NAME,
    HEADLINE_MODE,
    MATERIAL_NAME,
    MATERIAL_ROI_NAME,
    SRF_NAME,
)
from shmp.experiments.report import json_default
from shmp.experiments.tables import markdown_table, write_markdown
from shmp.io.umd import atomic_write_bytes
from shmp.outputs import overlay_labels

__all__ = ["THESIS_CNN_TABLE_33", "THESIS_SRF_TABLE_33", "THESIS_TABLE_33", "affordance_text", "write_report"]

#: S-HMP's F^w, R^w and tau per affordance, Table 3.3 of the thesis.
THESIS_TABLE_33 = {
    "grasp": (0.367, 0.149, 0.711), "cut": (0.373, 0.043, 0.831), "scoop": (0.415, 0.046, 0.627),
    "contain": (0.810, 0.168, 0.814), "pound": (0.643, 0.035, 0.787), "support": (0.524, 0.030, 0.717),
    "wrap-grasp": (0.767, 0.102, 0.867), "mean": (0.557, 0.082, 0.751),
}

#: The SRF's F^w, R^w and tau per affordance, Table 3.3 of the thesis (keys as :data:`THESIS_TABLE_33`).
THESIS_SRF_TABLE_33 = {("mean" if a == "Mean" else a): v for a, v in thesis.TABLE_3_3[thesis.SRF_COLUMN].items()}

#: The CNN's F^w, R^w and tau per affordance, Table 3.3 of the thesis (keys as :data:`THESIS_TABLE_33`).
THESIS_CNN_TABLE_33 = {("mean" if a == "Mean" else a): v for a, v in thesis.TABLE_3_3[thesis.CNN_COLUMN].items()}

#: The names of S-HMP's rows.
SHMP_NAMES = ("All", "All + CRF")

#: How the tables name a training set where its name alone would mislead.
MODE_LABELS = {"optimistic": "optimistic (part ranges fitted on the scored frames too)",
               "nested": "nested (all fitting inside the fold)"}


def _fig(d) -> str:
    return (f"F^w {d['mean']['fw']:.3f} (one-hot {d['one_hot']['mean']['fw']:.3f}) on whole frames; "
            f"authors' protocol {d['authors_protocol']['mean']['fw']:.3f} "
            f"(one-hot {d['one_hot']['authors_protocol']['mean']['fw']:.3f})")


def _cnn_rows(results: dict) -> tuple | None:
    """The names of the network's rows among ``results`` (whole frame, region of interest), or None."""
    return next(((a, b) for a, b in ((CNN_NAME, CNN_ROI_NAME), (MATERIAL_NAME, MATERIAL_ROI_NAME))
                 if any(a in m for m in results.values())), None)


def _headline_lines(results: dict) -> list[str]:
    """The headline: the nested figure of S-HMP's All + CRF, and the optimistic one labelled as such; or the
    CNN's fine-tuned and recalibrated network."""

    whole, in_roi = _cnn_rows(results) or (CNN_NAME, CNN_ROI_NAME)
    mode = next((m for m in CNN_HEADLINE_MODES if whole in results.get(m, {})), None)
    if mode is not None:
        ranges = ("part ranges computed by rule from the fold's training frames" if mode == "nested"
                  else "the catalogue's part ranges")
        calib = ("temperature fitted on those real frames, alone, with one logit offset or with one per affordance "
                 "as two halves of their tools chose" if mode == "nested" else "temperature fitted on those real frames")
        lines = ["## Headline: nested", "", f"**{whole}, {mode}: {_fig(results[mode][whole])}.** The base network "
                 "trained on synthetic frames of tools that no real frame shows, with the catalogue's part ranges; "
                 f"each fold's network fine-tuned on its training frames and on synthetic ones ({ranges}), and its "
                 f"{calib}; no scored frame took part.", ""]
        roi = results[mode].get(in_roi)
        if roi is not None:
            lines += [f"The same networks labelling only the region of interest (`--roi auto`, the default of "
                      f"`shmp predict`): {_fig(roi)}.", ""]
        opt = results.get("optimistic", {}).get(whole)
        if opt is not None:
            lines += [f"Optimistic, not the headline: {_fig(opt)}, with part ranges computed from every real "
                      "frame, the scored ones included.", ""]
        return lines
    nested = results.get(HEADLINE_MODE, {}).get("All + CRF")
    if nested is None:
        return []
    lines = ["## Headline: nested", "", f"**All + CRF, nested: {_fig(nested)}.** Every fold's synthetic part "
             "ranges were computed by code from its training frames only, its SVM and CRF weight fitted on that "
             "synthetic data, its temperature on its real training frames; no scored frame took part.", ""]
    opt = results.get("optimistic", {}).get("All + CRF")
    if opt is not None:
        lines += [f"Optimistic, not the headline: {_fig(opt)}, with part ranges computed from every real frame, "
                  "the scored ones included (as the former figure was).", ""]
    return lines


def _thesis_rows(results: dict) -> list:
    """``(name, table)`` of the thesis's Table 3.3 for each method among ``results``' models."""
    names = {n for m in results.values() for n in m}
    return [(label, tab) for label, tab, present in (
        ("S-HMP", THESIS_TABLE_33, bool(names & set(SHMP_NAMES))), ("SRF", THESIS_SRF_TABLE_33, SRF_NAME in names),
        ("CNN", THESIS_CNN_TABLE_33, _cnn_rows(results) is not None)) if present]

#: Most real frames in the picture of predictions, and its columns.
MAX_PICTURED, PICTURE_COLUMNS = 16, 4


def _fw_rw(d: dict) -> str:
    if not d or d.get("fw") is None:
        return "-"
    return f"{d['fw']:.3f} / {'-' if d.get('rw') is None else format(d['rw'], '.3f')}"


def _fw(d) -> str:
    """A mean F^w, or empty."""
    return "" if not d or d.get("fw") is None else f"{d['fw']:.3f}"


def _cell(d: dict) -> str:
    if not d or d.get("fw") is None:
        return "-"
    acc = d.get("accuracy")
    return f"{d['fw']:.3f} / {d['rw']:.3f} / {'-' if acc is None else f'{100 * acc:.0f}'}"


def affordance_text(results: dict) -> str:
    """F^w / R^w per affordance of every training set and model, with the thesis's Table 3.3 rows."""

    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            pa = d["affordances"]
            rows.append([mode, name] + [_fw_rw(pa.get(a, {})) for a in AFFORDANCES] + [_fw_rw(d["mean"])])
    for name, t in _thesis_rows(results):
        rows.append(["thesis", name] + [f"{t[a][0]:.3f} / {t[a][1]:.3f}" for a in AFFORDANCES]
                    + [f"{t['mean'][0]:.3f} / {t['mean'][1]:.3f}"])
    return ("F^w / R^w per affordance (thesis: Table 3.3)\n"
            + markdown_table(rows, ["training", "model", *AFFORDANCES, "mean"], align=["l", "l"] + ["r"] * 8))


def _intro_lines(meta: dict, has_shmp: bool, has_srf: bool) -> list[str]:
    """The title, what was scored how, and the SRF's size and seconds."""

    lines = ["# Real frames of unseen tools", "",
             (f"{meta['n_real_frames']} real frames (`{meta['real']}`), each scored by models that never saw its "
              f"tool ({len(meta['folds'])} groups of tools)"
              + ("; dictionaries learned on the synthetic data only" if has_shmp else "")
              + (f" (`{meta['synthetic']}`, {meta['n_synthetic_frames']} frames, " if meta.get("synthetic") else " (")
              + f"preset `{meta['preset']}`). Whole frames (`full` protocol). {meta['seconds']:.0f} s."), ""]
    if "cnn" in meta:
        c = meta["cnn"]
        made = f"given, `{c['base']['file']}`" if c["base"]["file"] else f"{c['seconds']['base']:.0f} s"
        what = ("The two-stream CNN with material cues (thesis section 4.3, Fig. 4.1b; the material stream on RGB, "
                "its material loss on the synthetic frames only, the real ones having no material labels)"
                if c.get("model") == "CNN-material" else "CNN (thesis section 3.5, Table 3.1)")
        lines += [(f"{what}: a base network trained {c['base']['n_steps']} steps on "
                   f"synthetic frames of {c['base']['synthetic_tools']} tools that no real frame shows "
                   f"({made}), the same for every fold; `both` fine-tunes it "
                   f"{c['fine_tune']['n_steps']} steps per fold on the fold's real training frames and synthetic "
                   f"ones ({c['seconds']['fine_tune']:.0f} s in all); the `recal` modes refit the sigmoids' "
                   f"temperature on the fold's real training frames."
                   + (f" Every fine-tuning also has {', '.join(f'`{k}={v}`' for k, v in c['fine_tune_extra'].items())}."
                      if c.get("fine_tune_extra") else "")), ""]
    if has_srf:
        t = meta["srf"]
        lines += [(f"SRF (thesis section 3.4; {t['params']['n_trees']} trees, depth <= {t['params']['max_depth']}, "
                   f"features of section 3.3): {t['fit_seconds']:.0f} s training in all, "
                   f"{t['predict_seconds_per_frame']:.2f} s per scored frame (mean "
                   f"{t['mean_pixels_per_frame']} pixels), scored by the same evaluation as S-HMP."), ""]
    return lines


def _mean_lines(results: dict, thesis_rows: list) -> list[str]:
    """The table of the means over the seven affordances, whole frames and the authors' protocol."""

    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            s = d["mean"]
            au = d.get("authors_protocol", {}).get("mean", {})
            hot = d.get("one_hot", {})
            rows.append([MODE_LABELS.get(mode, mode), name, f"{s['fw']:.3f}", _fw(hot.get("mean")), f"{s['rw']:.3f}", f"{s['tau']:.3f}",
                         f"{100 * s['class_accuracy']:.1f}", f"{d['calibration']['nll_per_pixel']:.3f}",
                         _fw(au), _fw(hot.get("authors_protocol", {}).get("mean"))])
    for name, tab in thesis_rows:
        t = tab["mean"]
        rows.append(["thesis (8,000 real frames)", name, "", "", f"{t[1]:.3f}", f"{t[2]:.3f}", "", "",
                     f"{t[0]:.3f}", ""])
    return ["## Mean over the seven affordances", "",
            markdown_table(rows, ["training", "model", "F^w", "F^w one-hot", "R^w", "tau", "accuracy %",
                                  "NLL / pixel", "F^w, authors' protocol", "one-hot, authors' protocol"]), "",
            ("F^w scores the probability maps; \"one-hot\" the one-hot maps of the predicted labels, as "
             "AffordanceNet, AffContext and AffNet-DR are scored. The last two columns score the same maps as "
             "the authors' evaluation code does (cropped to the box of the labelled pixels, half size; "
             "`shmp.evaluation.AUTHORS`), the protocol of the thesis's Table 3.3; the others score whole frames."),
            ""]


def _affordance_lines(results: dict, thesis_rows: list) -> list[str]:
    """The table of F^w / R^w / accuracy per affordance, with the thesis's F^w / R^w."""

    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            pa = d["affordances"]
            rows.append([mode, name] + [_cell(pa.get(a, {})) for a in AFFORDANCES])
    for name, tab in thesis_rows:
        rows.append(["thesis", name] + [f"{tab[a][0]:.3f} / {tab[a][1]:.3f}" for a in AFFORDANCES])
    return ["## Per affordance (F^w / R^w / accuracy %; thesis F^w / R^w)", "",
            markdown_table(rows, ["training", "model"] + list(AFFORDANCES)), ""]


def _interval_lines(results: dict) -> list[str]:
    """The table of the bootstrap intervals over tools of F^w per affordance and of the mean, whole frames."""

    def cell(iv):
        return "-" if not iv else f"{iv[0]:.2f} to {iv[1]:.2f}"

    rows = [[mode, name] + [cell(d["bootstrap"].get(a)) for a in AFFORDANCES] + [cell(d["bootstrap"]["mean"])]
            for mode, models in results.items() for name, d in models.items() if "bootstrap" in d]
    if not rows:
        return []
    level = next(d["bootstrap"]["level"] for m in results.values() for d in m.values() if "bootstrap" in d)
    return [f"## {100 * level:.0f} % bootstrap intervals over tools (F^w, probability maps, whole frames)", "",
            markdown_table(rows, ["training", "model", *AFFORDANCES, "mean"]), "",
            ("Percentile intervals of 2,000 resamples of the scored frames (one per tool) with replacement "
             "(`shmp.evaluation.bootstrap_intervals`); `metrics.json` has them for the authors' protocol too."), ""]


def _background_lines(results: dict) -> list[str]:
    """The table of what the background costs: pixels labelled an affordance where the truth is background."""

    rows = []
    for mode, models in results.items():
        for name, d in models.items():
            fp = [f["background_fp"] for f in d.get("frames", ()) if f.get("background_fp") is not None]
            if not fp:
                continue
            px = [f["height"] * f["width"] for f in d["frames"] if f.get("background_fp") is not None]
            regions = [f.get("region") for f in d["frames"]]
            roi = sum(r == "support-plane" for r in regions)
            rows.append([mode, name, f"{np.mean(fp):.0f}", f"{np.median(fp):.0f}",
                         f"{100 * np.sum(fp) / np.sum(px):.2f}", f"{roi} / {len(regions)}" if any(regions) else "-"])
    if not rows:
        return []
    return ["## What the background costs (whole frames)", "",
            markdown_table(rows, ["training", "model", "false-positive pixels per frame, mean", "median",
                                  "% of all pixels", "frames labelled in the support plane's region"]), "",
            ("Pixels labelled an affordance where the ground truth is background, per scored frame. "
             "\"ROI auto\" rows label only the region of interest (`shmp.geometry.region_of_interest`, the "
             "default `--roi auto` of `shmp predict`), the whole frame where none serves."), ""]


def _reliability_lines(out: Path, results: dict) -> list[str]:
    """Plot every model's reliability diagram to ``reliability.png``."""

    fig = new_figure((5.2, 4.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfectly calibrated")
    for mode, models in results.items():
        for name, d in models.items():
            c = d["calibration"]
            ok = np.asarray(c["count"]) > 0
            ax.plot(np.asarray(c["confidence"])[ok], np.asarray(c["accuracy"])[ok], marker="o", ms=3,
                    label=f"{mode}, {name}")
    ax.set_xlabel("confidence (max probability)")
    ax.set_ylabel("pixel accuracy")
    ax.set_title("Reliability of the probability maps")
    ax.legend(fontsize=7)
    save_figure(fig, out / "reliability.png")
    return ["![reliability](reliability.png)", ""]


def _confusion_lines(out: Path, results: dict) -> list[str]:
    """Plot where the pixels of each affordance go, for the last training set's All + CRF (or first model)."""

    mode = list(results)[-1]
    last = results[mode]
    best = "All + CRF" if "All + CRF" in last else next(iter(last))
    if last[best].get("confusion") is None:
        return []
    plot_confusion(np.asarray(last[best]["confusion"]), out / "confusion.png",
                   title=f"Real frames, {mode}, {best}: ground truth (rows) -> prediction")
    return [f"Pixel confusion, {mode} training, {best} (rows: ground truth, normalised):", "",
            "![confusion](confusion.png)", ""]


def _prediction_lines(out: Path, examples: dict, real_ds, shown: str) -> list[str]:
    """Picture the predictions beside the ground truth of up to 16 real frames, one per category first."""

    if not examples:
        return []
    by_cat = {}
    for stem in sorted(examples):
        by_cat.setdefault(examples[stem][0].category, []).append(stem)
    stems = [v[0] for v in by_cat.values()] + [x for v in by_cat.values() for x in v[1:]]
    stems = stems[:MAX_PICTURED]
    cols = PICTURE_COLUMNS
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
    return [f"Real frames of unseen tools, {shown} (last training set): prediction | ground truth", "",
            "![predictions](predictions.png)", ""]


def write_report(out: Path, results: dict, meta: dict, examples: dict, real_ds) -> None:
    """Write ``metrics.json``, the figures and ``report.md`` of a run into ``out``.

    Parameters
    ----------
    out : Path
        The output folder (created).
    results : dict
        ``{mode: {model: metrics}}`` as :func:`~shmp.experiments.real.run_real` returns.
    meta : dict
        The run's settings, frames, folds and seconds.
    examples : dict
        Stem -> (record, predicted labels) of the frames to picture.
    real_ds : UMDDataset
        The real frames (their images and ground truth for the picture).
    """

    out.mkdir(parents=True, exist_ok=True)
    payload = {"meta": meta, "results": results, "thesis_table_3_3": THESIS_TABLE_33,
               "thesis_table_3_3_srf": THESIS_SRF_TABLE_33, "thesis_table_3_3_cnn": THESIS_CNN_TABLE_33}
    atomic_write_bytes(out / "metrics.json", json.dumps(payload, indent=1, default=json_default).encode())
    has_srf = any(SRF_NAME in m for m in results.values())
    has_shmp = any(n in SHMP_NAMES for m in results.values() for n in m)
    thesis_rows = _thesis_rows(results)
    lines = (_intro_lines(meta, has_shmp, has_srf) + _headline_lines(results) + _mean_lines(results, thesis_rows)
             + _affordance_lines(results, thesis_rows) + _interval_lines(results) + _background_lines(results)
             + _reliability_lines(out, results)
             + _confusion_lines(out, results)
             + _prediction_lines(out, examples, real_ds, "All + CRF" if has_shmp else
                                 (_cnn_rows(results) or (SRF_NAME,))[0]))
    write_markdown(out / "report.md", "\n".join(lines))
