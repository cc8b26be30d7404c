"""``python -m shmp.experiments NAME``: run one experiment config (the Make targets).

Without ``--data`` the synthetic dataset of the same preset is used, generated
under ``data_synth/<preset>`` when absent.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from shmp.core.cluster import use_scheduler
from shmp.core.errors import ShmpError
from shmp.core.options import add_memory, add_roi, add_scheduler, experiment_roi
from shmp.experiments.config import SIZE_PRESETS, load_config
from shmp.experiments.runner import run_experiment
from shmp.synthetic import data_options, generate


def synthetic_root(preset: str, base="data_synth", views: int | None = None, extended: bool = False) -> Path:
    """The synthetic dataset of ``preset`` under ``base``, generated if absent.

    ``views`` (optional) renders that many turntable views of each tool
    instead of the preset's (:func:`shmp.synthetic.generate`), in
    ``<base>/<preset>-v<views>``. ``extended``: the extended data of thesis
    chapter 4 (``shmp generate --extended``), in ``<base>/<preset>-extended``.
    """
    name = preset if views is None else f"{preset}-v{int(views)}"
    root = Path(base) / (f"{name}-extended" if extended else name)
    if not (root / "manifest.json").is_file():
        what = f"'{preset}'" + ("" if views is None else f" ({int(views)} views per tool)") + \
            (" extended" if extended else "")
        print(f"generating the synthetic {what} dataset in {root} ...", flush=True)
        generate(preset, root, seed=0, progress=True, jobs=2, views=views,
                 options=data_options(extended=True) if extended else None)
    return root


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m shmp.experiments", description=__doc__)
    p.add_argument("experiment", help="config name in experiments/ (known, novel, features, table22, table33, table35, clutter, table41) or a JSON path")
    p.add_argument("--data", default=None, help="dataset root (default: the synthetic dataset of --preset)")
    p.add_argument("--preset", default="demo", choices=tuple(SIZE_PRESETS),
                   help="the experiment's preset: size of every stage, and the synthetic dataset used without --data")
    p.add_argument("--out", default=None, help="output folder (default experiments/runs/<name>)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", default=None, help="feature cache folder (default $SHMP_CACHE or .cache/shmp)")
    p.add_argument("--no-progress", action="store_true")

    add_scheduler(p)
    add_memory(p)
    add_roi(p, experiments=True)
    args = p.parse_args(argv)

    try:
        cfg = load_config(args.experiment)
        # Table 4.1's experiment (materials, "no affordance"): the extended data of chapter 4
        extended = cfg.no_affordance or any(m.method == "cnn-material" for m in cfg.models)
        data = args.data or synthetic_root(args.preset, extended=extended)
        out = Path(args.out or Path("experiments") / "runs" / cfg.name)
        with use_scheduler(args.scheduler):
            run_experiment(cfg, data, out, preset=args.preset, n_jobs=args.jobs, seed=args.seed,
                           cache_dir=args.cache, progress=not args.no_progress, memory=args.memory,
                           roi=experiment_roi(args.roi, SIZE_PRESETS[args.preset].architecture))
    except ShmpError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"\nreport: {out / 'report.md'}")
    print((out / "report.md").read_text().split("## Accuracy per affordance")[0][-1500:])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
