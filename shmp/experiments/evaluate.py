"""Score a saved model on the test side of a split, from Python or ``shmp evaluate``.

:func:`evaluate_model` predicts, with an S-HMP or an SRF model file
(:func:`shmp.model.load_estimator`), every labelled frame on the test side of a
split (in worker processes that end with the caller,
:class:`shmp.core.parallel.WorkerPool`) and pools the scores in an
:class:`~shmp.evaluation.Evaluation` (per affordance and mean: F^w, R^w,
Kendall tau and class accuracy); a frame that cannot be read or predicted
is left out and reported with its reason, never stopping the rest.
:func:`write_evaluation` writes what it found: ``metrics.json``,
``per_frame.csv`` and ``report.md`` with a confusion matrix, per-affordance
bars and example overlays (only ``metrics.json`` and ``report.md``, with the
bad frames, when no frame could be scored). The command is
:mod:`shmp.cli.evaluate`.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError, DataError, ShmpError
from shmp.core.parallel import WorkerPool
from shmp.evaluation import Evaluation
from shmp.experiments.plots import (
    plot_confusion,
    plot_metric_bars,
    plot_overlay,
    save_figure,
)
from shmp.experiments.tables import metrics_table, write_csv, write_markdown
from shmp.io import UMDDataset
from shmp.io.umd import atomic_write_bytes
from shmp.model.prediction import with_roi
from shmp.outputs import load_estimator

__all__ = ["evaluate_model", "write_evaluation"]

_MODELS: dict = {}


def _model(path):
    """The model of ``path`` (S-HMP or SRF, :func:`shmp.model.load_estimator`), loaded once per process."""

    key = str(Path(path).resolve())
    if key not in _MODELS:
        _MODELS[key] = load_estimator(path)
    return _MODELS[key]


def _task(model_path, root, records, protocol, keep: int, roi: str = "model"):
    """Predict and score some frames (one task of the pool, or in this process).

    Returns the partial :class:`Evaluation`, up to ``keep`` predictions for
    figures, the bad frames, and the warnings raised (once each), which the
    caller re-issues: workers' warnings would otherwise repeat once per task.
    """

    model = with_roi(_model(model_path), roi)
    ds = UMDDataset(root, frames="all")
    ev = Evaluation(protocol)
    kept, bad = [], []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for rec in records:
            try:
                frame = ds.load_labelled(rec)
                pred = model.predict_frame(frame)
                ev.add(pred.labels, pred.proba, frame.labels, frame.ranks, tool=rec.tool, category=rec.category,
                       region=pred.region)
            except ShmpError as e:
                bad.append((rec.stem, str(e)))
                continue
            except MemoryError:
                bad.append((rec.stem, f"{rec.path('rgb')}: out of memory (try a lower --max-pixels)"))
                continue
            except Exception as e:  # noqa: BLE001 - one bad frame never stops the evaluation
                bad.append((rec.stem, f"{rec.path('rgb')}: {type(e).__name__}: {e}"))
                continue
            if len(kept) < keep:
                kept.append((rec, pred.labels))
    raised = list(dict.fromkeys((w.category, str(w.message)) for w in caught))
    return ev, kept, bad, raised


def evaluate_model(model_path, data, split: str = "category_split", protocol: str = "authors", n_jobs: int = 1,
                   max_frames: int | None = None, progress: bool = True, overlays: int = 0, roi: str = "auto"):
    """Score a saved model on the test side of ``split``.

    Parameters
    ----------
    model_path : path-like
        A model file of :meth:`shmp.model.SHMP.save` or
        :meth:`shmp.srf.SRFDetector.save` (either method; both give the same
        :class:`~shmp.model.Prediction`, scored alike).
    data : path-like
        Dataset root in the UMD layout.
    split : str
        ``category_split``, ``novel_split``, ``fold:K`` or ``all`` (every
        labelled frame); its test side is scored.
    protocol : {"authors", "full"}
        See :data:`shmp.evaluation.PROTOCOLS`.
    n_jobs : int
        Worker processes (:class:`shmp.core.parallel.WorkerPool`).
    max_frames : int, optional
        Score at most this many frames (>= 1), evenly spread over the test side.
    progress : bool
        Show a progress bar.
    overlays : int
        How many predictions to keep for figures, one per category first.
    roi : {"auto", "model", "none", "support-plane"}
        The region of interest labelled (``shmp evaluate --roi``, :func:`shmp.model.with_roi`): by
        default the support plane's region where it serves, else the whole frame; the model's own
        setting, the whole frame, or the points off the support plane. Each frame's choice is the
        ``region`` column of ``per_frame.csv``.

    Returns
    -------
    evaluation : Evaluation
        Of the frames that could be scored (``n_frames_`` may be 0).
    examples : list of (FrameRecord, labels)
        Up to ``overlays`` predictions, one per category, for figures.
    bad : list of (stem, reason)
        Frames that could not be read or predicted, left out of the scores
        (a frame whose worker died has the reason of that death).

    Raises
    ------
    DataError
        No labelled frame on the test side; ModelFileError for a bad model
        file; ConfigError for a bad ``max_frames``.
    """

    if max_frames is not None and (isinstance(max_frames, bool) or int(max_frames) < 1):
        raise ConfigError(f"max_frames must be None or >= 1, got {max_frames!r}")
    ds = UMDDataset(data)
    _, test = ds.split(split)
    if max_frames is not None and len(test) > max_frames:
        idx = np.unique(np.linspace(0, len(test) - 1, int(max_frames)).round().astype(int))
        test = test.with_records([test.records[i] for i in idx])
    if len(test) == 0:
        raise DataError(ds.given_root, f"no labelled test frames on the test side of {split}")

    with_roi(_model(model_path), roi)  # fail early on a bad model file or an SRF given --roi
    n_jobs = max(1, min(int(n_jobs), len(test)))
    # one chunk per category first, so the examples cover several categories
    by_cat: dict = {}
    for r in test.records:
        by_cat.setdefault(r.category, []).append(r)
    firsts = [v[0] for v in by_cat.values()]
    rest = [r for v in by_cat.values() for r in v[1:]]
    chunks = [[r] for r in firsts] + [rest[i:i + 4] for i in range(0, len(rest), 4)]
    tasks = [(model_path, ds.given_root, c, protocol, 1 if i < len(firsts) else 0, roi) for i, c in enumerate(chunks)]
    results: list = [None] * len(chunks)
    with tqdm(total=len(test), desc=f"evaluate {split}", unit="frame", disable=not progress) as bar:
        if n_jobs == 1:
            for i, t in enumerate(tasks):
                results[i] = _task(*t)
                bar.update(len(chunks[i]))
        else:
            with WorkerPool(_task, n_jobs) as pool:
                for i, ok, value in pool.imap_unordered(tasks):
                    if not ok:  # the worker died or the task failed as a whole
                        value = (Evaluation(protocol), [], [(r.stem, f"{r.path('rgb')}: {value}") for r in chunks[i]],
                                 [])
                    results[i] = value
                    bar.update(len(chunks[i]))
    total = Evaluation(protocol)
    examples, bad, raised = [], [], {}
    for ev, kept, b, w in results:  # in chunk order: the same result for any n_jobs
        total.merge(ev)
        examples.extend(kept)
        bad.extend(b)
        raised.update(dict.fromkeys(w))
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

    Raises
    ------
    DataError
        When a file cannot be written (each is written atomically).
    """

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    protocol = evaluation.protocol.name
    d = evaluation.to_dict()
    d.update({"model": str(model_path), "data": str(data), "split": split,
              "bad_frames": [{"frame": s, "reason": r} for s, r in bad],
              "seconds": None if seconds is None else round(seconds, 1)})
    atomic_write_bytes(out / "metrics.json", json.dumps(d, indent=2, ensure_ascii=True).encode("ascii"))
    m = d["mean"]
    lines = [f"# Evaluation of `{Path(model_path).name}` on the test side of `{split}`", "",
             f"Data `{data}`, {d['n_frames']} frames, protocol `{protocol}`.", ""]
    if d["n_frames"]:
        write_csv(out / "per_frame.csv", evaluation.rows())
        save_figure(plot_confusion(np.asarray(evaluation.confusion_)), out / "confusion.png")
        save_figure(plot_metric_bars(d, title=f"{split} ({protocol} protocol)", names=("fw", "rw", "tau", "accuracy")),
                    out / "metrics.png")
        lines += [(f"Average class accuracy {_pct(m['class_accuracy'])} "
                  f"(with background {_pct(m['class_accuracy_with_background'])}); "
                  f"mean F^w {_num(m['fw'])}, R^w {_num(m['rw'])}, tau {_num(m['tau'])}."), "",
                  metrics_table(d, names=("fw", "rw", "tau", "accuracy")), "",
                  "![metrics](metrics.png)", "", "![confusion](confusion.png)", ""]
    else:
        lines += ["No frame could be scored: every frame of the test side is bad (listed below).", ""]
    if examples:
        ds = UMDDataset(data)
        for rec, lab in examples:
            try:
                frame = ds.load(rec)
            except ShmpError:
                continue
            png = f"overlay_{rec.stem}.png"
            save_figure(plot_overlay(frame.rgb, lab, frame.labels, title=rec.stem), out / png)
            lines += [f"![{rec.stem}]({png})", ""]
    if bad:
        lines += ["## Frames left out", ""] + [f"- `{s}`: {r}" for s, r in bad]
    write_markdown(out / "report.md", "\n".join(lines))
    return d


def _pct(x) -> str:
    """A fraction as a percentage, ``n/a`` when missing."""
    return "n/a" if x is None else f"{100 * x:.1f}%"


def _num(x) -> str:
    """A score with three decimals, ``n/a`` when missing."""
    return "n/a" if x is None else f"{x:.3f}"
