"""Batch inference over RGB-D frames, safe to leave running: :func:`predict_batch` (``shmp predict``).

``predict_batch(inputs, out_dir, model=MODEL)`` labels RGB-D frames and
writes every output of each.
Accepted inputs are UMD dataset folders, plain folders of RGB-D pairs and
single RGB files (:mod:`shmp.io.discover` has the namings).
Intrinsics: ``--intrinsics fx,fy,cx,cy`` or a JSON file with those keys
(0-based principal point); default the Primesense constants (f = 570.3 px,
principal point at the image centre for sizes other than 640x480), or a
dataset's ``intrinsics.json`` when the input folder has one. Intrinsics no
camera has (``fx = 1e-300``, ``cx = -1e9``) are refused.

Outputs. Each frame has an output name that depends on its RGB file alone
(:func:`shmp.io.discover.output_name`: the stem and a hash of the file's
absolute path, e.g. ``mug_01_00000001-3fa2b1c94e``), so no two inputs share
outputs and a frame keeps its name in any batch. For a frame ``<name>`` the
output folder gets ``<name>_label.png``, ``<name>_overlay.png``,
``<name>_proba.npz``, ``<name>.ply`` and ``<name>_parts.json``
(:mod:`shmp.outputs`) and, for a model with a material stream (the
two-stream CNN of thesis chapter 4), ``<name>_material.png`` (colour-coded),
``<name>_material_ids.png`` (the ids) and each part's ``material`` in the
parts JSON (the majority material over its pixels), each written atomically (temporary file + rename),
then ``<name>_record.json``: the model's content hash, the SHA-256 of the
input files as they were decoded, the settings (intrinsics, probability
dtype, shmp version) and the SHA-256 of each output
(:mod:`shmp.outputs.batch`).

Reruns. A frame is skipped as up to date only when its record matches what
this run would write (same model, same input bytes, same settings) and every
output file matches its hash; a new model, new intrinsics, a changed input,
or a missing or damaged output redoes it. ``--overwrite`` redoes every frame.

Safety. ``--out`` is checked (a folder, created, writable) before any work,
refused when it is an ``--input`` folder or holds one (the output folder is
never searched for inputs: :func:`check_out_apart`), and locked: a second ``shmp`` run into the same folder refuses at once
naming the pid holding it (exit status 2), or waits with ``--wait``. The
temporary ``.part`` files of a killed run are removed under the lock. Each
image's pixel count is read from its header before decoding and refused
above ``--max-pixels`` (default 20 megapixels). A truncated JPEG (also one
with an end-of-image marker appended), an all-zero depth image and the
other bad inputs of :mod:`shmp.io.umd` are refused with a named reason; a
bad input never stops the run. Frames run in worker processes with
``--jobs N`` (capped at the cores); the workers end with the command
whatever ends it (SIGTERM, SIGKILL, Ctrl-C), and a worker that dies (e.g.
killed for memory) fails only its frame.

Reports, written at the end of every run, also an interrupted one, and every
minute while it runs: ``summary.json`` (the model, the counts, and per input
its output name, status ``labelled`` / ``up to date`` / ``failed`` /
``not run`` and error), ``errors.json`` (the failures; ``[]`` when none) and
``failures.txt`` (one ``input<TAB>reason`` line each; removed when nothing
failed). They describe the latest run. Each is written on its own; one that
cannot be written (disk full) is named on stderr, where the failure list
is printed too.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from shmp.core.errors import ConfigError, DataError, ModelFileError, ShmpError
from shmp.core.lifetime import parent_gone
from shmp.core.options import parallel_jobs
from shmp.core.parallel import WorkerPool
from shmp.core.version import __version__
from shmp.geometry import capture_problems, region_of_interest
from shmp.io import read_frame
from shmp.io.discover import discover_inputs, intrinsics_file
from shmp.io.frame import Intrinsics
from shmp.model import default_model_path, load_estimator
from shmp.model.prediction import with_roi
from shmp.outputs.batch import (
    RECORD_SUFFIX,
    OutputLock,
    file_sha256,
    frame_record,
    prepare_output_dir,
    read_record,
    record_problem,
    remove_stale_parts,
    write_json,
    write_reports,
)
from shmp.outputs.files import (
    MATERIAL_SUFFIXES,
    OUTPUT_SUFFIXES,
    write_label_png,
    write_material_ids_png,
    write_material_png,
    write_overlay_png,
    write_ply,
    write_proba_npz,
)
from shmp.outputs.parts import write_parts_json

__all__ = ["predict_batch", "predict_one", "output_paths", "check_out_apart", "Batch", "OUTPUT_KINDS"]


#: Output kinds of a frame, in the order they are written (the record comes after them).
OUTPUT_KINDS = ("proba", "ply", "parts", "overlay", "label")
#: The material maps, written after them by a model with a material stream.
MATERIAL_KINDS = tuple(MATERIAL_SUFFIXES)


_REPORT_EVERY_S = 60.0


def output_paths(out_dir, name) -> dict:
    """The five output files, the material maps and the record of frame ``name`` in ``out_dir``, by kind."""

    out_dir = Path(out_dir)
    paths = {k: out_dir / f"{name}{s}" for k, s in {**OUTPUT_SUFFIXES, **MATERIAL_SUFFIXES}.items()}
    paths["record"] = out_dir / f"{name}{RECORD_SUFFIX}"
    return paths


def _intrinsics_for(item, intrinsics, cache=None):
    """``(Intrinsics or None, setting)``: what frame ``item`` is read with, and how its record names it."""

    if intrinsics is not None:
        return intrinsics, {"source": "--intrinsics", **intrinsics.to_dict()}
    f = intrinsics_file(item)
    if f is None:
        return None, {"source": "primesense default"}
    key = str(f)
    if cache is not None and key in cache:
        k = cache[key]
    else:
        k = Intrinsics.from_json(f)
        if cache is not None:
            cache[key] = k
    return k, {"source": str(f.resolve()), **k.to_dict()}


def _settings(intr_setting, proba_dtype, roi="model") -> dict:
    out = {"intrinsics": intr_setting, "proba_dtype": str(proba_dtype), "shmp_version": __version__}
    if roi != "model":  # the model's own setting is part of its hash
        out["roi"] = roi
    return out


def predict_one(model, item, out_dir, intrinsics=None, proba_dtype="float16", roi="model") -> dict:
    """Label one frame and write its five outputs (not its record).

    Parameters
    ----------
    model : SHMP or SRFDetector
        A fitted model.
    item : shmp.io.discover.PredictItem
    out_dir : path-like
    intrinsics : Intrinsics, optional
        Default: the input folder's ``intrinsics.json``, else Primesense.
    proba_dtype : {"float16", "float32"}
    roi : {"auto", "model", "none", "support-plane"}
        Label only the region of interest (:func:`shmp.model.with_roi`).

    Returns
    -------
    dict
        ``inputs`` (per input kind its path and the SHA-256 of the bytes
        decoded), ``settings``, ``outputs`` (per kind its file name and
        SHA-256), ready for :func:`shmp.outputs.batch.frame_record`,
        ``region``, what was labelled (``Prediction.region``), and
        ``warnings``, the frame's capture problems
        (:func:`shmp.geometry.capture_problems`: depth not registered to
        colour, the tool's distance or size unlike the training frames').

    Raises
    ------
    FrameError, ShmpError
        When the input cannot be read or processed, or an output cannot be
        written.
    """

    if item.error is not None:
        raise DataError(item.rgb, item.error)
    intr, intr_setting = _intrinsics_for(item, intrinsics)
    digests: dict = {}
    frame = read_frame(item.rgb, item.depth, intrinsics=intr, load_labels=False, digests=digests)
    model = with_roi(model, roi)
    pred = model.predict_frame(frame)
    parts = pred.parts(frame.intrinsics)
    # the same region the detector used (seeded), where it used one: the tool's depth and size are checked there
    mask = region_of_interest(pred.points, frame.rgb)[0] if pred.region == "support-plane" else None
    problems = capture_problems(frame.rgb, frame.depth, frame.intrinsics, mask)
    if parent_gone():  # an orphaned worker writes nothing
        raise ShmpError("the shmp command that started this worker is gone")
    paths = output_paths(out_dir, item.name)
    i = frame.intrinsics
    writers = {
        "proba": lambda p: write_proba_npz(p, pred.proba_as(proba_dtype), dtype=np.dtype(proba_dtype)),
        "ply": lambda p: write_ply(p, pred.points, frame.rgb, pred.labels),
        "parts": lambda p: write_parts_json(p, parts, {
            "input": str(item.rgb), "depth": str(item.depth), "stem": item.stem, "name": item.name,
            "image_size": [int(frame.shape[1]), int(frame.shape[0])],
            "intrinsics": {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy},
            "crf_weight": float(model.crf_weight_) if getattr(model, "crf", False) else 0.0,
            "region": pred.region,
        }, materials=pred.materials),
        "overlay": lambda p: write_overlay_png(p, frame.rgb, pred.labels),
        "label": lambda p: write_label_png(p, pred.labels),
    }
    if pred.materials is not None:
        writers["material"] = lambda p: write_material_png(p, pred.materials)
        writers["material_ids"] = lambda p: write_material_ids_png(p, pred.materials)
    outputs = {}
    for kind in OUTPUT_KINDS + (MATERIAL_KINDS if pred.materials is not None else ()):
        writers[kind](paths[kind])
        outputs[kind] = {"file": paths[kind].name, "sha256": file_sha256(paths[kind])}
    inputs = {"rgb": {"path": str(item.rgb.resolve()), "sha256": digests["rgb"]},
              "depth": {"path": str(Path(item.depth).resolve()), "sha256": digests["depth"]}}
    return {"inputs": inputs, "settings": _settings(intr_setting, proba_dtype, roi), "outputs": outputs,
            "region": pred.region, "warnings": problems}


_MODEL_CACHE: dict = {}


def _get_model(model_path: str, sha256: str | None = None):
    """The model of ``model_path``, loaded once per process (again when the file changes).

    Raises
    ------
    ModelFileError
        When the file is bad, or its content hash is not ``sha256``.
    """

    key = (model_path, os.path.getmtime(model_path), os.path.getsize(model_path))
    m = _MODEL_CACHE.get(key)
    if m is None:
        _MODEL_CACHE.clear()
        m = load_estimator(model_path)  # S-HMP or SRF
        m.progress = False
        _MODEL_CACHE[key] = m
    if sha256 is not None and m.model_meta_.get("content_sha256") != sha256:
        raise ModelFileError(model_path, "the model file changed while this batch ran; rerun shmp predict")
    return m


def _task(model_path, model_sha, item, out_dir, intrinsics, proba_dtype, roi="model"):
    """One frame, in this process or a worker: what :func:`predict_one` returns, plus ``seconds``."""
    t0 = time.perf_counter()
    try:
        out = predict_one(_get_model(model_path, model_sha), item, out_dir, intrinsics, proba_dtype, roi)
    except MemoryError:
        raise ShmpError(f"{item.rgb}: out of memory (try a lower --max-pixels or fewer --jobs)") from None
    out["seconds"] = round(time.perf_counter() - t0, 3)
    return out


class Batch:
    """The state of one run of :func:`predict_batch`: each input's status, and the reports made of it."""

    def __init__(self, out_dir: Path, items, model_path: str, model_sha: str):
        self.out_dir = out_dir
        self.items = list(items)
        self.status = {i: "not run" for i in range(len(self.items))}
        self.errors: dict = {}
        self.model = {"path": model_path, "sha256": model_sha}
        self.started = time.time()
        self.state = "running"
        self.report_problems: list = []
        self.seconds = 0.0
        self.regions: dict = {}
        self.warnings: dict = {}

    def set(self, i: int, status: str, error: str | None = None) -> None:
        self.status[i] = status
        if error is not None:
            self.errors[i] = error

    def count(self, status: str) -> int:
        return sum(1 for s in self.status.values() if s == status)

    def failures(self) -> list:
        return [{"input": str(self.items[i].rgb), "stem": self.items[i].stem, "name": self.items[i].name,
                 "error": self.errors[i]}
                for i in sorted(self.errors, key=lambda i: str(self.items[i].rgb)) if self.status[i] == "failed"]

    def summary(self) -> dict:
        frames = []
        for i, it in enumerate(self.items):
            frames.append({"input": str(it.rgb), "depth": None if it.depth is None else str(it.depth),
                           "name": it.name, "status": self.status[i], "error": self.errors.get(i),
                           **({"region": self.regions[i]} if i in self.regions else {}),
                           **({"warnings": self.warnings[i]} if i in self.warnings else {})})
        return {"command": "shmp predict", "state": self.state, "model": self.model,
                "started": _iso(self.started), "updated": _iso(time.time()),
                "seconds": round(time.time() - self.started, 1),
                "counts": {s: self.count(s) for s in ("labelled", "up to date", "failed", "not run")},
                "frames": frames}

    def write(self) -> list:
        self.report_problems = write_reports(self.out_dir, self.summary(), self.failures())
        return self.report_problems


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t))


def _plan(batch: Batch, intrinsics, proba_dtype, overwrite: bool, roi="model") -> list:
    """Mark bad and up-to-date inputs; the indices of the frames to compute."""

    names: dict = {}
    cache: dict = {}
    todo = []
    for i, it in enumerate(batch.items):
        if it.error is not None:
            batch.set(i, "failed", f"{it.rgb}: {it.error}")
            continue
        if it.name in names:  # two paths of one file are merged by discovery; this is a hash collision
            batch.set(i, "failed", f"{it.rgb}: output name {it.name} is already taken by "
                                   f"{batch.items[names[it.name]].rgb}; rename one of them")
            continue
        names[it.name] = i
        if overwrite:
            todo.append(i)
            continue
        paths = output_paths(batch.out_dir, it.name)
        record = read_record(paths["record"])
        if record is None:
            todo.append(i)
            continue
        try:
            _, setting = _intrinsics_for(it, intrinsics, cache)
        except ShmpError:
            todo.append(i)  # the frame reports it
            continue
        expected = {"model": {"sha256": batch.model["sha256"]},
                    "inputs": {"rgb": {"path": str(it.rgb.resolve()), "sha256": file_sha256(it.rgb)},
                               "depth": {"path": str(Path(it.depth).resolve()), "sha256": file_sha256(it.depth)}},
                    "settings": _settings(setting, proba_dtype, roi)}
        listed = record.get("outputs") if isinstance(record.get("outputs"), dict) else {}
        kinds = OUTPUT_KINDS + tuple(k for k in MATERIAL_KINDS if k in listed)
        if record_problem(record, expected, batch.out_dir, kinds) is None:
            batch.set(i, "up to date")
        else:
            todo.append(i)
    return todo


def _finish_frame(batch: Batch, i: int, out: dict) -> None:
    """Write frame ``i``'s record (last: it marks the frame done) and mark it labelled."""

    it = batch.items[i]
    rec = frame_record(it.name, {"sha256": batch.model["sha256"]}, out["inputs"], out["settings"], out["outputs"],
                       model_path=batch.model["path"], region=out.get("region"), warnings=out.get("warnings", []),
                       seconds=out.get("seconds"), written=_iso(time.time()))
    try:
        write_json(output_paths(batch.out_dir, it.name)["record"], rec)
    except ShmpError as e:
        batch.set(i, "failed", str(e))
        return
    batch.set(i, "labelled")
    if out.get("region"):
        batch.regions[i] = out["region"]
    for problem in out.get("warnings", ()):
        batch.warnings.setdefault(i, []).append(problem)
        tqdm.write(f"shmp predict: warning: {it.rgb}: {problem}", file=sys.stderr)


def _run_frames(batch: Batch, todo, model_path, intrinsics, jobs, proba_dtype, roi, progress) -> None:
    """Label the frames ``todo`` of ``batch`` here (``jobs`` 1) or in worker processes, recording each."""

    sha = batch.model["sha256"]
    bar = tqdm(total=len(todo), desc="shmp predict", unit="frame", disable=not progress)
    last_report = time.monotonic()

    def done(i, ok, value):
        nonlocal last_report
        if ok:
            _finish_frame(batch, i, value)
        else:
            it = batch.items[i]
            msg = value if str(it.rgb) in value else f"{it.rgb}: {value}"
            batch.set(i, "failed", msg)
            tqdm.write(f"shmp predict: failed {msg}", file=sys.stderr)
        bar.update(1)
        if time.monotonic() - last_report > _REPORT_EVERY_S:
            batch.write()
            last_report = time.monotonic()

    try:
        if jobs == 1:
            for i in todo:
                it = batch.items[i]
                try:
                    value, ok = _task(model_path, sha, it, batch.out_dir, intrinsics, proba_dtype,
                                      roi), True
                except ShmpError as e:
                    value, ok = str(e), False
                except Exception as e:  # noqa: BLE001 - a bad input must never stop the batch
                    value, ok = f"{type(e).__name__}: {e}", False
                done(i, ok, value)
        else:
            tasks = [(model_path, sha, batch.items[i], batch.out_dir, intrinsics, proba_dtype, roi)
                     for i in todo]
            with WorkerPool(_task, jobs) as pool:
                for k, ok, value in pool.imap_unordered(tasks):
                    done(todo[k], ok, value)
    finally:
        bar.close()


def check_out_apart(inputs, out_dir) -> None:
    """Refuse an output folder that is an input folder or holds one.

    The output folder is never searched for inputs
    (:func:`shmp.io.discover.discover_inputs` excludes it), so an ``--input``
    folder that is ``--out`` or lies inside it would give no frame at all.
    An ``--out`` inside an ``--input`` folder is accepted: the frames beside
    it are found.

    Raises
    ------
    ConfigError
        Naming the ``--input`` folder and the ``--out`` folder.
    """
    out = Path(os.path.abspath(out_dir)).resolve()
    for raw in inputs:
        p = Path(raw)
        if not p.is_dir():
            continue
        folder = p.resolve()
        if folder == out:
            raise ConfigError(f"--out {out_dir} is the --input folder {raw}: shmp predict never reads its own output "
                              "folder; give another --out (a folder beside the inputs, or one inside the --input folder)")
        if out in folder.parents:
            raise ConfigError(f"--input {raw} is inside the --out folder {out_dir}, which shmp predict never reads; "
                              "give another --out")


def _no_images(inputs, out_dir) -> str:
    """The message of a batch without inputs; it names the --out folder when one of the inputs holds it."""
    msg = f"no RGB images found in {' '.join(map(str, inputs))}"
    out = Path(out_dir).resolve()
    if any(Path(raw).is_dir() and Path(raw).resolve() in out.parents for raw in inputs):
        msg += f" (outside the --out folder {out_dir}, which is never searched)"
    return msg


def predict_batch(inputs, out_dir, model=None, *, intrinsics=None, proba_dtype: str = "float16", roi: str = "auto",
                  jobs: int = 1, overwrite: bool = False, wait: bool = False, progress: bool = True,
                  on_finish=None) -> Batch:
    """Label every RGB-D frame found in ``inputs`` and write its outputs and record into ``out_dir``.

    Parameters
    ----------
    inputs : sequence of path-like
        UMD dataset folders, folders of RGB-D pairs, or RGB files
        (:func:`shmp.io.discover.discover_inputs`).
    out_dir : path-like
        Output folder: created, checked writable, and locked while this runs.
    model : path-like, optional
        A model file of any method (:func:`shmp.model.load_estimator`);
        default the shipped model (:func:`shmp.model.default_model_path`).
    intrinsics : Intrinsics, optional
        Default: each input folder's ``intrinsics.json``, else Primesense.
    proba_dtype : {"float16", "float32"}
        dtype of the stored probabilities.
    roi : {"auto", "model", "none", "support-plane"}
        The region of interest (:func:`shmp.model.with_roi`): by default the
        points off the support plane where they serve, else the whole frame
        (each frame's record says which, ``region``); the model's own
        setting, none, or the points off the support plane.
    jobs : int
        Worker processes (1: this process; -1: one per core), at most one per frame; inside
        :func:`shmp.core.cluster.use_scheduler`, the cluster's slots.
    overwrite : bool
        Redo every frame; otherwise frames whose record and outputs are
        current are skipped.
    wait : bool
        Wait for another run that holds ``out_dir``'s lock instead of refusing.
    progress : bool
        Show a progress bar.
    on_finish : callable, optional
        Called with the :class:`Batch` when the run ends, also when it is
        interrupted, after the reports are written.

    Returns
    -------
    Batch
        The run: per input its status and error (``count``, ``failures()``),
        ``report_problems`` (reports that could not be written) and
        ``seconds``. The reports (``summary.json``, ``errors.json``,
        ``failures.txt``) are written, also when the run is interrupted.

    Raises
    ------
    ShmpError
        A bad model file, output folder or lock held (nothing is labelled),
        an ``out_dir`` that is an input folder or holds one
        (:func:`check_out_apart`), or no inputs found (the reports say so).
    """
    check_out_apart(inputs, out_dir)
    model_path = str(Path(default_model_path() if model is None else model).resolve())
    estimator = _get_model(model_path) if Path(model_path).is_file() else load_estimator(model_path)
    model_sha = estimator.model_meta_["content_sha256"]
    with_roi(estimator, roi)  # an SRF model refuses a region of interest before any frame is read
    out_dir = prepare_output_dir(out_dir)
    t0 = time.perf_counter()
    with OutputLock(out_dir, wait=wait, command="shmp predict"):
        removed = remove_stale_parts(out_dir)
        if removed:
            print(f"shmp predict: removed {len(removed)} temporary file(s) of an earlier, killed run", file=sys.stderr)
        items = discover_inputs(inputs, exclude=out_dir)
        batch = Batch(out_dir, items, model_path, model_sha)
        try:
            if not items:
                raise DataError(None, _no_images(inputs, out_dir))
            todo = _plan(batch, intrinsics, proba_dtype, overwrite, roi)
            if todo:
                n = parallel_jobs(jobs, len(todo), "shmp predict")
                _run_frames(batch, todo, model_path, intrinsics, n, proba_dtype, roi, progress)
            batch.state = "complete"
        except BaseException as e:
            batch.state = "interrupted" if isinstance(e, KeyboardInterrupt) else f"stopped: {e}"
            raise
        finally:
            batch.write()
            batch.seconds = time.perf_counter() - t0
            if on_finish is not None:
                on_finish(batch)
    return batch
