"""``shmp train`` and ``shmp predict``: training on a split, batch inference.

``shmp train --data DIR --split SPLIT --out MODEL`` trains an
:class:`~shmp.model.SHMP` on the training side of ``category_split``,
``novel_split``, ``fold:K`` (K = 1..10) or ``all`` and writes a model file.

``shmp predict --model MODEL --input PATH... --out DIR`` labels RGB-D frames.
Accepted inputs (each ``PATH`` is a file or a folder, searched recursively):

* UMD dataset folders: ``<stem>_rgb.jpg`` with ``<stem>_depth.png`` (uint16
  millimetres, 0 = missing) beside it;
* plain folders of RGB-D pairs, in any of three namings:
  ``<stem>_rgb.jpg|png`` + ``<stem>_depth.png``;
  ``<stem>.jpg|png`` + ``<stem>_depth.png``;
  ``rgb/<stem>.jpg|png`` + ``depth/<stem>.png`` (sibling folders);
* single RGB files, whose depth partner is found by the same rules.

Files named ``*_depth.png``, files inside a ``depth/`` folder, and outputs of
``shmp predict`` (``*_label.png``, ``*_overlay.png``) are never taken as
colour images. An RGB file without its depth partner is a bad input.
Intrinsics: ``--intrinsics fx,fy,cx,cy`` or a JSON file with those keys
(0-based principal point); default the Primesense constants (f = 570.3 px,
principal point at the image centre for sizes other than 640x480), or a
dataset's ``intrinsics.json`` when the input folder has one.

For each frame it writes ``<stem>_label.png``, ``<stem>_overlay.png``,
``<stem>_proba.npz``, ``<stem>.ply`` and ``<stem>_parts.json`` into the output
folder (:mod:`shmp.io_outputs`), each atomically. Frames whose five outputs
already exist are skipped unless ``--overwrite``. Frames run in parallel
(joblib, loky, ``--jobs``). A bad input never stops the run: it is reported,
and at the end the list of failures is printed and written to
``errors.json`` (always written; ``[]`` when all went well) and
``failures.txt`` (one ``input<TAB>reason`` line each, written only when
something failed).

Exit status of ``shmp predict``: 0 when every input was labelled (or
skipped as done), 1 when at least one input failed, 2 (from ``shmp.cli``)
when nothing could run at all (unreadable model file, no inputs found).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shmp.data.io import atomic_write_bytes
from shmp.errors import ConfigError, DataError, ShmpError

__all__ = [
    "add_train_arguments",
    "run_train",
    "add_predict_arguments",
    "run_predict",
    "PredictItem",
    "discover_inputs",
    "parse_intrinsics",
    "predict_one",
]

_IMAGE_EXT = (".jpg", ".jpeg", ".png")
_NOT_RGB_SUFFIXES = ("_depth.png", "_label.png", "_overlay.png")


# ---------------------------------------------------------------------------
# shmp train
# ---------------------------------------------------------------------------
def add_train_arguments(parser) -> None:
    """Options of ``shmp train``."""
    parser.add_argument("--data", required=True, metavar="DIR", help="dataset folder in the UMD layout")
    parser.add_argument("--split", required=True, metavar="SPLIT",
                        help="category_split, novel_split, fold:K (K=1..10) or all; trains on its training side")
    parser.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.npz)")
    parser.add_argument("--features", default="all",
                        help="all (gray,depth,normal,curvature), appearance (rgb,gray), "
                             "geometry (depth,normal,curvature) or kinds k1,k2 (default: all)")
    parser.add_argument("--no-crf", action="store_true", help="no CRF refinement")
    parser.add_argument("--crf-weight", default="cv", metavar="W|cv",
                        help="CRF weight w, or cv to choose it by tool-grouped cross-validation (default)")
    parser.add_argument("--preset", default="demo", choices=("tiny", "demo", "thesis"),
                        help="HMP architecture preset (default: demo)")
    parser.add_argument("--patches", type=int, default=None, metavar="N",
                        help="layer-1 patches per feature kind for dictionary learning (default: the preset's)")
    parser.add_argument("--n-segments", type=int, default=300, help="superpixels per frame (default 300)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--jobs", type=int, default=1, help="processes for feature extraction (default 1)")
    parser.add_argument("--max-frames-per-tool", type=int, default=None, metavar="N",
                        help="use at most N frames of each training tool")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _crf_weight_arg(text):
    if str(text).strip().lower() == "cv":
        return "cv"
    try:
        w = float(text)
    except ValueError:
        raise ConfigError(f"--crf-weight must be a number or 'cv', got {text!r}") from None
    if not np.isfinite(w) or w < 0:
        raise ConfigError(f"--crf-weight must be >= 0, got {text!r}")
    return w


def run_train(args) -> int:
    """Train on the training side of ``args.split`` and save the model."""
    from shmp.data.dataset import UMDDataset
    from shmp.model import SHMP, resolve_features

    features = resolve_features(args.features)
    crf_weight = _crf_weight_arg(args.crf_weight)
    ds = UMDDataset(args.data)
    train, _ = ds.split(args.split)
    if getattr(args, "max_frames_per_tool", None):
        train = train.subsample(per_tool=int(args.max_frames_per_tool))
    if len(train) == 0:
        raise DataError(args.data, f"no labelled frames on the training side of {args.split!r}")
    progress = not getattr(args, "quiet", False)
    model = SHMP(features=args.features if args.features in ("all", "appearance", "geometry") else list(features),
                 crf=not args.no_crf, crf_weight=crf_weight, hmp_preset=args.preset,
                 hmp_patches=getattr(args, "patches", None),
                 n_segments=int(args.n_segments), n_jobs=int(args.jobs), progress=progress,
                 random_state=int(args.seed))
    t0 = time.perf_counter()
    print(f"shmp train: {len(train)} frames of {len(train.tools)} tools ({args.split}, training side), "
          f"features {','.join(features)}, preset {args.preset}", file=sys.stderr)
    model.fit(train, manifest={"split": args.split, "data_root": Path(args.data).resolve().name})
    digest = model.save(args.out)
    print(f"shmp train: wrote {args.out} (sha256 {digest[:16]}...) in {time.perf_counter() - t0:.1f} s; "
          f"CRF weight {model.crf_weight_:g}", file=sys.stderr)
    return 0


# ---------------------------------------------------------------------------
# shmp predict: inputs
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PredictItem:
    """One frame to label: its output stem and files, or why it cannot run."""

    stem: str
    rgb: Path
    depth: Path | None
    error: str | None = None


def _is_rgb_candidate(p: Path) -> bool:
    name = p.name.lower()
    if p.suffix.lower() not in _IMAGE_EXT or name.startswith("."):
        return False
    if any(name.endswith(s) for s in _NOT_RGB_SUFFIXES):
        return False
    return p.parent.name.lower() != "depth"


def _partner(p: Path) -> tuple[str, Path]:
    """(stem, depth path) of an RGB file under the accepted namings."""
    name = p.name
    low = name.lower()
    for ext in _IMAGE_EXT:
        if low.endswith("_rgb" + ext):
            stem = name[: -len("_rgb" + ext)]
            return stem, p.with_name(f"{stem}_depth.png")
    stem = p.stem
    if p.parent.name.lower() == "rgb":
        d = p.parent.parent / "depth" / f"{stem}.png"
        if d.exists() or not p.with_name(f"{stem}_depth.png").exists():
            return stem, d
    return stem, p.with_name(f"{stem}_depth.png")


def discover_inputs(paths, exclude=None) -> list[PredictItem]:
    """Frames named by ``paths`` (files or folders, see the module docstring).

    Parameters
    ----------
    paths : sequence of path-like
    exclude : path-like, optional
        A folder never searched (the output folder).

    Returns
    -------
    list of PredictItem
        In a deterministic order; an item whose depth partner is missing, or
        a path that does not exist, carries an ``error``. Stems that repeat
        across folders are made unique with their parent folders' names.
    """
    exclude = Path(exclude).resolve() if exclude is not None else None
    found: list[tuple[Path, str | None]] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            found.append((p, "input not found"))
            continue
        if p.is_file():
            if not _is_rgb_candidate(p) and p.suffix.lower() not in _IMAGE_EXT:
                found.append((p, f"not an image file ({p.suffix or 'no extension'})"))
            else:
                found.append((p, None))
            continue
        for dirpath, dirnames, filenames in os.walk(p):
            d = Path(dirpath)
            if exclude is not None and (d.resolve() == exclude or exclude in d.resolve().parents):
                dirnames[:] = []
                continue
            dirnames[:] = sorted(x for x in dirnames if not x.startswith("."))
            for fn in sorted(filenames):
                fp = d / fn
                if _is_rgb_candidate(fp):
                    found.append((fp, None))
    items = []
    seen_rgb = set()
    for p, err in found:
        key = str(p.resolve()) if p.exists() else str(p)
        if key in seen_rgb:
            continue
        seen_rgb.add(key)
        if err is not None:
            items.append(PredictItem(p.stem or p.name, p, None, err))
            continue
        stem, depth = _partner(p)
        if not depth.exists():
            items.append(PredictItem(stem, p, None, f"depth partner missing: {depth}"))
        else:
            items.append(PredictItem(stem, p, depth))
    # unique output stems
    counts: dict[str, int] = {}
    for it in items:
        counts[it.stem] = counts.get(it.stem, 0) + 1
    out = []
    for it in items:
        if counts[it.stem] > 1:
            parent = it.rgb.parent
            if parent.name.lower() == "rgb":
                parent = parent.parent
            stem = f"{parent.name}__{it.stem}"
            it = PredictItem(stem, it.rgb, it.depth, it.error)
        out.append(it)
    return out


def parse_intrinsics(text):
    """``--intrinsics``: ``fx,fy,cx,cy`` or a JSON file path; None passes through."""
    from shmp.data.frame import Intrinsics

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


def _folder_intrinsics(item: PredictItem):
    """A dataset's ``intrinsics.json`` in an ancestor of the RGB file (up to 4 levels)."""
    from shmp.data.frame import Intrinsics

    d = item.rgb.parent
    for _ in range(4):
        f = d / "intrinsics.json"
        if f.is_file():
            return Intrinsics.from_json(f)
        if d.parent == d:
            break
        d = d.parent
    return None


# ---------------------------------------------------------------------------
# shmp predict: work per frame
# ---------------------------------------------------------------------------
def output_paths(out_dir, stem) -> dict:
    from shmp.io_outputs import OUTPUT_SUFFIXES

    out_dir = Path(out_dir)
    return {k: out_dir / f"{stem}{s}" for k, s in OUTPUT_SUFFIXES.items()}


_MODEL_CACHE: dict = {}


def _get_model(model_path: str):
    key = (model_path, os.path.getmtime(model_path))
    m = _MODEL_CACHE.get(key)
    if m is None:
        from shmp.model import SHMP

        _MODEL_CACHE.clear()
        m = SHMP.load(model_path)
        m.progress = False
        _MODEL_CACHE[key] = m
    return m


def predict_one(model, item: PredictItem, out_dir, intrinsics=None, proba_dtype="float16") -> dict:
    """Label one frame and write its five outputs; return their paths.

    Raises
    ------
    FrameError, ShmpError
        When the input cannot be read or processed.
    """
    from shmp.data.io import read_frame
    from shmp.io_outputs import (write_label_png, write_overlay_png, write_parts_json, write_ply,
                                 write_proba_npz)

    if item.error is not None:
        raise DataError(item.rgb, item.error)
    intr = intrinsics if intrinsics is not None else _folder_intrinsics(item)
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


def _task(model_path, item, out_dir, intrinsics, proba_dtype):
    import warnings

    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = _get_model(model_path)
            predict_one(model, item, out_dir, intrinsics, proba_dtype)
        return item, None, time.perf_counter() - t0
    except ShmpError as e:
        return item, str(e), time.perf_counter() - t0
    except Exception as e:  # noqa: BLE001 - a bad input must never stop the batch
        return item, f"{item.rgb}: {type(e).__name__}: {e}", time.perf_counter() - t0


# ---------------------------------------------------------------------------
# shmp predict: command
# ---------------------------------------------------------------------------
def add_predict_arguments(parser) -> None:
    """Options of ``shmp predict``."""
    parser.add_argument("--model", default=None, metavar="MODEL",
                        help="model file from shmp train (default: the model shipped with shmp, "
                             "trained on the synthetic demo data)")
    parser.add_argument("--input", required=True, nargs="+", metavar="PATH",
                        help="UMD dataset folders, folders of RGB-D pairs, or RGB files")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--intrinsics", default=None, metavar="JSON|fx,fy,cx,cy",
                        help="camera intrinsics (0-based principal point); default Primesense")
    parser.add_argument("--jobs", type=int, default=1, help="parallel processes (default 1)")
    parser.add_argument("--overwrite", action="store_true", help="redo frames whose outputs exist")
    parser.add_argument("--proba-dtype", default="float16", choices=("float16", "float32"),
                        help="dtype of the stored probabilities (default float16)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run_predict(args) -> int:
    """Batch inference; see the module docstring for inputs, outputs and exit codes."""
    from tqdm.auto import tqdm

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
    progress = not getattr(args, "quiet", False)
    done = 0
    t0 = time.perf_counter()
    if todo:
        if jobs == 1 or len(todo) == 1:
            results = (_task(model_path, it, out_dir, intrinsics, args.proba_dtype) for it in todo)
        else:
            from joblib import Parallel, delayed

            results = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")(
                delayed(_task)(model_path, it, out_dir, intrinsics, args.proba_dtype) for it in todo)
        for item, err, _ in tqdm(results, total=len(todo), desc="shmp predict", unit="frame",
                                 disable=not progress):
            if err is None:
                done += 1
            else:
                failures.append((item, err))
                tqdm.write(f"shmp predict: skipped {item.rgb}: {err}", file=sys.stderr)
    failures.sort(key=lambda f: str(f[0].rgb))
    errors = [{"input": str(it.rgb), "stem": it.stem, "error": msg} for it, msg in failures]
    atomic_write_bytes(out_dir / "errors.json", (json.dumps(errors, indent=1) + "\n").encode("utf-8"))
    fail_txt = out_dir / "failures.txt"
    if failures:
        atomic_write_bytes(fail_txt, "".join(f"{e['input']}\t{e['error']}\n" for e in errors).encode("utf-8"))
    elif fail_txt.exists():
        fail_txt.unlink()
    dt = time.perf_counter() - t0
    print(f"shmp predict: {done} labelled, {skipped} already done, {len(failures)} failed "
          f"({dt:.1f} s) -> {out_dir}", file=sys.stderr)
    if failures:
        print("shmp predict: failed inputs:", file=sys.stderr)
        for e in errors:
            print(f"  {e['input']}: {e['error']}", file=sys.stderr)
        return 1
    return 0
