"""``shmp evaluate``: score a model on the test side of a split.

``shmp evaluate --model MODEL --data DIR --split SPLIT --out DIR`` writes
``metrics.json`` (per affordance and mean: F^w, R^w, Kendall tau and class
accuracy), ``per_frame.csv`` and ``report.md`` with a confusion matrix,
per-affordance bars and example overlays
(:func:`shmp.experiments.evaluate.evaluate_model` and
:func:`~shmp.experiments.evaluate.write_evaluation`).

``--out`` is checked (a folder, created, writable) and locked before any
work, as for ``shmp predict`` (``--wait`` queues behind another run). A
frame that cannot be read or predicted is left out of the scores and listed
(``bad_frames`` in ``metrics.json``, the report, stderr). Means that cannot
be computed are printed as ``n/a``, never as 0. The scores are printed
before the files are written, so a full disk loses nothing.

Exit status: 0 when every frame was scored; 1 when some frames were bad;
2 when nothing usable came out: a bad option, model, dataset or ``--out``,
every frame bad (``metrics.json`` and ``report.md`` still list them), or the
results could not be written.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from shmp.core.cluster import use_scheduler
from shmp.core.errors import ShmpError
from shmp.core.options import (
    add_jobs,
    add_max_pixels,
    add_quiet,
    add_roi,
    add_scheduler,
    add_wait,
    apply_max_pixels,
    parallel_slots,
    positive_int,
)
from shmp.experiments.evaluate import evaluate_model, write_evaluation
from shmp.outputs.batch import OutputLock, prepare_output_dir, remove_stale_parts

__all__ = ["add_arguments", "run"]


def add_arguments(p) -> None:
    """Options of ``shmp evaluate``."""
    p.add_argument("--model", required=True, help="model file from `shmp train`")
    p.add_argument("--data", required=True, help="dataset root in the UMD layout")
    p.add_argument("--split", default="category_split",
                   help="category_split, novel_split, fold:K or all (every labelled frame); its test side is scored")
    p.add_argument("--out", required=True, help="output folder for metrics.json and report.md (locked while this runs)")
    p.add_argument("--protocol", choices=("authors", "full"), default="authors",
                   help="authors: the published crop, half size and label bounding box; full: whole frame")
    add_jobs(p)
    add_scheduler(p)
    p.add_argument("--max-frames", type=positive_int, default=None, metavar="N",
                   help="score at most N frames (N >= 1), evenly spread")
    p.add_argument("--overlays", type=int, default=6, help="example overlays in the report")
    add_roi(p, model_default=True)
    add_max_pixels(p)
    add_wait(p)
    add_quiet(p)


def _fmt(x, pct: bool = False) -> str:
    if x is None:
        return "n/a"
    return f"{100 * x:.1f}%" if pct else f"{x:.3f}"


def run(args) -> int:
    """Score, print the means, write the report; the exit status of the module docstring."""

    with use_scheduler(getattr(args, "scheduler", None)):  # --scheduler: the frames scored on the cluster
        return _run(args)


def _run(args) -> int:
    apply_max_pixels(args)
    out = prepare_output_dir(args.out)
    t0 = time.perf_counter()
    with OutputLock(out, wait=args.wait, command="shmp evaluate"):
        remove_stale_parts(out)
        ev, examples, bad = evaluate_model(args.model, args.data, args.split, args.protocol,
                                           parallel_slots(args, None, "shmp evaluate"), args.max_frames,
                                           progress=not args.quiet, overlays=args.overlays, roi=args.roi)
        d = ev.to_dict()
        m = d["mean"]
        if d["n_frames"]:
            print(f"{d['n_frames']} frames scored ({len(bad)} bad); class accuracy {_fmt(m['class_accuracy'], True)}, "
                  f"F^w {_fmt(m['fw'])}, R^w {_fmt(m['rw'])}, tau {_fmt(m['tau'])}")
        else:
            print(f"no frame could be scored: all {len(bad)} frame(s) of the test side are bad")
        for s, r in bad:
            print(f"  bad frame {s}: {r}", file=sys.stderr)
        try:
            write_evaluation(out, ev, examples, bad, model_path=args.model, data=args.data, split=args.split,
                             seconds=time.perf_counter() - t0)
        except ShmpError as e:
            print(f"shmp evaluate: error: could not write the results: {e}", file=sys.stderr)
            return 2
    print(f"wrote {Path(out) / 'metrics.json'} and {Path(out) / 'report.md'}")
    if not d["n_frames"]:
        return 2
    return 1 if bad else 0
