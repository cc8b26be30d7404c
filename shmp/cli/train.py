"""``shmp train``: an S-HMP model on the training side of a split.

``shmp train --data DIR [--data DIR ...] --split SPLIT --out MODEL`` trains an
:class:`~shmp.model.SHMP` on the training side of ``category_split``,
``novel_split``, ``fold:K`` (K = 1..10) or ``all`` and writes a model file
(:meth:`~shmp.model.SHMP.save`: arrays and JSON, never pickle).

``--data`` may be given more than once (e.g. the synthetic data, then a
folder of real frames): the split selects the training tools of every
dataset by tool name (:class:`~shmp.data.MultiDataset`). ``--data-weight W``,
once per ``--data`` in the same order, multiplies the SVM weight of every
superpixel of that dataset's frames; ``--augment N`` adds N augmented copies
(:mod:`shmp.data.augment`) of every training frame of each real dataset.
The model file's data manifest lists the datasets with their weights.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from shmp.cli.options import add_jobs, add_quiet
from shmp.errors import ConfigError, DataError

__all__ = ["add_arguments", "run", "parse_crf_weight", "training_frames"]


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
    parser.add_argument("--split", required=True, metavar="SPLIT",
                        help="category_split, novel_split, fold:K (K=1..10) or all; trains on its training side, "
                             "selected by tool name in every --data")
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
    parser.add_argument("--n-segments", type=int, default=300,
                        help="superpixels of a 640x480 frame (default 300); frames of other sizes get superpixels "
                             "of the same size in pixels")
    parser.add_argument("--segments-per-frame", action="store_true",
                        help="give every frame --n-segments superpixels, whatever its size")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    add_jobs(parser, "processes for feature extraction (default 1)")
    parser.add_argument("--max-frames-per-tool", type=int, default=None, metavar="N",
                        help="use at most N frames of each training tool")
    add_quiet(parser)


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
    """The training frames of ``args``: a :class:`~shmp.data.MultiDataset` over every ``--data``.

    Raises
    ------
    ConfigError
        Naming the option: ``--data-weight`` (count or value), ``--augment``,
        ``--split`` or ``--seed``.
    DataError
        A ``--data`` folder with no labelled frame on the training side.
    """
    from shmp.data import MultiDataset, UMDDataset
    from shmp.data.multi import check_augment, check_weights

    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    balanced = args.data_weight == ["balanced"]
    if balanced:
        args.data_weight = None
    if args.data_weight is not None and len(args.data_weight) != len(args.data):
        raise ConfigError(f"--data-weight given {len(args.data_weight)} time(s) for {len(args.data)} --data; "
                          "give one weight per --data, in the same order")
    weights = None if args.data_weight is None else check_weights(args.data_weight, len(args.data), "--data-weight")
    datasets = [UMDDataset(d) for d in args.data]
    augment = check_augment(args.augment, datasets, "--augment")
    if args.augment and not any(augment):
        print("shmp train: --augment: every --data is synthetic (its manifest.json names a generator); "
              "nothing augmented", file=sys.stderr)
    try:
        train, _ = MultiDataset(datasets, weights, seed=int(args.seed)).split(args.split)
    except ConfigError as e:
        raise ConfigError(f"--split: {e}") from None
    if args.max_frames_per_tool:
        train = train.subsample(per_tool=int(args.max_frames_per_tool))
    for path, ds in zip(args.data, train.datasets):
        if len(ds) == 0:
            raise DataError(path, f"no labelled frames on the training side of {args.split!r}")
    train = train.augmented(augment)
    return train.balanced() if balanced else train


def run(args) -> int:
    """Train on the training side of ``args.split`` and save the model."""
    from shmp.features import FEATURE_SETS, resolve_features
    from shmp.model import SHMP

    features = resolve_features(args.features)
    crf_weight = parse_crf_weight(args.crf_weight)
    train = training_frames(args)
    model = SHMP(features=args.features if args.features in FEATURE_SETS else list(features),
                 crf=not args.no_crf, crf_weight=crf_weight, hmp_preset=args.preset, hmp_patches=args.patches,
                 n_segments=int(args.n_segments), segment_reference=None if args.segments_per_frame else (480, 640),
                 n_jobs=int(args.jobs), progress=not args.quiet,
                 random_state=int(args.seed))
    t0 = time.perf_counter()
    print(f"shmp train: {len(train)} frames of {len(train.tools)} tools ({args.split}, training side), "
          f"features {','.join(features)}, preset {args.preset}", file=sys.stderr)
    if len(args.data) > 1 or any(w != 1 for w in train.weights) or any(train.augment):
        for path, ds, w, k in zip(args.data, train.datasets, train.weights, train.augment):
            copies = f", {k} augmented copies each" if k else ""
            print(f"shmp train:   {path}: {len(ds)} frames of {len(ds.tools)} tools, weight {w:g}{copies}",
                  file=sys.stderr)
    extra = {"split": args.split}
    if len(args.data) == 1:
        extra["data_root"] = Path(args.data[0]).resolve().name
    model.fit(train, frame_weight=train.frame_weight, manifest=extra)
    digest = model.save(args.out)
    print(f"shmp train: wrote {args.out} (sha256 {digest[:16]}...) in {time.perf_counter() - t0:.1f} s; "
          f"CRF weight {model.crf_weight_:g}", file=sys.stderr)
    return 0
