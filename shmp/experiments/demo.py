"""``make demo``: from a fresh machine to a report in one command.

1. generates the synthetic demo dataset (``data_synth/demo``) unless it exists;
2. runs the demo experiment: Appearance, Geometry, All and All + CRF trained on
   the ``category_split`` training tools and scored on its test tools, and
   the same for ``novel_split`` (Table 2.2 and Table 3.3 layouts);
3. saves the All + CRF model of the category split (``demo/model.npz``);
4. predicts the test frames and the 47 real UMD frames shipped with shmp
   (``demo/predictions/``, ``demo/real/``) through ``shmp predict``;
5. writes ``demo/report.md`` with the tables, plots and overlays and prints
   where it is and its headline numbers.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

import cv2

from shmp.core.features import CHAPTER2_KINDS
from shmp.experiments.__main__ import synthetic_root
from shmp.experiments.bank import FeatureBank
from shmp.experiments.cache import ArrayStore, default_cache_dir
from shmp.experiments.config import SIZE_PRESETS, ModelSpec, load_config
from shmp.experiments.plots import new_figure, save_figure
from shmp.experiments.runner import run_experiment, train_model
from shmp.io import UMDDataset
from shmp.io.inspect import format_summary, summarize
from shmp.outputs import predict_batch
from shmp.resources import REAL_SAMPLE


def _overlay_grid(pred_dir: Path, out_png: Path, title: str, max_n: int = 16) -> Path | None:
    """Tile the ``*_overlay.png`` files of a predict run into one figure."""

    files = sorted(pred_dir.glob("*_overlay.png"))[:max_n]
    if not files:
        return None
    cols = min(4, len(files))
    rows = (len(files) + cols - 1) // cols
    fig = new_figure((3.2 * cols, 2.9 * rows))
    for i, f in enumerate(files):
        ax = fig.add_subplot(rows, cols, i + 1)
        img = cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB)
        ax.imshow(img)
        ax.set_title(f.name.replace("_overlay.png", ""), fontsize=8)
        ax.axis("off")
    fig.suptitle(title)
    return save_figure(fig, out_png, dpi=110)


def _parse_args(argv):
    """The options of ``python -m shmp.experiments.demo``, parsed from ``argv``."""

    p = argparse.ArgumentParser(prog="python -m shmp.experiments.demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="demo")
    p.add_argument("--data", default=None, help="dataset root (default: synthetic demo data, generated if absent)")
    p.add_argument("--preset", default="demo", choices=tuple(SIZE_PRESETS),
                   help="the experiment's preset: size of every stage (default: demo)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--real", default=str(REAL_SAMPLE), help="real RGB-D frames to label (default: the 47 shipped)")
    return p.parse_args(argv)


def _experiment(args, data: Path, out: Path) -> dict:
    """Run the demo experiment (Table 2.2 and 3.3 layouts) into ``out/experiment``; return its metrics."""

    cfg = load_config("demo")
    print("\n== experiment (Table 2.2 and 3.3 layouts)", flush=True)
    return run_experiment(cfg, data, out / "experiment", preset=args.preset, n_jobs=args.jobs, seed=args.seed)


def _model(args, data: Path, out: Path):
    """Train All + CRF on the category_split training tools and save it to ``out/model.npz``.

    Returns
    -------
    (UMDDataset, SHMP, Path)
        The dataset, the model and the model file.
    """

    print("\n== model file (All + CRF, category_split training tools)", flush=True)
    ds = UMDDataset(data)
    bank = FeatureBank(ds, SIZE_PRESETS[args.preset].model_params(), ArrayStore(default_cache_dir()), n_jobs=args.jobs)
    model = train_model(ds, "category_split", ModelSpec("All + CRF", "all", True), args.preset, bank,
                        seed=args.seed, kinds=CHAPTER2_KINDS)
    model_path = out / "model.npz"
    model.save(model_path)
    print(f"saved {model_path} (CRF weight w = {model.crf_weight_:g})")
    return ds, model, model_path


def _predictions(args, ds, out: Path, model_path: Path) -> tuple[Path | None, Path | None]:
    """Predict one test frame per category and the real frames through ``shmp predict``; tile their overlays.

    Returns
    -------
    (Path or None, Path or None)
        The figures of the synthetic and of the real predictions (``None`` where there is none).
    """

    print("\n== predictions", flush=True)
    _, test = ds.split("category_split")
    picks = test.subsample(per_tool=1)
    pick_dir = out / "inputs"
    shutil.rmtree(pick_dir, ignore_errors=True)
    pick_dir.mkdir(parents=True)
    seen = set()
    for r in picks.records:
        if r.category in seen:
            continue
        seen.add(r.category)
        for kind in ("rgb", "depth"):
            shutil.copy(r.path(kind), pick_dir / r.path(kind).name)
    if ds.intrinsics is not None:
        shutil.copy(ds.root / "intrinsics.json", pick_dir / "intrinsics.json")
    predict_batch([pick_dir], out / "predictions", model_path, jobs=args.jobs, progress=False)
    real_ok = Path(args.real).exists()
    if real_ok:
        predict_batch([args.real], out / "real", model_path, jobs=args.jobs, progress=False)
    grid_syn = _overlay_grid(out / "predictions", out / "predictions.png",
                             "S-HMP (All + CRF) on synthetic test tools, one per category")
    grid_real = _overlay_grid(out / "real", out / "real.png",
                              "The same model on the 47 real UMD frames (trained on synthetic data only)") if real_ok else None
    return grid_syn, grid_real


def _report(args, out: Path, data: Path, metrics: dict, model, model_path: Path, grids, t0: float) -> None:
    """Write ``out/report.md`` (headline, prediction figures, the experiment's report) and print its headline."""

    grid_syn, grid_real = grids
    exp = (out / "experiment" / "report.md").read_text()
    exp = exp.replace("](", "](experiment/")
    known = metrics["settings"]["known"]
    novel = metrics["settings"]["novel"]
    head = {k: 100 * v["All + CRF"]["class_accuracy_mean"] for k, v in (("known", known), ("novel", novel))}
    fw = {k: v["All + CRF"]["pooled"]["mean"]["fw"] for k, v in (("known", known), ("novel", novel))}
    wall = time.perf_counter() - t0
    lines = ["# shmp demo report", "",
             (f"S-HMP trained on the synthetic demo dataset (`{data}`), {metrics['preset']} size preset, seed "
             f"{args.seed}; {wall / 60:.1f} minutes for data, experiment, model and predictions."), "",
             "## Headline", "",
             (f"- Known categories (category_split): average class accuracy **{head['known']:.1f}%** "
             f"(All + CRF), mean F^w {fw['known'] or 0:.3f}"),
             (f"- Novel categories (novel_split): average class accuracy **{head['novel']:.1f}%** "
             f"(All + CRF), mean F^w {fw['novel'] or 0:.3f}"),
             f"- Model file: `{model_path}` (All + CRF, CRF weight w = {model.crf_weight_:g} by cross-validation)", ""]
    if grid_syn:
        lines += ["## Predictions on synthetic test tools", "", f"![synthetic]({grid_syn.name})", ""]
    if grid_real:
        lines += ["## Predictions on real UMD frames", "",
                  ("The 47 real frames of the UMD dataset shipped with shmp (square crops; principal point "
                  "assumed at the crop centre), labelled by the model trained on synthetic data only."), "",
                  f"![real]({grid_real.name})", ""]
    lines += ["---", "", exp.replace("# demo", "# Experiment", 1)]
    (out / "report.md").write_text("\n".join(lines))
    print(f"\nreport: {out / 'report.md'}")
    print(f"known categories: {head['known']:.1f}% average class accuracy (All + CRF); "
          f"novel categories: {head['novel']:.1f}%; wall time {wall / 60:.1f} min")


def main(argv=None) -> int:
    """Run ``make demo``: data, experiment, model file, predictions and report (see the module docstring).

    Parameters
    ----------
    argv : list of str, optional
        The command line (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0.
    """

    args = _parse_args(argv)
    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = Path(args.data) if args.data else synthetic_root(args.preset)
    print(f"\n== data: {data}", flush=True)
    print(format_summary(summarize(data, max_frames=60, progress=False)))
    metrics = _experiment(args, data, out)
    ds, model, model_path = _model(args, data, out)
    grids = _predictions(args, ds, out, model_path)
    _report(args, out, data, metrics, model, model_path, grids, t0)
    return 0

if __name__ == "__main__":
    sys.exit(main())
