"""``shmp predict``: batch inference over RGB-D frames (:func:`shmp.outputs.predict_batch`), safe to leave running.

``shmp predict --model MODEL --input PATH... --out DIR``. Inputs, outputs,
records, reruns and the safety of the output folder are described in
:mod:`shmp.outputs.predict`. Intrinsics: ``--intrinsics fx,fy,cx,cy`` or a
JSON file with those keys (0-based principal point); default the Primesense
constants, or a dataset's ``intrinsics.json`` when the input folder has one.

Exit status: 0 when every input was labelled or up to date; 1 when some
failed and others were done (or a report could not be written); 2 when
nothing usable came out: a bad option, model file or ``--out``, no inputs
found, the lock held, or every input failed; 130 / 143 when interrupted by
SIGINT / SIGTERM (after writing the reports).
"""

from __future__ import annotations

import sys
from pathlib import Path

from shmp.core.cluster import use_scheduler
from shmp.core.errors import ConfigError
from shmp.core.options import (
    add_jobs,
    add_max_pixels,
    add_quiet,
    add_roi,
    add_scheduler,
    add_wait,
    apply_max_pixels,
    parallel_slots,
)
from shmp.io.frame import Intrinsics
from shmp.outputs.predict import Batch, predict_batch

__all__ = ["add_arguments", "run", "parse_intrinsics"]


def add_arguments(parser) -> None:
    """Options of ``shmp predict``."""
    parser.add_argument("--model", default=None, metavar="MODEL",
                        help="model file from shmp train (default: the model shipped with shmp, "
                             "trained on the synthetic demo data)")
    parser.add_argument("--input", required=True, nargs="+", metavar="PATH",
                        help="UMD dataset folders, folders of RGB-D pairs, or RGB files")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (locked while this runs)")
    parser.add_argument("--intrinsics", default=None, metavar="JSON|fx,fy,cx,cy",
                        help="camera intrinsics (0-based principal point); default Primesense")
    add_jobs(parser, "parallel processes (default 1)")
    add_scheduler(parser)
    parser.add_argument("--overwrite", action="store_true",
                        help="redo every frame (default: skip frames whose record and outputs are current)")
    parser.add_argument("--proba-dtype", default="float16", choices=("float16", "float32"),
                        help="dtype of the stored probabilities (default float16)")
    add_roi(parser, model_default=True)
    add_max_pixels(parser)
    add_wait(parser)
    add_quiet(parser)


def parse_intrinsics(text):
    """``--intrinsics``: ``fx,fy,cx,cy`` or a JSON file path; None passes through.

    Raises
    ------
    ConfigError
        For a malformed or implausible value (:meth:`~shmp.io.Intrinsics.check`),
        an empty one, or a path that is not a file;
        :class:`~shmp.core.errors.DataError` for a bad JSON file.
    """

    if text is None:
        return None
    if not str(text).strip():
        raise ConfigError("--intrinsics is empty; give fx,fy,cx,cy or a JSON file")
    parts = [t.strip() for t in str(text).split(",")]
    if len(parts) == 4:
        try:
            return Intrinsics(*(float(t) for t in parts)).check()
        except ValueError as e:  # ConfigError is a ValueError too
            raise ConfigError(f"--intrinsics {text!r}: {e}") from None
    p = Path(text)
    if p.is_dir():
        raise ConfigError(f"--intrinsics {text!r} is a folder; give fx,fy,cx,cy or a JSON file")
    if not p.exists():
        raise ConfigError(f"--intrinsics must be fx,fy,cx,cy or an existing JSON file, got {text!r}")
    return Intrinsics.from_json(p)


def run(args) -> int:
    """Batch inference; exit status 0 (all done), 1 (some failed) or 2 (nothing usable)."""
    apply_max_pixels(args)
    intrinsics = parse_intrinsics(args.intrinsics)
    with use_scheduler(getattr(args, "scheduler", None)):  # --scheduler: one task per frame on the cluster
        batch = predict_batch(args.input, args.out, args.model, intrinsics=intrinsics, proba_dtype=args.proba_dtype,
                              roi=args.roi, jobs=parallel_slots(args, None, "shmp predict"), overwrite=args.overwrite, wait=args.wait,
                              progress=not args.quiet, on_finish=_print_report)
    n_ok = batch.count("labelled") + batch.count("up to date")
    if batch.count("failed") == 0 and not batch.report_problems:
        return 0
    return 1 if n_ok else 2


def _print_report(batch: Batch) -> None:
    """The run's counts, failures and unwritten reports, on stderr."""
    problems, seconds = batch.report_problems, batch.seconds
    c = {s: batch.count(s) for s in ("labelled", "up to date", "failed", "not run")}
    not_run = f", {c['not run']} not run" if c["not run"] else ""
    print(f"shmp predict: {c['labelled']} labelled, {c['up to date']} already done, {c['failed']} failed"
          f"{not_run} ({seconds:.1f} s) -> {batch.out_dir}", file=sys.stderr)
    failures = batch.failures()
    if failures:
        print("shmp predict: failed inputs:", file=sys.stderr)
        for f in failures:
            print(f"  {f['error'] if f['error'].startswith(f['input']) else f['input'] + ': ' + f['error']}",
                  file=sys.stderr)
    for p in problems:
        print(f"shmp predict: could not write the report {p}", file=sys.stderr)
