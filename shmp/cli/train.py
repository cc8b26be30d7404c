"""``shmp train``: an S-HMP model on the training side of a split.

``shmp train --data DIR --split SPLIT --out MODEL`` trains an
:class:`~shmp.model.SHMP` on the training side of ``category_split``,
``novel_split``, ``fold:K`` (K = 1..10) or ``all`` and writes a model file
(:meth:`~shmp.model.SHMP.save`: arrays and JSON, never pickle).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from shmp.cli.options import add_jobs, add_quiet
from shmp.errors import ConfigError, DataError

__all__ = ["add_arguments", "run", "parse_crf_weight"]


def add_arguments(parser) -> None:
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


def run(args) -> int:
    """Train on the training side of ``args.split`` and save the model."""
    from shmp.data import UMDDataset
    from shmp.features import FEATURE_SETS, resolve_features
    from shmp.model import SHMP

    features = resolve_features(args.features)
    crf_weight = parse_crf_weight(args.crf_weight)
    ds = UMDDataset(args.data)
    train, _ = ds.split(args.split)
    if args.max_frames_per_tool:
        train = train.subsample(per_tool=int(args.max_frames_per_tool))
    if len(train) == 0:
        raise DataError(args.data, f"no labelled frames on the training side of {args.split!r}")
    model = SHMP(features=args.features if args.features in FEATURE_SETS else list(features),
                 crf=not args.no_crf, crf_weight=crf_weight, hmp_preset=args.preset, hmp_patches=args.patches,
                 n_segments=int(args.n_segments), n_jobs=int(args.jobs), progress=not args.quiet,
                 random_state=int(args.seed))
    t0 = time.perf_counter()
    print(f"shmp train: {len(train)} frames of {len(train.tools)} tools ({args.split}, training side), "
          f"features {','.join(features)}, preset {args.preset}", file=sys.stderr)
    model.fit(train, manifest={"split": args.split, "data_root": Path(args.data).resolve().name})
    digest = model.save(args.out)
    print(f"shmp train: wrote {args.out} (sha256 {digest[:16]}...) in {time.perf_counter() - t0:.1f} s; "
          f"CRF weight {model.crf_weight_:g}", file=sys.stderr)
    return 0
