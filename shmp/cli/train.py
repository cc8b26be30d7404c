"""``shmp train``: an S-HMP, SRF or CNN model on the training side of a split.

``--method srf`` trains the structured random forest of thesis section 3.4
(:class:`shmp.srf.SRFDetector`; ``--features`` then names kinds of section
3.3, default depth, normal, curvature, sicv; ``--trees`` and ``--max-depth``
its forest; the S-HMP options ``--preset``, ``--patches``, ``--n-segments``,
``--no-crf`` and ``--crf-weight`` do not apply) instead of S-HMP (the default).
``--method cnn`` trains the affordance CNN of section 3.5
(:class:`shmp.cnn.CNNDetector`, the ``shmp[cnn]`` extra) on the ``--data``
frames mixed with synthetic frames of the split's training tools rendered
during training (``--synthetic-fraction``), for ``--steps`` steps of
``--batch-size`` crops on ``--device``; a checkpoint ``MODEL.ckpt.npz`` is
written every 500 steps and ``--resume`` goes on from it after a kill.
``--init MODEL`` fine-tunes a CNN model file instead of a new network (its
features and widths; ``--learning-rate`` default 3e-4 then), and
``--calibration-data`` refits the temperature of its sigmoids afterwards
(:meth:`~shmp.cnn.CNNDetector.recalibrate`). ``--method cnn-material``
trains the two-stream network of thesis chapter 4 (section 4.3, Fig. 4.1b:
:class:`shmp.cnn.CNNMaterialDetector`) with the same options: a geometry
stream on ``--features`` and a material stream on RGB, learning the
materials from the frames' ``_material.png`` (``shmp generate --extended``)
and from the extended synthetic frames it renders (non-tool objects alone
and beside the tools); frames without material labels train its affordance
output only.

``shmp train --data DIR [--data DIR ...] --split SPLIT --out MODEL`` trains an
:class:`~shmp.model.SHMP` on the training side of ``category_split``,
``novel_split``, ``fold:K`` (K = 1..10) or ``all`` and writes a model file
(:meth:`~shmp.model.SHMP.save`: arrays and JSON, never pickle).

``--data`` may be given more than once (e.g. the synthetic data, then a
folder of real frames): the split selects the training tools of every
dataset by tool name (:class:`~shmp.io.MultiDataset`). ``--data-weight W``,
once per ``--data`` in the same order, multiplies the SVM weight of every
superpixel of that dataset's frames; ``--augment N`` adds N augmented copies
(:mod:`shmp.io.augment`) of every training frame of each real dataset.
The model file's data manifest lists the datasets with their weights.
``--calibration-data DIR`` (S-HMP and the CNN; more than once for several folders)
keeps those frames out of the SVM and refits its softmax temperature on
them after training (:meth:`~shmp.model.SHMP.recalibrate`; the split's
training side, with ``--augment`` copies of real frames): e.g. an SVM
trained on synthetic frames whose probability maps are tuned on a few real
ones, for ``--calibration-criterion`` ``fw`` (the highest mean F^w of their
maps, default) or ``nll``.

Before any training, ``--out`` is checked (not a folder; its folder created
and writable) and locked (``.<file>.lock`` beside it: one ``shmp train`` per
model file; ``--wait`` queues behind another), and every training frame is
read once: a frame that cannot be read (corrupt or truncated file, all-zero
depth, implausible intrinsics, bad labels, above ``--max-pixels``) is
reported on stderr and skipped, and listed in the model's data manifest
(``skipped_frames``). More than ``--max-bad-frames`` bad frames (default:
10% of the training frames, at least 1) stop the command before it trains.
Training frames whose labels are all background are refused: there would be
nothing to learn; when every superpixel's majority label is one class (the
parts are smaller than the superpixels) the model is written with a warning
on stderr. After fitting, the model labels a few of its own training frames
(:meth:`~shmp.model.SHMP.training_check`, from the features already
extracted); when it labels them all background it is written with a
warning on stderr naming the model file, and its data manifest records the
check (``training_check``).

``--memory SIZE`` (e.g. ``4GB``; or ``$SHMP_MEMORY``) bounds training's memory: the
frames' features wait in a temporary folder and are read back one frame at a
time, and the SVM's training matrix with one fit's copies of it stays within
SIZE (:class:`~shmp.model.SHMP`'s ``memory``); without it everything is held
in memory. With ``--method cnn`` it bounds the cache of the frames' input
maps to half of SIZE and refuses a batch that does not fit beside it
(:class:`~shmp.cnn.CNNDetector`'s ``memory``).

Exit status: 0 when the model was written from every training frame; 1
when it was written but some frames were skipped; 2 when nothing was
written: a bad option, dataset or ``--out``, too many bad frames, only
background labels.
"""

from __future__ import annotations

import math
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from shmp.cnn import CNNDetector, CNNMaterialDetector, require_torch
from shmp.cnn.detector import RECALIBRATION_CRITERIA
from shmp.core.cluster import use_scheduler
from shmp.core.errors import ConfigError, DataError, ShmpError
from shmp.core.features import FEATURE_SETS, resolve_features
from shmp.core.options import (
    add_jobs,
    add_max_pixels,
    add_memory,
    add_quiet,
    add_roi,
    add_scheduler,
    add_wait,
    apply_max_pixels,
    nonnegative_int,
    positive_int,
    resolve_jobs,
    seed_value,
    train_roi,
)
from shmp.experiments.config import get_size_preset
from shmp.io import MultiDataset, UMDDataset
from shmp.io.multi import check_augment, check_weights
from shmp.io.splits import load_split
from shmp.model import SHMP
from shmp.model.file import MAX_SEGMENTS
from shmp.outputs.batch import OutputLock, check_output_file, remove_stale_parts
from shmp.srf import SRFDetector
from shmp.synthetic import sample_frame
from shmp.synthetic.ranges import resolve_part_ranges

__all__ = ["add_arguments", "run", "parse_crf_weight", "training_frames", "check_training_frames"]


def add_arguments(parser) -> None:
    """Options of ``shmp train``."""
    parser.add_argument("--data", required=True, action="append", metavar="DIR",
                        help="dataset folder in the UMD layout; give it again to train on several datasets "
                             "(e.g. the synthetic data, then a folder of real frames)")
    parser.add_argument("--data-weight", action="append", default=None, metavar="W",
                        help="weight (> 0) of the frames of each --data, once per --data in the same order: "
                             "multiplies the SVM weight of their superpixels (default 1 each); or, once, "
                             "'balanced': every dataset weighs as much in total as the first")
    parser.add_argument("--augment", type=int, default=0, metavar="N",
                        help="N augmented copies (in-plane rotation, flip, scale, colour jitter) of every training "
                             "frame of each real dataset, i.e. one whose manifest.json names no generator "
                             "(default 0; synthetic datasets are never augmented)")
    parser.add_argument("--calibration-data", action="append", default=None, metavar="DIR",
                        help="S-HMP: labelled frames (the split's training side) that do not train the SVM but refit "
                             "its softmax temperature afterwards, e.g. a few real frames beside synthetic --data")
    parser.add_argument("--calibration-criterion", default="fw", choices=RECALIBRATION_CRITERIA,
                        help="with --calibration-data: the temperature of the highest mean F^w of their probability "
                             "maps (fw, default) or of the lowest negative log-likelihood (nll); --method cnn also: "
                             "fw-offset (that temperature and one logit offset for all affordances), fw-affordance "
                             "(that temperature and a logit offset per affordance) or auto (fw, fw-offset or "
                             "fw-affordance, whichever scores highest fitted on half of the frames' tools and scored "
                             "on the other half, both ways)")
    parser.add_argument("--split", required=True, metavar="SPLIT",
                        help="category_split, novel_split, fold:K (K=1..10) or all; trains on its training side, "
                             "selected by tool name in every --data")
    parser.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.npz)")
    parser.add_argument("--method", default="shmp", choices=("shmp", "srf", "cnn", "cnn-material"),
                        help="shmp: superpixel HMP + SVM + CRF (chapter 2, default); srf: the structured random "
                             "forest of thesis section 3.4; cnn: the affordance CNN of section 3.5 (needs "
                             "shmp[cnn]), on the --data frames and synthetic frames rendered during training")
    parser.add_argument("--trees", type=positive_int, default=8, metavar="K",
                        help="--method srf: trees per forest (default 8)")
    parser.add_argument("--max-depth", type=positive_int, default=64, metavar="D",
                        help="--method srf: maximum tree depth (default 64)")
    parser.add_argument("--steps", type=positive_int, default=None, metavar="N",
                        help="--method cnn: optimiser steps (default the preset's: 2000 at demo, about 15 to 35 "
                             "minutes on 2 cores)")
    parser.add_argument("--batch-size", type=positive_int, default=8, metavar="B",
                        help="--method cnn: training crops per step (default 8)")
    parser.add_argument("--synthetic-fraction", type=float, default=0.5, metavar="F",
                        help="--method cnn: share of the crops from synthetic frames rendered during training, "
                             "of the split's training tools (default 0.5; 1: synthetic only)")
    parser.add_argument("--part-ranges", default=None, metavar="JSON",
                        help="--method cnn: part sizes of the synthetic tools rendered during training (a file "
                             "written by python -m shmp.synthetic.qa.calibration --write-ranges, as shmp generate "
                             "--part-ranges reads; default: the catalogue's, from published tool dimensions)")
    parser.add_argument("--capture-fraction", type=float, default=0.0, metavar="F",
                        help="--method cnn: share of the synthetic frames rendered under other capture conditions "
                             "(a folded cloth or towel instead of the board; close-range time-of-flight or the "
                             "other-lab sensor whose depth misses thin parts; default 0: the UMD captures')")
    parser.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"),
                        help="--method cnn: where the network trains (default auto: CUDA when present)")
    parser.add_argument("--init", default=None, metavar="MODEL",
                        help="--method cnn: fine-tune this CNN model file (its features and widths) instead of a new "
                             "network, e.g. one trained on synthetic frames only, then on a few real ones")
    parser.add_argument("--learning-rate", type=float, default=None, metavar="LR",
                        help="--method cnn: Adam's base learning rate (default 1e-3; 3e-4 when fine-tuning with --init)")
    parser.add_argument("--validation-data", default=None, metavar="DIR",
                        help="--method cnn: labelled frames (the split's test side) whose mean F^w the progress bar "
                             "shows every --eval-every steps (default: 8 synthetic frames of the split's test tools, "
                             "rendered once; none when the split has no test tools outside its training side)")
    parser.add_argument("--eval-every", type=positive_int, default=250, metavar="N",
                        help="--method cnn: steps between held-out F^w evaluations (default 250)")
    parser.add_argument("--resume", action="store_true",
                        help="--method cnn: go on from the checkpoint MODEL.ckpt.npz of a killed run with the same "
                             "options (written every 500 steps)")
    parser.add_argument("--features", default="all",
                        help="all (gray,depth,normal,curvature), appearance (rgb,gray), "
                             "geometry (depth,normal,curvature) or kinds k1,k2 (default: all)")
    parser.add_argument("--no-crf", action="store_true", help="no CRF refinement")
    parser.add_argument("--crf-weight", default="cv", metavar="W|cv",
                        help="CRF weight w, or cv to choose it by tool-grouped cross-validation (default)")
    parser.add_argument("--preset", default="demo", choices=("tiny", "demo", "thesis"),
                        help="HMP architecture preset (default: demo); with --method cnn the network's size and "
                             "schedule (tiny: a small network on small crops, for tests; demo and thesis: Table 3.1)")
    parser.add_argument("--patches", type=int, default=None, metavar="N",
                        help="layer-1 patches per feature kind for dictionary learning (default: the preset's)")
    parser.add_argument("--n-segments", type=positive_int, default=300,
                        help="superpixels of a 640x480 frame (default 300); frames of other sizes get superpixels "
                             "of the same size in pixels")
    parser.add_argument("--segments-per-frame", action="store_true",
                        help="give every frame --n-segments superpixels, whatever its size")
    parser.add_argument("--seed", type=seed_value, default=0, help="random seed (default 0)")
    add_jobs(parser, "processes for feature extraction (default 1)")
    parser.add_argument("--max-frames-per-tool", type=positive_int, default=None, metavar="N",
                        help="use at most N frames (N >= 1) of each training tool")
    parser.add_argument("--max-bad-frames", type=nonnegative_int, default=None, metavar="N",
                        help="skip at most N training frames that cannot be read (each is reported); more stop "
                             "the command before training (default: 10%% of the training frames, at least 1)")
    add_max_pixels(parser)
    add_wait(parser)
    add_quiet(parser)
    add_scheduler(parser)
    add_memory(parser)
    add_roi(parser)


def parse_crf_weight(text):
    """``--crf-weight``: ``"cv"`` or a finite number ``>= 0``.

    Raises
    ------
    ConfigError
        Naming the option and the value.
    """
    if str(text).strip().lower() == "cv":
        return "cv"
    try:
        w = float(text)
    except ValueError:
        raise ConfigError(f"--crf-weight must be a number or 'cv', got {text!r}") from None
    if not math.isfinite(w) or w < 0:
        raise ConfigError(f"--crf-weight must be >= 0, got {text!r}")
    return w


def training_frames(args):
    """The training frames of ``args``: a :class:`~shmp.io.MultiDataset` over every ``--data``.

    Raises
    ------
    ConfigError
        Naming the option: ``--data-weight`` (count or value), ``--augment``,
        ``--split``, ``--seed`` or ``--n-segments``.
    DataError
        A ``--data`` folder with no labelled frame on the training side.
    """

    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    if not 1 <= args.n_segments <= MAX_SEGMENTS:
        raise ConfigError(f"--n-segments must lie in 1..{MAX_SEGMENTS}, got {args.n_segments}")
    balanced = args.data_weight == ["balanced"]
    if balanced:
        args.data_weight = None
    if args.data_weight is not None and len(args.data_weight) != len(args.data):
        raise ConfigError(f"--data-weight given {len(args.data_weight)} time(s) for {len(args.data)} --data; "
                          "give one weight per --data, in the same order")
    weights = None if args.data_weight is None else check_weights(args.data_weight, len(args.data), "--data-weight")
    datasets = [UMDDataset(d) for d in args.data]
    augment = check_augment(args.augment, datasets, "--augment")
    if args.augment and not any(augment) and not getattr(args, "calibration_data", None):
        print("shmp train: --augment: every --data is synthetic (its manifest.json names a generator); "
              "nothing augmented", file=sys.stderr)
    train = _training_side(args, args.data, datasets, weights).augmented(augment)
    return train.balanced() if balanced else train


def _training_side(args, paths, datasets, weights=None, option=""):
    """The training side of ``--split`` in every dataset (``--max-frames-per-tool`` applied), none empty."""

    try:
        side, _ = MultiDataset(datasets, weights, seed=int(args.seed)).split(args.split)
    except ConfigError as e:
        raise ConfigError(f"--split: {e}") from None
    if args.max_frames_per_tool:
        side = side.subsample(per_tool=int(args.max_frames_per_tool))
    for path, ds in zip(paths, side.datasets):
        if len(ds) == 0:
            raise DataError(path, f"no labelled frames on the training side of {args.split!r}{option}")
    return side


def _calibration_frames(args):
    """The ``--calibration-data`` frames: the split's training side of each folder (``--max-frames-per-tool``
    applies), with ``--augment`` copies."""

    datasets = [UMDDataset(d) for d in args.calibration_data]
    side = _training_side(args, args.calibration_data, datasets, option=" (--calibration-data)")
    return side.augmented(check_augment(args.augment, datasets, "--augment"))


def _checked_calibration(args, bad: list, manifest: dict):
    """The checked ``--calibration-data`` frames (None without the option); their bad frames are added to
    ``bad`` and their description to ``manifest``."""
    if not getattr(args, "calibration_data", None):
        return None
    calib, bad_cal = check_training_frames(_calibration_frames(args), args.max_bad_frames, progress=not args.quiet)
    bad += bad_cal
    manifest["calibration_data"] = calib.describe()
    return calib


def check_training_frames(train, max_bad=None, progress: bool = False):
    """Read every training frame once; drop the bad ones, refuse too many or only background.

    Parameters
    ----------
    train : MultiDataset
        From :func:`training_frames`.
    max_bad : int, optional
        How many bad frames may be skipped (default 10% of the frames, at
        least 1).
    progress : bool

    Returns
    -------
    train : MultiDataset
        The same frames without the bad ones (weights, copies and seed kept).
    bad : list of (stem, reason)

    Raises
    ------
    DataError
        More bad frames than ``max_bad``, no good frame left in a dataset,
        or no affordance pixel in any good frame.
    """

    n = sum(len(ds) for ds in train.datasets)
    limit = max(1, n // 10) if max_bad is None else int(max_bad)
    bad, kept, labelled = [], [], 0
    bar = tqdm(total=n, desc="check training frames", unit="frame", disable=not progress)
    for ds in train.datasets:
        good = []
        for rec in ds.records:
            try:
                frame = ds.load_labelled(rec)
            except ShmpError as e:
                reason = str(e)
            except MemoryError:
                reason = f"{rec.path('rgb')}: out of memory (try a lower --max-pixels)"
            else:
                good.append(rec)
                labelled += int(np.count_nonzero(frame.labels))
                bar.update(1)
                continue
            bar.update(1)
            bad.append((rec.stem, reason))
            print(f"shmp train: skipped bad frame {rec.stem}: {reason}", file=sys.stderr)
            if len(bad) > limit:
                bar.close()
                raise DataError(ds.given_root, f"more than {limit} of the {n} training frames are bad "
                                               "(--max-bad-frames); nothing trained")
        if not good:
            bar.close()
            raise DataError(ds.given_root, "no training frame of this dataset can be read; nothing trained")
        kept.append(ds.with_records(good))
    bar.close()
    if labelled == 0:
        raise DataError(None, f"every pixel of the {n - len(bad)} training frame(s) is labelled background: "
                              "no affordance to learn; nothing trained")
    if not bad:
        return train, bad
    return MultiDataset(kept, train.weights, augment=train.augment, seed=train.seed,
                        augmentation=train.augmentation), bad


@contextmanager
def _training_run(args, out: Path):
    """Hold ``out``'s lock, remove a killed run's temporary files; the checked training frames ``(train, bad)``."""
    with OutputLock(out.parent, name=f".{out.name}.lock", wait=args.wait, command="shmp train"):
        remove_stale_parts(out.parent, prefix=f"{out.name}.")
        yield check_training_frames(training_frames(args), args.max_bad_frames, progress=not args.quiet)


def run(args) -> int:
    """Train on the training side of ``args.split`` and save the model (exit status: module docstring)."""

    with use_scheduler(getattr(args, "scheduler", None)):  # --scheduler: extraction and SVM fits on the cluster
        return _run(args)


def _run(args) -> int:
    apply_max_pixels(args)
    method = getattr(args, "method", "shmp")
    if method not in ("cnn", "cnn-material") and getattr(args, "capture_fraction", 0.0):
        raise ConfigError(f"--capture-fraction applies to --method cnn or cnn-material; for {method}, generate its "
                          "--data with shmp generate --support / --sensor")
    if method not in ("cnn", "cnn-material") and getattr(args, "part_ranges", None):
        raise ConfigError(f"--part-ranges applies to --method cnn or cnn-material (they render synthetic frames "
                          f"while they train); for {method}, generate its --data with shmp generate --part-ranges")
    if method in ("srf", "cnn", "cnn-material"):
        if method == "srf" and getattr(args, "roi", "none") not in ("none", "auto"):
            raise ConfigError(f"--roi {args.roi} applies to --method shmp or cnn, not srf (it labels whole frames)")
        if method == "srf" and getattr(args, "calibration_data", None):
            raise ConfigError("--calibration-data applies to --method shmp or cnn, not srf")
    if method == "shmp" and getattr(args, "calibration_criterion", "fw") not in ("fw", "nll"):
        raise ConfigError(f"--calibration-criterion {args.calibration_criterion} applies to --method cnn or "
                          "cnn-material; S-HMP fits one softmax temperature (fw or nll)")
    if method in ("srf", "cnn", "cnn-material"):
        return _run_srf(args) if method == "srf" else _run_cnn(args)
    features = resolve_features(args.features)
    crf_weight = parse_crf_weight(args.crf_weight)
    out = check_output_file(args.out)
    with _training_run(args, out) as (train, bad):
        model = SHMP(features=args.features if args.features in FEATURE_SETS else list(features),
                     crf=not args.no_crf, crf_weight=crf_weight, hmp_preset=args.preset, hmp_patches=args.patches,
                     n_segments=int(args.n_segments),
                     segment_reference=None if args.segments_per_frame else (480, 640),
                     n_jobs=resolve_jobs(args.jobs, None, "shmp train"), progress=not args.quiet,
                     random_state=int(args.seed), memory=getattr(args, "memory", None),
                     roi=train_roi(getattr(args, "roi", "none")))
        t0 = time.perf_counter()
        print(f"shmp train: {len(train)} frames of {len(train.tools)} tools ({args.split}, training side), "
              f"features {','.join(features)}, preset {args.preset}", file=sys.stderr)
        if len(args.data) > 1 or args.data_weight is not None or any(train.augment):
            for path, ds, w, k in zip(args.data, train.datasets, train.weights, train.augment):
                copies = f", {k} augmented copies each" if k else ""
                print(f"shmp train:   {path}: {len(ds)} frames of {len(ds.tools)} tools, weight {w:g}{copies}",
                      file=sys.stderr)
        extra = _manifest(args, bad)
        calib = _checked_calibration(args, bad, extra)
        model.fit(train, frame_weight=train.frame_weight, manifest=extra)
        if calib is not None:
            model.recalibrate(model.extract_all(calib), criterion=args.calibration_criterion)
            r = model.recalibration_
            print(f"shmp train: temperature {r['temperature_before']:.3g} -> {r['temperature']:.3g} "
                  f"({args.calibration_criterion} on {r['n_frames']} --calibration-data frames)", file=sys.stderr)
        if len(model.classifier_.classes_) < 2:
            print("shmp train: warning: the majority label of every training superpixel is "
                  f"{model.classifier_.classes_.tolist()}: the model gives every superpixel that label "
                  "(superpixels too large for the labelled parts? try --segments-per-frame or more --n-segments)",
                  file=sys.stderr)
        digest = model.save(out)
    check = model.data_manifest_.get("training_check", {})
    if check.get("all_background"):
        print(f"shmp train: warning: {out}: the model labels every training frame background ({check['n_frames']} "
              "checked; recorded in its data manifest as training_check): it has learned nothing it can use "
              "(a --crf-weight too large, a --data-weight too small, or superpixels larger than the parts?)", file=sys.stderr)
    info = model.training_info_
    if info.get("max_rows") is not None:
        print(f"shmp train: --memory {args.memory:,} bytes: {info['n_train']} of {info['n_weighted']} weighted superpixels "
              f"in the training matrix ({info['matrix_bytes'] / 1e6:.1f} MB float32; at most {info['max_rows']} rows)",
              file=sys.stderr)
    return _finish(out, digest, t0, f"CRF weight {model.crf_weight_:g}", bad)


def _manifest(args, bad) -> dict:
    """What the model file records of its training data: the split, the data root, the skipped frames."""
    extra = {"split": args.split}
    if len(args.data) == 1:
        extra["data_root"] = Path(args.data[0]).resolve().name
    if bad:
        extra["skipped_frames"] = [{"frame": s, "reason": r} for s, r in bad]
    return extra


def _finish(out, digest, t0, detail, bad) -> int:
    """Report the written model file and the skipped frames; the exit status (1 when some were bad)."""
    print(f"shmp train: wrote {out} (sha256 {digest[:16]}...) in {time.perf_counter() - t0:.1f} s; {detail}",
          file=sys.stderr)
    if bad:
        print(f"shmp train: {len(bad)} bad frame(s) skipped (listed above and in the model's data manifest)",
              file=sys.stderr)
        return 1
    return 0


def _run_srf(args) -> int:
    """``shmp train --method srf``: the same frames, checks and exit status, an :class:`~shmp.srf.SRFDetector`."""

    out = check_output_file(args.out)
    model = SRFDetector(features=args.features, n_trees=int(args.trees), max_depth=int(args.max_depth),
                        n_jobs=resolve_jobs(args.jobs, None, "shmp train"), progress=not args.quiet,
                        random_state=int(args.seed))
    model._validate()  # a bad --features fails before any work
    with _training_run(args, out) as (train, bad):
        t0 = time.perf_counter()
        print(f"shmp train: SRF on {len(train)} frames of {len(train.tools)} tools ({args.split}, training side), "
              f"features {','.join(model._validate())}, {args.trees} trees, depth <= {args.max_depth}",
              file=sys.stderr)
        extra = _manifest(args, bad)
        model.fit(train, frame_weight=train.frame_weight, manifest=extra)
        digest = model.save(out)
    return _finish(out, digest, t0, f"{len(model.trees_)} trees, {model.n_patches_} training patches", bad)


#: Synthetic frames of the split's test tools that show a CNN's held-out F^w while it trains.
N_VALIDATION = 8


def _validation_frames(args) -> list:
    """The CNN's held-out frames: the test side of ``--validation-data``, else synthetic frames of the test
    tools (those not on the training side), one view each of up to :data:`N_VALIDATION` tools."""
    split = load_split(args.split)
    if getattr(args, "validation_data", None):
        ds = UMDDataset(args.validation_data)
        frames = [ds[i] for i, r in enumerate(ds.records) if r.tool in set(split.test)]
        if not frames:
            raise DataError(args.validation_data, f"no labelled frames of the test side of {args.split!r} "
                                                  "(--validation-data)")
        return frames
    tools = sorted(set(split.test) - set(split.train))
    step = max(1, len(tools) // N_VALIDATION)
    return [sample_frame(t, seed=10_000 + i, size=(640, 480), view=i) for i, t in enumerate(tools[::step][:N_VALIDATION])]


def _run_cnn(args) -> int:
    """``shmp train --method cnn`` (or ``cnn-material``): the same frames, checks and exit status, a
    :class:`~shmp.cnn.CNNDetector` (or :class:`~shmp.cnn.CNNMaterialDetector`)."""
    require_torch()  # without shmp[cnn]: exit 2 naming the extra, before any work
    out = check_output_file(args.out)
    checkpoint = out.with_name(out.name + ".ckpt.npz")
    if args.resume and not checkpoint.is_file():
        raise ConfigError(f"--resume: no checkpoint {checkpoint} to go on from")
    preset = get_size_preset(args.preset).cnn_params()
    steps = preset["n_steps"] if args.steps is None else int(args.steps)
    init = getattr(args, "init", None)
    lr = getattr(args, "learning_rate", None)
    # a new network takes the preset's size; a fine-tuned one keeps its file's
    size = {} if init is not None else {k: v for k, v in preset.items() if k != "checkpoint_every"}
    params = dict(size, n_steps=steps, batch_size=int(args.batch_size),
                  synthetic_fraction=float(args.synthetic_fraction),
                  synthetic_tools=list(load_split(args.split).train), checkpoint=checkpoint, device=args.device,
                  progress=not args.quiet, random_state=int(args.seed), memory=getattr(args, "memory", None),
                  learning_rate=(3e-4 if init else 1e-3) if lr is None else float(lr),
                  eval_every=int(getattr(args, "eval_every", 250)), roi=train_roi(getattr(args, "roi", "none")),
                  part_ranges=resolve_part_ranges(getattr(args, "part_ranges", None)),
                  capture_fraction=float(getattr(args, "capture_fraction", 0.0)))
    cls = CNNMaterialDetector if getattr(args, "method", "cnn") == "cnn-material" else CNNDetector
    if init is not None:  # fine-tuning: the network, its features and widths come from the file
        model = cls.load(init).set_params(warm_start=True, **params)
    else:
        model = cls(features=args.features, **params)
    model._validate()  # a bad --features or a missing torch fails before any work
    with _training_run(args, out) as (train, bad):
        t0 = time.perf_counter()
        start = f", fine-tuning {init} ({model.n_steps_done_} steps)" if init is not None else ""
        print(f"shmp train: {cls.MODEL_NAME} on {len(train)} frames of {len(train.tools)} tools ({args.split}, training side) "
              f"and synthetic frames of {len(model.synthetic_tools)} tools, features {','.join(model._validate()[0])}, "
              f"{steps} steps of {args.batch_size} crops{start}", file=sys.stderr)
        extra = _manifest(args, bad)
        calib = _checked_calibration(args, bad, extra)
        validation = _validation_frames(args)
        model.fit(train, validation=validation, resume=checkpoint if args.resume else None, manifest=extra)
        note = "" if not model.fw_curve_ else f", held-out F^w {model.fw_curve_[-1][1]:.3f} on {len(validation)} frames"
        if calib is not None:
            model.recalibrate(calib, criterion=args.calibration_criterion)
            note += (f", {model.describe_calibration()} ({model.recalibration_['criterion']}) on {len(calib)} "
                     "calibration frames")
        digest = model.save(out)
        checkpoint.unlink(missing_ok=True)
    return _finish(out, digest, t0, f"{steps} steps, final loss {float(model.loss_curve_[-1]):.4f}{note}", bad)
