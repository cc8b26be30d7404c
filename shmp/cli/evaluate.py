"""``shmp evaluate``: score a model on the test side of a split.

``shmp evaluate --model MODEL --data DIR --split SPLIT --out DIR`` writes
``metrics.json`` (per affordance and mean: F^w, R^w, Kendall tau and class
accuracy), ``per_frame.csv`` and ``report.md`` with a confusion matrix,
per-affordance bars and example overlays
(:func:`shmp.experiments.evaluate.evaluate_model` and
:func:`~shmp.experiments.evaluate.write_evaluation`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from shmp.cli.options import add_jobs, add_quiet

__all__ = ["add_arguments", "run"]


def add_arguments(p) -> None:
    """Options of ``shmp evaluate``."""
    p.add_argument("--model", required=True, help="model file from `shmp train`")
    p.add_argument("--data", required=True, help="dataset root in the UMD layout")
    p.add_argument("--split", default="category_split",
                   help="category_split, novel_split, fold:K or all (every labelled frame); its test side is scored")
    p.add_argument("--out", required=True, help="output folder for metrics.json and report.md")
    p.add_argument("--protocol", choices=("authors", "full"), default="authors",
                   help="authors: the published crop, half size and label bounding box; full: whole frame")
    add_jobs(p)
    p.add_argument("--max-frames", type=int, default=None, help="score at most N frames, evenly spread")
    p.add_argument("--overlays", type=int, default=6, help="example overlays in the report")
    add_quiet(p)


def run(args) -> int:
    """Score, write the report, print the means."""
    from shmp.experiments.evaluate import evaluate_model, write_evaluation

    t0 = time.perf_counter()
    ev, examples, bad = evaluate_model(args.model, args.data, args.split, args.protocol, args.jobs,
                                       args.max_frames, progress=not args.quiet, overlays=args.overlays)
    d = write_evaluation(args.out, ev, examples, bad, model_path=args.model, data=args.data, split=args.split,
                         seconds=time.perf_counter() - t0)
    m = d["mean"]
    out = Path(args.out)
    print(f"{d['n_frames']} frames scored ({len(bad)} bad); class accuracy {100 * (m['class_accuracy'] or 0):.1f}%, "
          f"F^w {m['fw'] or 0:.3f}, R^w {m['rw'] or 0:.3f}, tau {m['tau'] or 0:.3f}")
    print(f"wrote {out / 'metrics.json'} and {out / 'report.md'}")
    for s, r in bad:
        print(f"  bad frame {s}: {r}", file=sys.stderr)
    return 0
