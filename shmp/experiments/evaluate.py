"""Score a saved model on the test side of a split, from Python or ``shmp evaluate``.

:func:`evaluate_model` predicts every labelled frame on the test side of a
split (in worker processes) and pools the scores in an
:class:`~shmp.evaluation.Evaluation` (per affordance and mean: F^w, R^w,
Kendall tau and class accuracy); :func:`write_evaluation` writes what it
found: ``metrics.json``, ``per_frame.csv`` and ``report.md`` with a confusion
matrix, per-affordance bars and example overlays. The command is
:mod:`shmp.cli.evaluate`.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from shmp.data import UMDDataset
from shmp.data.io import atomic_write_bytes
from shmp.errors import DataError, FrameError
from shmp.evaluation import Evaluation

__all__ = ["evaluate_model", "write_evaluation"]

_MODELS: dict = {}


def _model(path):
    """The model of ``path``, loaded once per process."""
    from shmp.model import SHMP

    key = str(Path(path).resolve())
    if key not in _MODELS:
        _MODELS[key] = SHMP.load(path)
    return _MODELS[key]


def _task(model_path, root, records, protocol, keep: int):
    """Predict and score some frames (a joblib task).

    Returns the partial :class:`Evaluation`, up to ``keep`` predictions for
    figures, the bad frames, and the warnings raised (once each), which the
    caller re-issues: workers' warnings would otherwise repeat once per task.
    """
    model = _model(model_path)
    ds = UMDDataset(root, frames="all")
    ev = Evaluation(protocol)
    kept, bad = [], []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for rec in records:
            try:
                frame = ds.load_labelled(rec)
                pred = model.predict_frame(frame)
            except FrameError as e:
                bad.append((rec.stem, str(e)))
                continue
            ev.add(pred.labels, pred.proba, frame.labels, frame.ranks, tool=rec.tool, category=rec.category)
            if len(kept) < keep:
                kept.append((rec, pred.labels))
    raised = list(dict.fromkeys((w.category, str(w.message)) for w in caught))
    return ev, kept, bad, raised


def evaluate_model(model_path, data, split: str = "category_split", protocol: str = "authors", n_jobs: int = 1,
                   max_frames: int | None = None, progress: bool = True, overlays: int = 0):
    """Score a saved model on the test side of ``split``.

    Parameters
    ----------
    model_path : path-like
        A model file of :meth:`shmp.model.SHMP.save`.
    data : path-like
        Dataset root in the UMD layout.
    split : str
        ``category_split``, ``novel_split``, ``fold:K`` or ``all`` (every
        labelled frame); its test side is scored.
    protocol : {"authors", "full"}
        See :data:`shmp.evaluation.PROTOCOLS`.
    n_jobs : int
        Worker processes.
    max_frames : int, optional
        Score at most this many frames, evenly spread over the test side.
    progress : bool
        Show a progress bar.
    overlays : int
        How many predictions to keep for figures, one per category first.

    Returns
    -------
    evaluation : Evaluation
    examples : list of (FrameRecord, labels)
        Up to ``overlays`` predictions, one per category, for figures.
    bad : list of (stem, reason)
        Frames that could not be read, left out of the scores.

    Raises
    ------
    DataError
        No labelled frame on the test side; ModelFileError for a bad model file.
    """
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    ds = UMDDataset(data)
    _, test = ds.split(split)
    if max_frames is not None and len(test) > max_frames:
        idx = np.unique(np.linspace(0, len(test) - 1, max_frames).round().astype(int))
        test = test.with_records([test.records[i] for i in idx])
    if len(test) == 0:
        raise DataError(ds.given_root, f"no labelled test frames on the test side of {split}")
    _model(model_path)  # fail early on a bad model file
    n_jobs = max(1, min(int(n_jobs), len(test)))
    # one chunk per category first, so the examples cover several categories
    by_cat: dict = {}
    for r in test.records:
        by_cat.setdefault(r.category, []).append(r)
    firsts = [v[0] for v in by_cat.values()]
    rest = [r for v in by_cat.values() for r in v[1:]]
    chunks = [[r] for r in firsts] + [rest[i:i + 4] for i in range(0, len(rest), 4)]
    gen = Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(_task)(model_path, ds.given_root, c, protocol, 1 if i < len(firsts) else 0)
        for i, c in enumerate(chunks))
    total = Evaluation(protocol)
    examples, bad, raised = [], [], {}
    with tqdm(total=len(test), desc=f"evaluate {split}", unit="frame", disable=not progress) as bar:
        for c, (ev, kept, b, w) in zip(chunks, gen):
            total.merge(ev)
            examples.extend(kept)
            bad.extend(b)
            raised.update(dict.fromkeys(w))
            bar.update(len(c))
    for category, message in raised:
        warnings.warn(message, category, stacklevel=2)
    return total, examples[:overlays], bad


def write_evaluation(out, evaluation: Evaluation, examples=(), bad=(), *, model_path, data, split: str,
                     seconds: float | None = None) -> dict:
    """Write ``metrics.json``, ``per_frame.csv``, the figures and ``report.md`` into ``out``.

    Parameters
    ----------
    out : path-like
        Output folder; created.
    evaluation, examples, bad
        What :func:`evaluate_model` returned.
    model_path, data, split
        Recorded in ``metrics.json`` and the report.
    seconds : float, optional
        Time the evaluation took, recorded in ``metrics.json``.

    Returns
    -------
    dict
        The content of ``metrics.json``.
    """
    from shmp.experiments.plots import plot_confusion, plot_metric_bars, plot_overlay, save_figure
    from shmp.experiments.tables import metrics_table, write_csv, write_markdown

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    protocol = evaluation.protocol.name
    d = evaluation.to_dict()
    d.update({"model": str(model_path), "data": str(data), "split": split,
              "bad_frames": [{"frame": s, "reason": r} for s, r in bad],
              "seconds": None if seconds is None else round(seconds, 1)})
    atomic_write_bytes(out / "metrics.json", json.dumps(d, indent=2).encode())
    write_csv(out / "per_frame.csv", evaluation.rows())
    save_figure(plot_confusion(np.asarray(evaluation.confusion_)), out / "confusion.png")
    save_figure(plot_metric_bars(d, title=f"{split} ({protocol} protocol)", names=("fw", "rw", "tau", "accuracy")),
                out / "metrics.png")
    m = d["mean"]
    lines = [f"# Evaluation of `{Path(model_path).name}` on the test side of `{split}`", "",
             f"Data `{data}`, {d['n_frames']} frames, protocol `{protocol}`.", "",
             f"Average class accuracy {100 * (m['class_accuracy'] or 0):.1f}% "
             f"(with background {100 * (m['class_accuracy_with_background'] or 0):.1f}%); "
             f"mean F^w {m['fw'] or 0:.3f}, R^w {m['rw'] or 0:.3f}, tau {m['tau'] or 0:.3f}.", "",
             metrics_table(d, names=("fw", "rw", "tau", "accuracy")), "",
             "![metrics](metrics.png)", "", "![confusion](confusion.png)", ""]
    if examples:
        ds = UMDDataset(data)
        for rec, lab in examples:
            frame = ds.load(rec)
            png = f"overlay_{rec.stem}.png"
            save_figure(plot_overlay(frame.rgb, lab, frame.labels, title=rec.stem), out / png)
            lines += [f"![{rec.stem}]({png})", ""]
    if bad:
        lines += ["## Frames left out", ""] + [f"- `{s}`: {r}" for s, r in bad]
    write_markdown(out / "report.md", "\n".join(lines))
    return d
