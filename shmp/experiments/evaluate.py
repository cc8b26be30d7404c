"""``shmp evaluate``: score a model on the test side of a split.

Writes ``metrics.json`` (per affordance and mean: F^w, R^w, Kendall tau and
class accuracy, see :class:`~shmp.experiments.protocol.Evaluation`),
``per_frame.csv`` and ``report.md`` with a confusion matrix, per-affordance
bars and example overlays.
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from shmp.data.dataset import UMDDataset
from shmp.data.io import atomic_write_bytes
from shmp.errors import DataError, FrameError
from shmp.experiments.protocol import Evaluation

__all__ = ["evaluate_model", "add_arguments", "run"]

_MODELS: dict = {}


def _model(path):
    from shmp.model import SHMP

    key = str(Path(path).resolve())
    if key not in _MODELS:
        _MODELS[key] = SHMP.load(path)
    return _MODELS[key]


def _task(model_path, root, records, protocol, keep: int):
    """Predict and score some frames (a joblib task)."""
    model = _model(model_path)
    ds = UMDDataset(root, frames="all")
    ev = Evaluation(protocol)
    kept, bad = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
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
    return ev, kept, bad


def evaluate_model(model_path, data, split: str = "category_split", protocol: str = "authors", n_jobs: int = 1,
                   max_frames: int | None = None, progress: bool = True, overlays: int = 0):
    """Score a saved model on the test side of ``split``.

    Returns
    -------
    evaluation : Evaluation
    examples : list of (FrameRecord, labels)
        Up to ``overlays`` predictions, one per category, for figures.
    bad : list of (stem, reason)
    """
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    ds = UMDDataset(data)
    _, test = ds.split(split)
    if max_frames is not None and len(test) > max_frames:
        idx = np.unique(np.linspace(0, len(test) - 1, max_frames).round().astype(int))
        test = test._derive([test.records[i] for i in idx])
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
    examples, bad = [], []
    with tqdm(total=len(test), desc=f"evaluate {split}", unit="frame", disable=not progress) as bar:
        for c, (ev, kept, b) in zip(chunks, gen):
            total.merge(ev)
            examples.extend(kept)
            bad.extend(b)
            bar.update(len(c))
    return total, examples[:overlays], bad


def add_arguments(p) -> None:
    p.add_argument("--model", required=True, help="model file from `shmp train`")
    p.add_argument("--data", required=True, help="dataset root in the UMD layout")
    p.add_argument("--split", default="category_split",
                   help="category_split, novel_split, fold:K or all (every labelled frame); its test side is scored")
    p.add_argument("--out", required=True, help="output folder for metrics.json and report.md")
    p.add_argument("--protocol", choices=("authors", "full"), default="authors",
                   help="authors: the published crop, half size and label bounding box; full: whole frame")
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--max-frames", type=int, default=None, help="score at most N frames, evenly spread")
    p.add_argument("--overlays", type=int, default=6, help="example overlays in the report")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    from shmp.experiments import report

    t0 = time.perf_counter()
    ev, examples, bad = evaluate_model(args.model, args.data, args.split, args.protocol, args.jobs,
                                       args.max_frames, progress=not args.no_progress, overlays=args.overlays)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    d = ev.to_dict()
    d.update({"model": str(args.model), "data": str(args.data), "split": args.split,
              "bad_frames": [{"frame": s, "reason": r} for s, r in bad], "seconds": round(time.perf_counter() - t0, 1)})
    atomic_write_bytes(out / "metrics.json", json.dumps(d, indent=2).encode())
    report.write_csv(out / "per_frame.csv", ev.rows())
    report.save_figure(report.plot_confusion(np.asarray(ev.confusion_)), out / "confusion.png")
    report.save_figure(report.plot_metric_bars(d, title=f"{args.split} ({args.protocol} protocol)",
                                               names=("fw", "rw", "tau", "accuracy")), out / "metrics.png")
    m = d["mean"]
    lines = [f"# Evaluation of `{Path(args.model).name}` on the test side of `{args.split}`", "",
             f"Data `{args.data}`, {d['n_frames']} frames, protocol `{args.protocol}`.", "",
             f"Average class accuracy {100 * (m['class_accuracy'] or 0):.1f}% "
             f"(with background {100 * (m['class_accuracy_with_background'] or 0):.1f}%); "
             f"mean F^w {m['fw'] or 0:.3f}, R^w {m['rw'] or 0:.3f}, tau {m['tau'] or 0:.3f}.", "",
             report.metrics_table(d, names=("fw", "rw", "tau", "accuracy")), "",
             "![metrics](metrics.png)", "", "![confusion](confusion.png)", ""]
    ds = UMDDataset(args.data)
    for rec, lab in examples:
        frame = ds.load(rec)
        png = f"overlay_{rec.stem}.png"
        report.save_figure(report.plot_overlay(frame.rgb, lab, frame.labels, title=rec.stem), out / png)
        lines += [f"![{rec.stem}]({png})", ""]
    if bad:
        lines += ["## Frames left out", ""] + [f"- `{s}`: {r}" for s, r in bad]
    report.write_markdown(out / "report.md", "\n".join(lines))
    print(f"{d['n_frames']} frames scored ({len(bad)} bad); class accuracy {100 * (m['class_accuracy'] or 0):.1f}%, "
          f"F^w {m['fw'] or 0:.3f}, R^w {m['rw'] or 0:.3f}, tau {m['tau'] or 0:.3f}")
    print(f"wrote {out / 'metrics.json'} and {out / 'report.md'}")
    if bad:
        for s, r in bad:
            print(f"  bad frame {s}: {r}", file=sys.stderr)
    return 0
