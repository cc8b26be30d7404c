"""``python -m shmp.experiments.real``: the command line of the real-data benchmark.

The parser's description is the docstring of :mod:`shmp.experiments.real`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from shmp.core.errors import ShmpError
from shmp.experiments.__main__ import synthetic_root
from shmp.experiments.config import SIZE_PRESETS
from shmp.experiments.real.run import run_real
from shmp.experiments.real.settings import CNN_METHODS, DEFAULT_MODES, DEFAULT_VIEWS, METHODS, MODES
from shmp.resources import REAL_SAMPLE

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The options of ``python -m shmp.experiments.real``."""

    p = argparse.ArgumentParser(prog="python -m shmp.experiments.real", description=sys.modules[__package__].__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=None, help="synthetic dataset root (default: the preset's, generated if absent)")
    p.add_argument("--views", type=int, default=None, metavar="N",
                   help="without --data: turntable views per synthetic tool (default: 9 at the demo preset, the "
                        "preset's own otherwise); the data is generated once in data_synth/<preset>-v<N>")
    p.add_argument("--real", default=str(REAL_SAMPLE), help="real labelled frames (default: the shipped 47)")
    p.add_argument("--preset", default="demo", choices=tuple(SIZE_PRESETS))
    p.add_argument("--folds", type=int, default=6, help="groups of real tools (the number of tools: leave one out)")
    p.add_argument("--modes", default=None,
                   help=f"training sets, comma-separated, of {','.join(MODES)}: recal and recal-nll are the synthetic "
                        "model, its temperature refitted on the real training frames for the highest F^w or the lowest "
                        "NLL; both-recal that of the 'both' model; nested: each fold's synthetic data generated with "
                        "part ranges computed from its training frames, temperature refitted in the fold (the "
                        "headline); optimistic: the same with part ranges from every real frame (default: "
                        f"{','.join(DEFAULT_MODES['shmp'])}; with --method cnn {','.join(DEFAULT_MODES['cnn'])})")
    p.add_argument("--real-weight", default="balanced",
                   help="weight of a real frame in 'both': a number, or balanced (real and synthetic frames weigh "
                        "the same in total; default)")
    p.add_argument("--augment", type=int, default=4, metavar="N",
                   help="augmented copies of each real training frame (default 4, as the shipped default model)")
    p.add_argument("--method", default="shmp", choices=METHODS,
                   help="shmp: S-HMP's All and All + CRF (default); srf: the structured random forest of section 3.4 "
                        "(features of section 3.3); both: all three, on the same frames; cnn: the affordance CNN of "
                        "section 3.5 (needs shmp[cnn]; renders its own synthetic frames, no --data); cnn-material: the "
                        "two-stream CNN with material cues of section 4.3, the same way (extended synthetic frames)")
    p.add_argument("--cnn-base", default=None, metavar="MODEL",
                   help="--method cnn or cnn-material: a model of that method trained on synthetic frames only, of "
                        "tools no real frame shows, "
                        "as the base network (default: train one, written under OUT/cnn/)")
    p.add_argument("--cnn-param", action="append", default=[], metavar="NAME=JSON",
                   help="--method cnn or cnn-material: an extra CNN parameter of every fold's fine-tuning, e.g. "
                        "capture_fraction=0.5 (repeatable)")
    p.add_argument("--align-domains", action="store_true",
                   help="in 'both', map the real frames' features onto the synthetic frames' moments (per dimension, "
                        "from each fold's training frames)")
    p.add_argument("--adapt-domains", action="store_true",
                   help="in 'both', train weights shared by the synthetic and real frames plus a deviation for the "
                        "real ones (feature augmentation, Daume III 2007); the real frames are labelled by both")
    p.add_argument("--out", default="experiments/runs/real")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", default=None)
    p.add_argument("--param", action="append", default=[], metavar="NAME=JSON",
                   help="extra SHMP parameter for an ablation, e.g. segment_reference=null")
    p.add_argument("--no-progress", action="store_true")
    return p


def _pairs(items) -> dict:
    """``{name: value}`` of ``NAME=JSON`` options (ValueError on bad JSON)."""
    out = {}
    for kv in items:
        k, _, v = kv.partition("=")
        out[k.strip()] = json.loads(v)
    return out


def _run(args) -> None:
    """Run the benchmark the parsed ``args`` ask for (raises ShmpError or ValueError on a bad option)."""

    extra = _pairs(args.param)
    rw = args.real_weight if args.real_weight == "balanced" else float(args.real_weight)
    views = args.views if args.views is not None else DEFAULT_VIEWS.get(args.preset)
    data = args.data if args.data or args.method in CNN_METHODS else synthetic_root(args.preset, views=views)
    modes = None if args.modes is None else tuple(m.strip() for m in args.modes.split(",") if m.strip())
    run_real(data, args.real, args.out, preset=args.preset, folds=args.folds,
             modes=modes, real_weight=rw, augment=args.augment,
             n_jobs=args.jobs, seed=args.seed, cache_dir=args.cache, progress=not args.no_progress,
             model_params=extra, method=args.method, align_domains=args.align_domains,
             adapt_domains=args.adapt_domains, cnn_base=args.cnn_base, cnn_params=_pairs(args.cnn_param))


def main(argv=None) -> int:
    """Run ``python -m shmp.experiments.real`` with ``argv``; 0 on success, 2 (with a message) on a bad option."""

    args = build_parser().parse_args(argv)
    try:
        _run(args)
    except (ShmpError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"\nreport: {Path(args.out) / 'report.md'}")
    return 0
