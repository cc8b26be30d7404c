"""``shmp predict``: batch inference over RGB-D frames.

``shmp predict --model MODEL --input PATH... --out DIR`` labels RGB-D frames.
Accepted inputs are UMD dataset folders, plain folders of RGB-D pairs and
single RGB files (:mod:`shmp.data.discover` has the namings).
Intrinsics: ``--intrinsics fx,fy,cx,cy`` or a JSON file with those keys
(0-based principal point); default the Primesense constants (f = 570.3 px,
principal point at the image centre for sizes other than 640x480), or a
dataset's ``intrinsics.json`` when the input folder has one.

For each frame it writes ``<stem>_label.png``, ``<stem>_overlay.png``,
``<stem>_proba.npz``, ``<stem>.ply`` and ``<stem>_parts.json`` into the output
folder (:mod:`shmp.outputs`), each atomically. Frames whose five outputs
already exist are skipped unless ``--overwrite``. Frames run in parallel
(joblib, loky, ``--jobs``). A bad input never stops the run: it is reported,
and at the end the list of failures is printed and written to
``errors.json`` (always written; ``[]`` when all went well) and
``failures.txt`` (one ``input<TAB>reason`` line each, written only when
something failed).

Exit status: 0 when every input was labelled (or skipped as done), 1 when at
least one input failed, 2 (from :func:`shmp.cli.main`) when nothing could run
at all (unreadable model file, no inputs found).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from shmp.cli.options import add_jobs, add_quiet
from shmp.errors import ConfigError, DataError, ShmpError

__all__ = ["add_arguments", "run", "parse_intrinsics", "output_paths", "predict_one"]


def add_arguments(parser) -> None:
    """Options of ``shmp predict``."""
    parser.add_argument("--model", default=None, metavar="MODEL",
                        help="model file from shmp train (default: the model shipped with shmp, "
                             "trained on the synthetic demo data)")
    parser.add_argument("--input", required=True, nargs="+", metavar="PATH",
                        help="UMD dataset folders, folders of RGB-D pairs, or RGB files")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--intrinsics", default=None, metavar="JSON|fx,fy,cx,cy",
                        help="camera intrinsics (0-based principal point); default Primesense")
    add_jobs(parser, "parallel processes (default 1)")
    parser.add_argument("--overwrite", action="store_true", help="redo frames whose outputs exist")
    parser.add_argument("--proba-dtype", default="float16", choices=("float16", "float32"),
                        help="dtype of the stored probabilities (default float16)")
    add_quiet(parser)


def parse_intrinsics(text):
    """``--intrinsics``: ``fx,fy,cx,cy`` or a JSON file path; None passes through.

    Raises
    ------
    ConfigError
        For a malformed value; :class:`~shmp.errors.DataError` for a bad JSON file.
    """
    from shmp.data import Intrinsics

    if text is None:
        return None
    parts = [t.strip() for t in str(text).split(",")]
    if len(parts) == 4:
        try:
            return Intrinsics(*(float(t) for t in parts))
        except ValueError as e:
            raise ConfigError(f"--intrinsics {text!r}: {e}") from None
    p = Path(text)
    if not p.exists():
        raise ConfigError(f"--intrinsics must be fx,fy,cx,cy or an existing JSON file, got {text!r}")
    return Intrinsics.from_json(p)


def output_paths(out_dir, stem) -> dict:
    """The five output files of frame ``stem`` in ``out_dir``, by kind."""
    from shmp.outputs import OUTPUT_SUFFIXES

    out_dir = Path(out_dir)
    return {k: out_dir / f"{stem}{s}" for k, s in OUTPUT_SUFFIXES.items()}


def predict_one(model, item, out_dir, intrinsics=None, proba_dtype="float16") -> dict:
    """Label one frame and write its five outputs; return their paths.

    Parameters
    ----------
    model : SHMP
        A fitted model.
    item : shmp.data.discover.PredictItem
    out_dir : path-like
    intrinsics : Intrinsics, optional
        Default: the input folder's ``intrinsics.json``, else Primesense.
    proba_dtype : {"float16", "float32"}

    Raises
    ------
    FrameError, ShmpError
        When the input cannot be read or processed.
    """
    import numpy as np

    from shmp.data import read_frame
    from shmp.data.discover import folder_intrinsics
    from shmp.outputs import write_label_png, write_overlay_png, write_parts_json, write_ply, write_proba_npz

    if item.error is not None:
        raise DataError(item.rgb, item.error)
    intr = intrinsics if intrinsics is not None else folder_intrinsics(item)
    frame = read_frame(item.rgb, item.depth, intrinsics=intr, load_labels=False)
    pred = model.predict_frame(frame)
    parts = model.predict_parts(frame, prediction=pred)
    paths = output_paths(out_dir, item.stem)
    write_proba_npz(paths["proba"], pred.proba, dtype=np.dtype(proba_dtype))
    write_ply(paths["ply"], pred.points, frame.rgb, pred.labels)
    i = frame.intrinsics
    write_parts_json(paths["parts"], parts, {
        "input": str(item.rgb), "depth": str(item.depth), "stem": item.stem,
        "image_size": [int(frame.shape[1]), int(frame.shape[0])],
        "intrinsics": {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy},
        "crf_weight": float(model.crf_weight_) if model.crf else 0.0,
    })
    write_overlay_png(paths["overlay"], frame.rgb, pred.labels)
    # the label PNG last: its presence marks a finished frame (with the others)
    write_label_png(paths["label"], pred.labels)
    return {k: str(v) for k, v in paths.items()}


_MODEL_CACHE: dict = {}


def _get_model(model_path: str):
    """The model of ``model_path``, loaded once per process (and again when the file changes)."""
    key = (model_path, os.path.getmtime(model_path))
    m = _MODEL_CACHE.get(key)
    if m is None:
        from shmp.model import SHMP

        _MODEL_CACHE.clear()
        m = SHMP.load(model_path)
        m.progress = False
        _MODEL_CACHE[key] = m
    return m


def _task(model_path, item, out_dir, intrinsics, proba_dtype):
    """One frame, in this process or a worker: ``(item, error or None, seconds)``."""
    t0 = time.perf_counter()
    try:
        predict_one(_get_model(model_path), item, out_dir, intrinsics, proba_dtype)
        return item, None, time.perf_counter() - t0
    except ShmpError as e:
        return item, str(e), time.perf_counter() - t0
    except Exception as e:  # noqa: BLE001 - a bad input must never stop the batch
        return item, f"{item.rgb}: {type(e).__name__}: {e}", time.perf_counter() - t0


def _write_failures(out_dir: Path, failures) -> list[dict]:
    """``errors.json`` (always) and ``failures.txt`` (when something failed); the error records."""
    from shmp.data.io import atomic_write_bytes

    errors = [{"input": str(it.rgb), "stem": it.stem, "error": msg} for it, msg in failures]
    atomic_write_bytes(out_dir / "errors.json", (json.dumps(errors, indent=1) + "\n").encode("utf-8"))
    fail_txt = out_dir / "failures.txt"
    if failures:
        atomic_write_bytes(fail_txt, "".join(f"{e['input']}\t{e['error']}\n" for e in errors).encode("utf-8"))
    elif fail_txt.exists():
        fail_txt.unlink()
    return errors


def run(args) -> int:
    """Batch inference; see the module docstring for inputs, outputs and exit codes."""
    from tqdm.auto import tqdm

    from shmp.data.discover import discover_inputs
    from shmp.model import SHMP, default_model_path

    if args.model is None:
        args.model = str(default_model_path())
    if not Path(args.model).is_file():
        SHMP.load(args.model)  # raises ModelFileError naming the file (exit 2 via the CLI)
    model_path = str(Path(args.model).resolve())
    _get_model(model_path)  # refuse a bad model file up front; reused in-process with --jobs 1
    intrinsics = parse_intrinsics(args.intrinsics)
    jobs = int(args.jobs)
    if jobs == 0:
        raise ConfigError("--jobs must be non-zero")
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    items = discover_inputs(args.input, exclude=out_dir)
    if not items:
        raise DataError(None, f"no RGB images found in {' '.join(map(str, args.input))}")
    todo, skipped, failures = [], 0, []
    for it in items:
        if it.error is not None:
            failures.append((it, f"{it.rgb}: {it.error}"))
            continue
        if not args.overwrite and all(p.exists() for p in output_paths(out_dir, it.stem).values()):
            skipped += 1
            continue
        todo.append(it)
    done = 0
    t0 = time.perf_counter()
    if todo:
        if jobs == 1 or len(todo) == 1:
            results = (_task(model_path, it, out_dir, intrinsics, args.proba_dtype) for it in todo)
        else:
            from joblib import Parallel, delayed

            results = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(
                delayed(_task)(model_path, it, out_dir, intrinsics, args.proba_dtype) for it in todo)
        for item, err, _ in tqdm(results, total=len(todo), desc="shmp predict", unit="frame", disable=args.quiet):
            if err is None:
                done += 1
            else:
                failures.append((item, err))
                tqdm.write(f"shmp predict: skipped {item.rgb}: {err}", file=sys.stderr)
    failures.sort(key=lambda f: str(f[0].rgb))
    errors = _write_failures(out_dir, failures)
    dt = time.perf_counter() - t0
    print(f"shmp predict: {done} labelled, {skipped} already done, {len(failures)} failed "
          f"({dt:.1f} s) -> {out_dir}", file=sys.stderr)
    if failures:
        print("shmp predict: failed inputs:", file=sys.stderr)
        for e in errors:
            print(f"  {e['input']}: {e['error']}", file=sys.stderr)
        return 1
    return 0
